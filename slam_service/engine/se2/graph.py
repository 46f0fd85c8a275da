"""The factor graph of an SE(2) session: a table of keyed variables and a few factor kinds.

Variables (variables.py): poses (x, y, θ) and landmarks (x, y) under typed keys, each
with an offset into the state vector x in the order they were created. Factors
(factors.py), one kind a class, evaluated a whole kind at once: priors (one on p_0),
betweens (odometry, never robust; loop closures, robust when the session is),
bearing-ranges (robust when the session is). Each row keeps its measurement and its
1/σ, so a step's own sigmas cost nothing special.

``linearize`` gives A = Jᵀ (the whitened, weighted Jacobian transposed, in CSC, one
column per residual row) and the residual vector b, so that the Gauss-Newton system is
(A Aᵀ) δ = -A b: CHOLMOD factors A Aᵀ itself.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import NamedTuple

import numpy as np
import scipy.sparse as sp

from .factors import BearingRange, Between, FactorKind, Prior
from .kernels import Kernel
from .variables import PoseKey, Variables

Values = tuple[np.ndarray, ...]  # an estimate: one (n, dim) array per variable block


class Checkpoint(NamedTuple):
    """How far the graph reached: what a step that fails rolls back to, and where the
    factors a solver has not taken in yet begin."""

    variables: tuple[int, ...]  # rows of each variable block
    factors: tuple[int, ...]  # rows of each factor kind
    dim: int  # the state's dimension: the offset of the first variable after the checkpoint


class FactorGraph:
    """Variables and factors; the estimate is the variables' values."""

    def __init__(self, initial_pose: np.ndarray, prior_sigmas: np.ndarray, kernel: Kernel | None) -> None:
        self.variables = Variables()
        self.prior = Prior()
        self.between = Between(kernel)
        self.bearing_range = BearingRange(kernel)
        self.kinds: tuple[FactorKind, ...] = (self.prior, self.between, self.bearing_range)
        # per kind, where each of its variables' blocks is in the estimate's tuple
        self._positions = [tuple(map(self.variables.position, kind.keys)) for kind in self.kinds]
        first = self.variables.add(PoseKey(0), initial_pose)
        self.prior.add(np.array([[first]]), initial_pose, prior_sigmas, np.zeros(1, dtype=bool))

    @property
    def poses(self) -> np.ndarray:
        return self.variables.poses.values.view

    @property
    def landmarks(self) -> np.ndarray:
        return self.variables.landmarks.values.view

    @property
    def dim(self) -> int:
        return self.variables.dim

    @property
    def robust(self) -> bool:
        """Whether any kind has a robust kernel (then IRLS's model lies above the loss)."""
        return any(kind.kernel is not None for kind in self.kinds)

    def checkpoint(self) -> Checkpoint:
        return Checkpoint(self.variables.counts(), tuple(kind.n for kind in self.kinds), self.variables.dim)

    def truncate(self, checkpoint: Checkpoint) -> None:
        """Forget what came after ``checkpoint()`` was taken (a step that failed half-way)."""
        self.variables.truncate(checkpoint.variables, checkpoint.dim)
        for kind, n in zip(self.kinds, checkpoint.factors, strict=True):
            kind.truncate(n)

    # -- evaluating -------------------------------------------------------------

    def _residuals(self, values: Values | None, since: Checkpoint | None, jacobians: bool
                   ) -> Iterator[tuple[FactorKind, int, np.ndarray, np.ndarray | None, np.ndarray]]:
        """Per kind with factors after ``since`` (all without it), at ``values`` (the estimate without):
        (kind, its first factor, whitened residuals, whitened Jacobians, the factors' variable rows)."""
        values = self.variables.values() if values is None else values
        for i, kind in enumerate(self.kinds):
            first = 0 if since is None else since.factors[i]
            index = kind.index.view[first:]
            if not len(index):
                continue
            at = [values[position][index[:, j]] for j, position in enumerate(self._positions[i])]
            r, blocks = kind.residuals(at, first, jacobians)
            yield kind, first, r, blocks, index

    def error(self, values: Values | None = None) -> float:
        """Σ of each factor's error (s_i e²/2, or s_i ρ(e) where robust): GTSAM's graph.error."""
        total = 0.0
        for kind, first, r, _, _ in self._residuals(values, None, False):
            total += float(kind.error_and_weight(r, first)[0].sum())
        return total

    def whitened(self, kinds: tuple[FactorKind, ...], since: Checkpoint | None = None) -> list[np.ndarray]:
        """The whitened residuals r_i/σ_i of the factors of each of ``kinds`` (those after ``since``, all
        without it) at the estimate, weights aside."""
        values = self.variables.values()
        out = []
        for kind in kinds:
            i = self.kinds.index(kind)
            first = 0 if since is None else since.factors[i]
            index = kind.index.view[first:]
            at = [values[position][index[:, j]] for j, position in enumerate(self._positions[i])]
            out.append(kind.residuals(at, first, False)[0] if len(index) else np.zeros((0, kind.residual_width)))
        return out

    def linearize(self, since: Checkpoint | None = None, values: Values | None = None
                  ) -> tuple[sp.csc_matrix, np.ndarray, float]:
        """A = Jᵀ (dim × rows, CSC), b (rows,) and the error, at the estimate (or at ``values``).

        With ``since``, of the factors added after it only. Each factor's rows are scaled by
        √(s_i w(e_i)) (iteratively reweighted least squares, as GTSAM's Robust noise model
        whitens a system).
        """
        datas, indices, counts, bs = [], [], [], []
        error = 0.0
        for kind, first, r, blocks, index in self._residuals(values, since, True):
            assert blocks is not None
            e, w = kind.error_and_weight(r, first)
            error += float(e.sum())
            root = np.sqrt(w)
            r = r * root[:, None]
            blocks = blocks * root[:, None, None]
            parts = [self.variables.block(key).columns(index[:, j]) for j, key in enumerate(kind.keys)]
            cols = np.concatenate(parts, axis=1)
            # CHOLMOD wants each column's rows ascending: the older variable first (two at most so far)
            assert len(parts) <= 2, "order a factor's variables by offset"
            if len(parts) == 2 and (later := parts[1][:, 0] < parts[0][:, 0]).any():
                width = parts[0].shape[1]
                cols = np.where(later[:, None], np.concatenate(parts[::-1], axis=1), cols)
                blocks = np.where(later[:, None, None],
                                  np.concatenate([blocks[:, :, width:], blocks[:, :, :width]], axis=2), blocks)
            datas.append(blocks.ravel())
            indices.append(np.broadcast_to(cols[:, None, :], blocks.shape).ravel())
            counts.append(np.full(r.size, blocks.shape[2]))
            bs.append(r.ravel())
        indptr = np.concatenate([[0], np.cumsum(np.concatenate(counts))])
        b = np.concatenate(bs)
        a = sp.csc_matrix((np.concatenate(datas), np.concatenate(indices), indptr), shape=(self.dim, len(b)))
        return a, b, error

    def retract(self, delta: np.ndarray, base: Values | None = None) -> Values:
        """The estimate (or ``base``) moved by δ, indexed by state offset."""
        return self.variables.retract(delta, self.variables.values() if base is None else base)

    def set_estimate(self, values: Values) -> None:
        self.variables.set_values(values)

    @property
    def nbytes(self) -> int:
        return self.variables.nbytes + sum(kind.nbytes for kind in self.kinds)
