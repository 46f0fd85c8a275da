"""The frontier: the exact Gaussian over the newest pose and every landmark.

Eliminating every past pose from Ω μ = ξ leaves the marginal over
``f = (p_t, l_1, ..., l_L)``. It is kept in moment form, a mean ``m`` (one column
per axis) and one covariance Σ shared by both axes, because each kind of
constraint is then cheap and exact (a Kalman filter on a linear model is the
batch solution, not an approximation of it):

- motion ``p_{t+1} = p_t + u`` (variance q): ``m_p += u``, ``Σ_pp += q``; the old
  pose is marginalized for free, since p_{t+1} inherits p_t's correlations.
- a first sighting ``l = p_t + z`` (variance r): a new row, a copy of the pose's,
  with ``Σ_ll = Σ_pp + r``.
- a re-sighting ``l_j - p_t = z`` (variance r), with h = e_j - e_p:
  ``g = Σ h``, ``s = hᵀ g + r``, ``m += g (z - hᵀ m) / s``, ``Σ -= g gᵀ / s``.
  Several at once are one rank-k update with ``S = H Σ Hᵀ + R``.

Index 0 is the pose, landmark i (in order of first sighting) is index i + 1.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import cho_factor, cho_solve

_ROWS = 512  # rows per block of a rank-k update, so no temporary is n x n


class Frontier:
    def __init__(self, pose: tuple[float, float], variance: float) -> None:
        self._capacity = 16
        self._cov = np.zeros((self._capacity, self._capacity))
        self._mean = np.zeros((self._capacity, 2))
        self._cov[0, 0] = variance
        self._mean[0] = pose
        self.size = 1  # 1 + number of landmarks

    @property
    def mean(self) -> np.ndarray:
        """(1 + L, 2) view: row 0 the newest pose, then the landmarks."""
        return self._mean[: self.size]

    @property
    def cov(self) -> np.ndarray:
        """(1 + L, 1 + L) view of Σ, shared by the x and y axes."""
        return self._cov[: self.size, : self.size]

    def pose(self) -> tuple[float, float]:
        x, y = self._mean[0]
        return float(x), float(y)

    def move(self, dx: float, dy: float, variance: float) -> None:
        self._mean[0, 0] += dx
        self._mean[0, 1] += dy
        self._cov[0, 0] += variance

    def add_landmark(self, dx: float, dy: float, variance: float) -> int:
        """A landmark first seen now at ``p_t + (dx, dy)``; returns its index."""
        n = self.size
        if n == self._capacity:
            self._grow()
        cov = self._cov
        cov[n, :n] = cov[0, :n]
        cov[:n, n] = cov[:n, 0]
        cov[n, n] = cov[0, 0] + variance
        self._mean[n, 0] = self._mean[0, 0] + dx
        self._mean[n, 1] = self._mean[0, 1] + dy
        self.size = n + 1
        return n

    def observe(self, index: np.ndarray, z: np.ndarray, variance: np.ndarray) -> None:
        """Re-sightings ``l_index - p_t = z`` (k of them, one rank-k update)."""
        n = self.size
        cov, mean = self._cov[:n, :n], self._mean[:n]
        g = cov[index] - cov[0]  # rows of H Σ (Σ is symmetric), k x n
        s = g[:, index] - g[:, :1]  # H Σ Hᵀ
        s[np.diag_indices_from(s)] += variance
        innovation = z - (mean[index] - mean[0])
        if len(index) == 1:
            gain = g / s[0, 0]  # 1 x n
        else:
            gain = cho_solve(cho_factor(s, check_finite=False), g, check_finite=False)
        mean += gain.T @ innovation
        for r in range(0, n, _ROWS):
            cov[r : r + _ROWS] -= gain[:, r : r + _ROWS].T @ g

    def _grow(self) -> None:
        capacity = 2 * self._capacity
        cov = np.zeros((capacity, capacity))
        cov[: self.size, : self.size] = self.cov
        mean = np.zeros((capacity, 2))
        mean[: self.size] = self.mean
        self._cov, self._mean, self._capacity = cov, mean, capacity
