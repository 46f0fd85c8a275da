"""A growing Gaussian in moment form with one covariance for both axes.

N(μ, P ⊗ I₂): μ has a column per axis, P is shared because the model never mixes
x and y and weighs them alike. Variable 0 is the robot's newest pose.

A sighting ``v_j - v_0 = z`` with variance r, h = e_j - e_0, is a Kalman update:
``g = P h``, ``s = hᵀ g + r``, ``μ += g (z - hᵀ μ) / s``, ``P -= g gᵀ / s``; k of
them at once are one rank-k update with ``S = H P Hᵀ + R``.
"""

from __future__ import annotations

import numpy as np


class Gaussian:
    def __init__(self, capacity: int = 16) -> None:
        self._mean = np.zeros((capacity, 2))
        self._cov = np.zeros((capacity, capacity))
        self.size = 0

    @property
    def mean(self) -> np.ndarray:
        return self._mean[: self.size]

    @property
    def cov(self) -> np.ndarray:
        return self._cov[: self.size, : self.size]

    def clear(self) -> None:
        self.size = 0

    def append(self, mean: np.ndarray, cov: np.ndarray, variance: float) -> int:
        """A new variable with this mean, this covariance with the others, and this variance."""
        n = self.size
        if n == len(self._mean):
            self._grow()
        self._mean[n] = mean
        self._cov[n, :n] = cov
        self._cov[:n, n] = cov
        self._cov[n, n] = variance
        self.size = n + 1
        return n

    def shift(self, i: int, dx: float, dy: float, variance: float) -> None:
        """v_i ← v_i + (dx, dy) + noise of this variance (its correlations stay)."""
        self._mean[i, 0] += dx
        self._mean[i, 1] += dy
        self._cov[i, i] += variance

    def observe(self, index: list[int], z: list[tuple[float, float]], variance: list[float]) -> None:
        """Condition on ``v_index - v_0 = z`` (k indices, k rows of z, k variances)."""
        cov, mean = self.cov, self.mean
        if len(index) == 1:  # the usual sighting: a rank-one update, in vectors and scalars only
            (i,), ((zx, zy),), (r,) = index, z, variance
            g = cov[i] - cov[0]  # h P
            s = g[i] - g[0] + r  # h P hᵀ + r
            gain = g / s
            mean += np.multiply.outer(gain, (zx - (mean[i, 0] - mean[0, 0]), zy - (mean[i, 1] - mean[0, 1])))
            cov -= np.multiply.outer(gain, g)
            return
        at = np.array(index)
        g = cov[at] - cov[0]  # H P, k x n (P is symmetric)
        S = g[:, at] - g[:, :1]  # H P Hᵀ
        S.flat[:: len(at) + 1] += variance
        innovation = np.array(z) - (mean[at] - mean[0])
        # k is small: invert S directly rather than through a threaded LAPACK solve
        gain = np.linalg.inv(S) @ g
        mean += gain.T @ innovation
        cov -= gain.T @ g

    def _grow(self) -> None:
        n = self.size
        mean = np.zeros((2 * n, 2))
        mean[:n] = self._mean
        cov = np.zeros((2 * n, 2 * n))
        cov[:n, :n] = self._cov
        self._mean, self._cov = mean, cov
