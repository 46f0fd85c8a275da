"""The factors of the SE(2) model: whitened residuals, their Jacobians, robust kernels.

Every factor is a row of an array, so that a whole kind is evaluated at once.
Jacobians are taken with respect to the pose's own coordinates (x, y, θ) and a
landmark's (x, y), the ones the solver updates additively. Residuals follow GTSAM:

- prior on p with mean m: r = log(m⁻¹ ∘ p) (``PriorFactorPose2``)
- between p_a and p_b (odometry, loop closure) measuring m: r = log(m⁻¹ ∘ a⁻¹ ∘ b)
  (``BetweenFactorPose2``)
- bearing-range from p to landmark l measuring (range, bearing): with
  q = R(θ)ᵀ (l - t), r = (wrap(atan2(q_y, q_x) - bearing), ‖q‖ - range)
  (``BearingRangeFactor2D``; its order, bearing first)

Each residual is whitened by its standard deviations, r / σ. A robust kernel
(GTSAM's ``noiseModel.Robust``) acts on the whitened norm e = ‖r / σ‖: the factor's
error is ρ(e) instead of e²/2, and Gauss-Newton weighs its rows by √w(e).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .geometry import between, log, log_jacobian, wrap

# a landmark closer to its pose than this gets a bearing Jacobian of this scale, not ∞
_MIN_RANGE_SQUARED = 1e-18


def _unrotate(theta: np.ndarray) -> np.ndarray:
    """blockdiag(R(θ)ᵀ, 1) as (..., 3, 3): how the frame of a pose sees a world delta."""
    c, s = np.cos(theta), np.sin(theta)
    out = np.zeros((*np.shape(theta), 3, 3))
    out[..., 0, 0], out[..., 0, 1] = c, s
    out[..., 1, 0], out[..., 1, 1] = -s, c
    out[..., 2, 2] = 1.0
    return out


def prior_residual(p: np.ndarray, mean: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """r = log(m⁻¹ ∘ p) and ∂r/∂p, for (k, 3) arrays."""
    e = between(mean, p)
    return log(e), log_jacobian(e) @ _unrotate(mean[..., 2])


def between_error(a: np.ndarray, b: np.ndarray, measured: np.ndarray) -> np.ndarray:
    """r = log(m⁻¹ ∘ a⁻¹ ∘ b) alone (no Jacobians), for (k, 3) arrays: the same sums as
    ``log(between(measured, between(a, b)))`` in fewer passes (the error of every factor
    is evaluated often)."""
    ca, sa = np.cos(a[:, 2]), np.sin(a[:, 2])
    cm, sm = np.cos(measured[:, 2]), np.sin(measured[:, 2])
    dx, dy = b[:, 0] - a[:, 0], b[:, 1] - a[:, 1]
    hx = ca * dx + sa * dy - measured[:, 0]
    hy = ca * dy - sa * dx - measured[:, 1]
    e = np.empty((len(a), 3))
    e[:, 0] = cm * hx + sm * hy
    e[:, 1] = cm * hy - sm * hx
    e[:, 2] = b[:, 2] - a[:, 2] - measured[:, 2]
    return log(e)


def between_residual(
    a: np.ndarray, b: np.ndarray, measured: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """r = log(m⁻¹ ∘ a⁻¹ ∘ b), ∂r/∂a and ∂r/∂b, for (k, 3) arrays.

    With h = a⁻¹ ∘ b: ∂h/∂b = blockdiag(R_aᵀ, 1), ∂h/∂t_a = -R_aᵀ, ∂h_t/∂θ_a = (h_y, -h_x)
    and ∂h_θ/∂θ_a = -1; e = m⁻¹ ∘ h adds blockdiag(R_mᵀ, 1) and log its Jacobian.
    """
    h = between(a, b)
    e = between(measured, h)
    outer = log_jacobian(e) @ _unrotate(measured[:, 2])
    dh_db = _unrotate(a[:, 2])
    dh_da = -dh_db
    dh_da[:, 0, 2] = h[:, 1]
    dh_da[:, 1, 2] = -h[:, 0]
    return log(e), outer @ dh_da, outer @ dh_db


def bearing_range_residual(
    p: np.ndarray, landmark: np.ndarray, measured: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """r = (bearing error, range error), ∂r/∂p (k, 2, 3) and ∂r/∂l (k, 2, 2).

    measured is (k, 2) of (range, bearing). With d = l - t and ρ = ‖d‖: the bearing
    atan2(d_y, d_x) - θ has gradient (-d_y, d_x)/ρ² in l and -1 in θ; the range
    has gradient dᵀ/ρ in l; both have the opposite gradient in t.
    """
    d = landmark - p[:, :2]
    rho2 = np.maximum(np.einsum("ij,ij->i", d, d), _MIN_RANGE_SQUARED)
    rho = np.sqrt(rho2)
    r = np.stack(
        [wrap(np.arctan2(d[:, 1], d[:, 0]) - p[:, 2] - measured[:, 1]), rho - measured[:, 0]], axis=1
    )
    jl = np.empty((len(p), 2, 2))
    jl[:, 0, 0], jl[:, 0, 1] = -d[:, 1] / rho2, d[:, 0] / rho2
    jl[:, 1, 0], jl[:, 1, 1] = d[:, 0] / rho, d[:, 1] / rho
    jp = np.zeros((len(p), 2, 3))
    jp[:, :, :2] = -jl
    jp[:, 0, 2] = -1.0
    return r, jp, jl


@dataclass(frozen=True)
class Kernel:
    """A robust kernel of GTSAM's ``noiseModel.mEstimator`` on the whitened norm e ≥ 0.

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
    whitened: np.ndarray, robust: np.ndarray | None, kernel: Kernel | None
) -> tuple[np.ndarray, np.ndarray]:
    """Each factor's error (e²/2, or ρ(e) where robust) and its row weight w(e) (1 where not)."""
    squared = np.einsum("ij,ij->i", whitened, whitened)
    error = 0.5 * squared
    weight = np.ones(len(squared))
    if kernel is not None and robust is not None and robust.any():
        e = np.sqrt(squared[robust])
        error[robust] = kernel.loss(e)
        weight[robust] = kernel.weight(e)
    return error, weight
