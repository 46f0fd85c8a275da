"""The problem: every constraint so far, kept compactly, and what follows from it.

This is the notebook's Ω and ξ without the dense matrix: the prior on p_0, one
motion per step, one row per sighting. From it come the information itself
(sparse) and the whole trajectory given the landmarks.

Trajectory: with the landmarks fixed at their estimate m_l, the poses' part of
Ω μ = ξ is tridiagonal, since a sighting ``l - p_k = d`` (weight w) becomes the
unary term ``w (p_k - (m_l - d))²``. At the joint mode, each block is the mode of
its conditional, so solving that system (O(N)) gives the exact poses.
"""

from __future__ import annotations

from array import array
from collections.abc import Sequence

import numpy as np
import scipy.sparse as sp
from scipy.linalg import lapack


class Constraints:
    def __init__(self, start: tuple[float, float], prior_weight: float = 1.0) -> None:
        self.start = start
        self.prior_weight = prior_weight
        # motion k: p_{k+1} - p_k = (dx, dy), weight w
        self.motion_dx, self.motion_dy, self.motion_w = array("d"), array("d"), array("d")
        # sighting: landmark index j (0-based) - p_k = (dx, dy), weight w
        self.sight_pose, self.sight_landmark = array("q"), array("q")
        self.sight_dx, self.sight_dy, self.sight_w = array("d"), array("d"), array("d")

    @property
    def steps(self) -> int:
        return len(self.motion_w)

    def nbytes(self) -> int:
        """Bytes of the constraint arrays (their allocated capacity)."""
        held = (self.motion_dx, self.motion_dy, self.motion_w, self.sight_pose, self.sight_landmark,
                self.sight_dx, self.sight_dy, self.sight_w)
        return sum(a.buffer_info()[1] * a.itemsize for a in held)

    def add_sightings(self, pose: int, landmarks: Sequence[int], dx: Sequence[float], dy: Sequence[float],
                      weights: Sequence[float]) -> None:
        """One step's sightings, all at ``pose``: a few calls a step rather than five a sighting."""
        self.sight_pose.extend([pose] * len(landmarks))
        self.sight_landmark.extend(landmarks)
        self.sight_dx.extend(dx)
        self.sight_dy.extend(dy)
        self.sight_w.extend(weights)

    def add_motion(self, dx: float, dy: float, weight: float) -> None:
        self.motion_dx.append(dx)
        self.motion_dy.append(dy)
        self.motion_w.append(weight)

    def _arrays(self) -> tuple[tuple[np.ndarray, np.ndarray], tuple[np.ndarray, ...]]:
        # copies, not views: a view exported from an array.array forbids appending to it
        # for as long as the view lives (an exception's traceback can keep it alive)
        f = np.array
        motion = f(self.motion_w), np.column_stack((f(self.motion_dx), f(self.motion_dy)))
        sight = (
            f(self.sight_pose, dtype=np.int64),
            f(self.sight_landmark, dtype=np.int64),
            f(self.sight_w),
            np.column_stack((f(self.sight_dx), f(self.sight_dy))),
        )
        return motion, sight

    def poses(self, landmarks: np.ndarray) -> np.ndarray:
        """(N, 2): the joint mode of all poses given the landmarks at theirs."""
        (w, d), (k, j, sw, sd) = self._arrays()
        n = self.steps + 1
        diag = np.zeros(n)
        rhs = np.zeros((n, 2))
        diag[0] = self.prior_weight
        rhs[0] = np.multiply(self.prior_weight, self.start)
        diag[:-1] += w
        diag[1:] += w
        wd = w[:, None] * d
        rhs[:-1] -= wd
        rhs[1:] += wd
        if len(k):
            diag += np.bincount(k, weights=sw, minlength=n)
            target = sw[:, None] * (landmarks[j] - sd)
            rhs[:, 0] += np.bincount(k, weights=target[:, 0], minlength=n)
            rhs[:, 1] += np.bincount(k, weights=target[:, 1], minlength=n)
        if n == 1:  # no motion yet; dptsv wants at least one off-diagonal entry
            return rhs / diag[:, None]
        *_, solution, info = lapack.dptsv(diag, -w, rhs)
        if info != 0:  # cannot happen for a chain pinned at p_0; say so if it does
            raise np.linalg.LinAlgError(f"tridiagonal pose system is singular (info={info})")
        return solution

    def information(self, landmarks: int) -> tuple[sp.csr_matrix, np.ndarray]:
        """(Ω, ξ) in the notebook's interleaved layout x0, y0, ..., then landmarks."""
        omega, xi = self.axis_information(landmarks)
        return sp.kron(omega, sp.identity(2), format="csr"), xi.ravel()

    def axis_information(self, landmarks: int) -> tuple[sp.csr_matrix, np.ndarray]:
        """(Ω, ξ) of one axis: poses then landmarks; ξ has a column per axis.

        Ω's diagonal is summed by ``bincount`` and each constraint gives its off-diagonal pair once
        (a repeated one is summed by the conversion): about half the entries of one 2 x 2 block a
        constraint, and at W4's end 50-80 ms of CPU against 160-830 ms (W5's: 160-190 against 280-3,100).
        """
        (w, d), (k, j, sw, sd) = self._arrays()
        n = self.steps + 1
        size = n + landmarks
        pose = np.arange(n - 1)
        lm = n + j
        diagonal = np.bincount(k, weights=sw, minlength=size).astype(np.float64)  # integers when k is empty
        diagonal[n:] += np.bincount(j, weights=sw, minlength=landmarks)
        diagonal[: n - 1] += w
        diagonal[1:n] += w
        diagonal[0] += self.prior_weight
        first, second = np.concatenate((pose, k)), np.concatenate((pose + 1, lm))  # p_{k+1} - p_k, l - p_k
        off = -np.concatenate((w, sw))
        every = np.arange(size)
        omega = sp.csr_matrix((np.concatenate((diagonal, off, off)),
                               (np.concatenate((every, first, second)), np.concatenate((every, second, first)))),
                              shape=(size, size))
        at = np.concatenate((pose, pose + 1, k, lm))
        wd, swd = w[:, None] * d, sw[:, None] * sd
        terms = np.concatenate((-wd, wd, -swd, swd))
        xi = np.zeros((size, 2))
        for axis in (0, 1):
            xi[:, axis] = np.bincount(at, weights=terms[:, axis], minlength=size)
        xi[0] += np.multiply(self.prior_weight, self.start)
        return omega, xi
