"""The factor graph of an SE(2) session as plain growing arrays, evaluated a whole kind at once.

Variables: poses (x, y, θ) and landmarks (x, y), each given fixed offsets into the
state vector in the order they were created (p_0, what p_0 saw first, p_1, ...).
Factors: one prior on p_0; betweens (odometry, not robust; loop closures, robust
when the session is); bearing-ranges (robust when the session is). Each row keeps
its measurement and its 1/σ, so a step's own sigmas cost nothing special.

``linearize`` gives A = Jᵀ (the whitened, robust-weighted Jacobian transposed, in
CSC, one column per residual row) and the residual vector b, so that the
Gauss-Newton system is (A Aᵀ) δ = -A b: CHOLMOD factors A Aᵀ itself.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import scipy.sparse as sp

from .factors import (
    Kernel,
    bearing_range_residual,
    between_error,
    between_residual,
    error_and_weight,
    prior_residual,
)
from .geometry import wrap


class Rows:
    """A growing (n, width) float or int array, with capacity doubling (amortized O(1) appends)."""

    def __init__(self, width: int, dtype: type = float) -> None:
        self._data: np.ndarray = np.zeros((16, width), dtype=dtype)
        self.n = 0

    def append(self, rows: object) -> None:
        rows = np.asarray(rows, dtype=self._data.dtype).reshape(-1, self._data.shape[1])
        need = self.n + len(rows)
        if need > len(self._data):
            grown = np.zeros((max(need, 2 * len(self._data)), self._data.shape[1]), dtype=self._data.dtype)
            grown[: self.n] = self._data[: self.n]
            self._data = grown
        self._data[self.n:need] = rows
        self.n = need

    def truncate(self, n: int) -> None:
        self.n = n

    @property
    def view(self) -> np.ndarray:
        return self._data[: self.n]

    @property
    def nbytes(self) -> int:
        return self._data.nbytes


class FactorGraph:
    """Variables and factors; the estimate lives in ``poses`` and ``landmarks``."""

    def __init__(self, initial_pose: np.ndarray, prior_sigmas: np.ndarray, kernel: Kernel | None) -> None:
        self.kernel = kernel
        self.prior_mean = np.asarray(initial_pose, dtype=float).reshape(1, 3)
        self.prior_info = 1.0 / np.asarray(prior_sigmas, dtype=float).reshape(1, 3)
        self.pose_rows = Rows(3)
        self.pose_offset = Rows(1, np.int64)
        self.landmark_rows = Rows(2)
        self.landmark_offset = Rows(1, np.int64)
        self.dim = 0
        # between: (a, b) pose indices, measurement, 1/σ, robust
        self.between_index = Rows(2, np.int64)
        self.between_measured = Rows(3)
        self.between_info = Rows(3)
        self.between_robust = Rows(1, bool)
        # bearing-range: (pose, landmark) indices, (range, bearing), 1/σ (bearing, range), robust
        self.sighting_index = Rows(2, np.int64)
        self.sighting_measured = Rows(2)
        self.sighting_info = Rows(2)
        self.sighting_robust = Rows(1, bool)
        self.add_pose(self.prior_mean[0])

    # -- building ---------------------------------------------------------------

    @property
    def poses(self) -> np.ndarray:
        return self.pose_rows.view

    @property
    def landmarks(self) -> np.ndarray:
        return self.landmark_rows.view

    def add_pose(self, pose: np.ndarray) -> int:
        self.pose_rows.append(pose)
        self.pose_offset.append(self.dim)
        self.dim += 3
        return self.pose_rows.n - 1

    def add_landmark(self, point: np.ndarray) -> int:
        self.landmark_rows.append(point)
        self.landmark_offset.append(self.dim)
        self.dim += 2
        return self.landmark_rows.n - 1

    def add_betweens(self, index: np.ndarray, measured: np.ndarray, sigmas: np.ndarray,
                     robust: np.ndarray) -> None:
        self.between_index.append(index)
        self.between_measured.append(measured)
        self.between_info.append(1.0 / np.asarray(sigmas, dtype=float))
        self.between_robust.append(robust)

    def add_sightings(self, index: np.ndarray, measured: np.ndarray, sigmas: np.ndarray,
                      robust: np.ndarray) -> None:
        """sigmas are (σrange, σbearing) as sent; kept as 1/σ in the residual's order (bearing, range)."""
        self.sighting_index.append(index)
        self.sighting_measured.append(measured)
        self.sighting_info.append(1.0 / np.asarray(sigmas, dtype=float)[:, ::-1])
        self.sighting_robust.append(robust)

    def counts(self) -> tuple[int, int, int, int]:
        return self.pose_rows.n, self.landmark_rows.n, self.between_index.n, self.sighting_index.n

    def truncate(self, counts: tuple[int, int, int, int]) -> None:
        """Forget what came after ``counts()`` was taken (a step that failed half-way)."""
        poses, landmarks, betweens, sightings = counts
        self.pose_rows.truncate(poses)
        self.pose_offset.truncate(poses)
        self.landmark_rows.truncate(landmarks)
        self.landmark_offset.truncate(landmarks)
        self.dim = 3 * poses + 2 * landmarks
        for rows in (self.between_index, self.between_measured, self.between_info, self.between_robust):
            rows.truncate(betweens)
        for rows in (self.sighting_index, self.sighting_measured, self.sighting_info, self.sighting_robust):
            rows.truncate(sightings)

    # -- evaluating -------------------------------------------------------------

    def _residuals(self, poses: np.ndarray, landmarks: np.ndarray, first_between: int = 0,
                   first_sighting: int = 0, jacobians: bool = True) -> list[tuple[Any, ...]]:
        """Per kind: (whitened residuals, Jacobian blocks, variable offsets, robust flags)."""
        out: list[tuple[Any, ...]] = []
        if first_between == 0 and first_sighting == 0:
            r, j = prior_residual(poses[:1], self.prior_mean)
            info = self.prior_info
            out.append((r * info, j * info[:, :, None], None, None))
        bi = self.between_index.view[first_between:]
        if len(bi):
            info = self.between_info.view[first_between:]
            a, b, measured = poses[bi[:, 0]], poses[bi[:, 1]], self.between_measured.view[first_between:]
            if jacobians:
                r, ja, jb = between_residual(a, b, measured)
                blocks = np.concatenate([ja, jb], axis=2) * info[:, :, None]
            else:
                r, blocks = between_error(a, b, measured), None
            out.append((r * info, blocks, bi, self.between_robust.view[first_between:, 0]))
        si = self.sighting_index.view[first_sighting:]
        if len(si):
            info = self.sighting_info.view[first_sighting:]
            r, jp, jl = bearing_range_residual(poses[si[:, 0]], landmarks[si[:, 1]],
                                               self.sighting_measured.view[first_sighting:])
            blocks = np.concatenate([jp, jl], axis=2) * info[:, :, None] if jacobians else None
            out.append((r * info, blocks, si, self.sighting_robust.view[first_sighting:, 0]))
        return out

    def error(self, poses: np.ndarray | None = None, landmarks: np.ndarray | None = None,
              first_between: int = 0, first_sighting: int = 0) -> float:
        """Σ of each factor's error (e²/2, or ρ(e) where robust): GTSAM's graph.error.

        With ``first_*``, only the factors from there on (and no prior).
        """
        poses = self.poses if poses is None else poses
        landmarks = self.landmarks if landmarks is None else landmarks
        total = 0.0
        for r, _, _, robust in self._residuals(poses, landmarks, first_between, first_sighting, False):
            total += float(error_and_weight(r, robust, self.kernel)[0].sum())
        return total

    def linearize(self, first_between: int = 0, first_sighting: int = 0, poses: np.ndarray | None = None,
                  landmarks: np.ndarray | None = None) -> tuple[sp.csc_matrix, np.ndarray, float]:
        """A = Jᵀ (dim × rows, CSC), b (rows,) and the error, at the current estimate (or at
        ``poses`` and ``landmarks``).

        With ``first_*``, of the factors from there on only (and no prior).

        Robust factors' rows are scaled by √w(e) (iteratively reweighted least squares,
        as GTSAM's Robust noise model whitens a system).
        """
        pose_offset = self.pose_offset.view[:, 0]
        landmark_offset = self.landmark_offset.view[:, 0]
        datas, indices, counts, bs = [], [], [], []
        error = 0.0
        for r, blocks, index, robust in (
                self._residuals(self.poses if poses is None else poses,
                                self.landmarks if landmarks is None else landmarks, first_between, first_sighting)):
            e, w = error_and_weight(r, robust, self.kernel)
            error += float(e.sum())
            root = np.sqrt(w)
            r = r * root[:, None]
            blocks = blocks * root[:, None, None]
            if index is None:  # the prior: 3 rows on p_0
                cols = np.broadcast_to(pose_offset[0] + np.arange(3), (1, 3, 3))
            elif blocks.shape[2] == 6:  # betweens: a was created before b, so its offset is lower
                cols = np.concatenate([pose_offset[index[:, 0], None] + np.arange(3),
                                       pose_offset[index[:, 1], None] + np.arange(3)], axis=1)
                cols = np.broadcast_to(cols[:, None, :], blocks.shape)
            else:  # sightings: a landmark may be older or newer than the pose; columns sorted
                p = pose_offset[index[:, 0], None] + np.arange(3)
                lm = landmark_offset[index[:, 1], None] + np.arange(2)
                older = (lm[:, 0] < p[:, 0])[:, None]
                cols = np.where(older, np.concatenate([lm, p], axis=1), np.concatenate([p, lm], axis=1))
                blocks = np.where(older[:, None], np.concatenate([blocks[:, :, 3:], blocks[:, :, :3]], axis=2),
                                  blocks)
                cols = np.broadcast_to(cols[:, None, :], blocks.shape)
            datas.append(blocks.ravel())
            indices.append(cols.ravel())
            counts.append(np.full(r.size, blocks.shape[2]))
            bs.append(r.ravel())
        indptr = np.concatenate([[0], np.cumsum(np.concatenate(counts))])
        b = np.concatenate(bs)
        a = sp.csc_matrix((np.concatenate(datas), np.concatenate(indices), indptr), shape=(self.dim, len(b)))
        return a, b, error

    def retract(self, delta: np.ndarray, base: tuple[np.ndarray, np.ndarray] | None = None
                ) -> tuple[np.ndarray, np.ndarray]:
        """The estimate (or ``base``, poses and landmarks) moved by δ, indexed by state offset
        (additive in x, y, θ and in landmark x, y; θ wrapped)."""
        poses, landmarks = (self.poses, self.landmarks) if base is None else base
        poses = poses + delta[self.pose_offset.view[:, 0, None] + np.arange(3)]
        poses[:, 2] = wrap(poses[:, 2])
        landmarks = landmarks + delta[self.landmark_offset.view[:, 0, None] + np.arange(2)]
        return poses, landmarks

    def set_estimate(self, poses: np.ndarray, landmarks: np.ndarray) -> None:
        self.pose_rows.view[:] = poses
        self.landmark_rows.view[:] = landmarks

    @property
    def nbytes(self) -> int:
        return sum(rows.nbytes for rows in vars(self).values() if isinstance(rows, Rows))
