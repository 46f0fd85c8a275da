"""A growing Gaussian in moment form with one covariance for both axes.

N(μ, P ⊗ I₂): μ has a column per axis, P is shared because the model never mixes
x and y and weighs them alike. Variable 0 is the robot's newest pose.

A sighting ``v_j - v_0 = z`` with variance r, h = e_j - e_0, is a Kalman update:
``g = P h``, ``s = hᵀ g + r``, ``μ += g (z - hᵀ μ) / s``, ``P -= g gᵀ / s``; k of
them at once are one rank-k update with ``S = H P Hᵀ + R``.

P is kept as ``P₀ - U Vᵀ``: a sighting only needs two rows of P, so its update
goes into new columns of U and V, O(n k), and reaches P₀ as one matrix product
once ``RANK`` columns are in (or at a fold) instead of a pass over all of P per
sighting. When that happens depends on the steps alone, never on what was
read, so the same steps give the same floats.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import blas

RANK = 16  # columns of U and V before they are applied to P₀


class Gaussian:
    def __init__(self, capacity: int = 16) -> None:
        self._mean = np.zeros((capacity, 2))
        self._cov = np.zeros((capacity, capacity))  # P₀
        self._u = np.zeros((capacity, RANK))
        self._v = np.zeros((capacity, RANK))
        self._rank = 0
        self.size = 0

    @property
    def mean(self) -> np.ndarray:
        return self._mean[: self.size]

    @property
    def cov(self) -> np.ndarray:
        """P (a new array unless every update is applied: read it, do not write it)."""
        n, r = self.size, self._rank
        if r == 0:
            return self._cov[:n, :n]
        return self._cov[:n, :n] - self._u[:n, :r] @ self._v[:n, :r].T

    def nbytes(self) -> int:
        """Bytes of the arrays held (capacity, not size)."""
        return self._mean.nbytes + self._cov.nbytes + self._u.nbytes + self._v.nbytes

    def nbytes_with(self, size: int) -> int:
        """:meth:`nbytes` once ``size`` variables have been held."""
        capacity = len(self._mean)
        while capacity < size:
            capacity *= 2
        return 8 * capacity * (2 + capacity + 2 * RANK)

    def row(self, i: int) -> np.ndarray:
        """P[i, :], in O(n k)."""
        n, r = self.size, self._rank
        if r == 0:
            return self._cov[i, :n].copy()
        return self._cov[i, :n] - self._v[:n, :r] @ self._u[i, :r]

    def rows(self, index: np.ndarray) -> np.ndarray:
        """P[index, :], in O(n k) a row."""
        n, r = self.size, self._rank
        block = self._cov[index, :n]
        if r:
            block -= self._u[index, :r] @ self._v[:n, :r].T
        return block

    def dot(self, x: np.ndarray) -> np.ndarray:
        """P x (P is symmetric: also xᵀ P), in O(n² + n k)."""
        n, r = self.size, self._rank
        product = x @ self._cov[:n, :n]
        if r:
            product -= self._v[:n, :r] @ (x @ self._u[:n, :r])
        return product

    def apply_updates(self) -> None:
        """P₀ ← P₀ - U Vᵀ, then U and V are empty."""
        n, r = self.size, self._rank
        if r:
            # in place by BLAS, one pass and no temporary (numpy's -= of a product makes both, half the
            # cost of a small map's step): P₀'s first n rows in full width are one C-ordered block, so
            # their transpose is a Fortran one dgemm overwrites, P₀[:n]ᵀ ← P₀[:n]ᵀ - V Uᵀ. The columns past
            # n it writes too are unused: ``append`` writes a variable's row and column whole.
            blas.dgemm(-1.0, self._v[:, :r], self._u[:n, :r], 1.0, self._cov[:n].T, trans_b=True, overwrite_c=True)
            self._rank = 0

    def clear(self) -> None:
        self.size = 0
        self._rank = 0

    def append(self, mean: np.ndarray, cov: np.ndarray, variance: float) -> int:
        """A new variable with this mean, this covariance with the others, and this variance."""
        n = self.size
        if n == len(self._mean):
            self._grow()
        self._mean[n] = mean
        self._cov[n, :n] = cov
        self._cov[:n, n] = cov
        self._cov[n, n] = variance
        self._u[n] = self._v[n] = 0.0  # so that P's new row and column are P₀'s
        self.size = n + 1
        return n

    def shift(self, i: int, dx: float, dy: float, variance: float) -> None:
        """v_i ← v_i + (dx, dy) + noise of this variance (its correlations stay)."""
        self._mean[i, 0] += dx
        self._mean[i, 1] += dy
        self._cov[i, i] += variance

    def observe(self, index: list[int], z: list[tuple[float, float]], variance: list[float]) -> None:
        """Condition on ``v_index - v_0 = z`` (k indices, k rows of z, k variances)."""
        k, mean = len(index), self.mean
        if self._rank + k > RANK:
            self.apply_updates()
        if k == 1:  # the usual sighting: a rank-one update, in vectors and scalars only
            (i,), ((zx, zy),), (r,) = index, z, variance
            g = self.row(i) - self.row(0)  # h P
            s = g.item(i) - g.item(0) + r  # h P hᵀ + r
            gain = g / s
            (xi, yi), (x0, y0) = mean[i].tolist(), mean[0].tolist()
            mean += np.multiply.outer(gain, (zx - (xi - x0), zy - (yi - y0)))
            self._collect(gain[:, None], g[:, None])
            return
        at = np.array(index)
        rows = self.rows(np.concatenate(([0], at)))
        g = rows[1:] - rows[0]  # H P, k x n (P is symmetric)
        S = g[:, at] - g[:, :1]  # H P Hᵀ
        S.flat[:: k + 1] += variance
        innovation = np.array(z) - (mean[at] - mean[0])
        # k is small: invert S directly rather than through a threaded LAPACK solve
        gain = np.linalg.inv(S) @ g
        mean += gain.T @ innovation
        self._collect(gain.T, g.T)

    def _collect(self, u: np.ndarray, v: np.ndarray) -> None:
        """P ← P - u vᵀ, as new columns of U and V (straight into P₀ if they would not fit)."""
        n, r, k = self.size, self._rank, u.shape[1]
        if k > RANK:
            self._cov[:n, :n] -= u @ v.T
            return
        self._u[:n, r : r + k] = u
        self._v[:n, r : r + k] = v
        self._rank = r + k

    def _grow(self) -> None:
        n = self.size
        mean = np.zeros((2 * n, 2))
        mean[:n] = self._mean
        cov = np.zeros((2 * n, 2 * n))
        cov[:n, :n] = self._cov
        u, v = np.zeros((2 * n, RANK)), np.zeros((2 * n, RANK))
        u[:n], v[:n] = self._u, self._v
        self._mean, self._cov, self._u, self._v = mean, cov, u, v
