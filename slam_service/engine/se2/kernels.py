"""Robust kernels (GTSAM's ``noiseModel.mEstimator``) on a factor's whitened norm e = ‖r / σ‖.

A robust factor's error is ρ(e) instead of e²/2, and Gauss-Newton weighs its rows by
√w(e) with w = ρ'(e)/e (iteratively reweighted least squares, as GTSAM's
``noiseModel.Robust`` whitens a system). A factor kind holds one kernel (or none)
and says which of its rows it applies to.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Kernel:
    """ρ and w on e ≥ 0, with the kernel's scale c:

    - huber: ρ(e) = e²/2 for e ≤ c, c e - c²/2 beyond; w(e) = 1 for e ≤ c, c/e beyond
    - cauchy: ρ(e) = (c²/2) log(1 + e²/c²); w(e) = c² / (c² + e²)
    """

    name: str
    scale: float

    def loss(self, e: np.ndarray) -> np.ndarray:
        c = self.scale
        if self.name == "huber":
            return np.where(e <= c, 0.5 * e * e, c * e - 0.5 * c * c)
        return 0.5 * c * c * np.log1p((e / c) ** 2)

    def weight(self, e: np.ndarray) -> np.ndarray:
        c = self.scale
        if self.name == "huber":
            return np.where(e <= c, 1.0, c / np.maximum(e, c))
        return c * c / (c * c + e * e)


KERNELS = ("huber", "cauchy")


def error_and_weight(
    whitened: np.ndarray, robust: np.ndarray, kernel: Kernel | None
) -> tuple[np.ndarray, np.ndarray]:
    """Each factor's error (e²/2, or ρ(e) where ``robust``) and its row weight w(e) (1 where not)."""
    squared = np.einsum("ij,ij->i", whitened, whitened)
    error = 0.5 * squared
    weight = np.ones(len(squared))
    if kernel is not None and robust.any():
        e = np.sqrt(squared[robust])
        error[robust] = kernel.loss(e)
        weight[robust] = kernel.weight(e)
    return error, weight
