"""SE(2): poses (x, y, θ) as rows of arrays, composed, related and logged, vectorized.

A pose p = (t, θ) maps a point q of its frame to the world as R(θ) q + t. GTSAM's
Pose2 conventions: ``compose(a, b) = a ∘ b``, ``between(a, b) = a⁻¹ ∘ b``, and
``log`` is SE(2)'s logarithm (GTSAM's ``Pose2.Logmap``): for e = (t, θ),
log e = (V(θ)⁻¹ t, θ) with V(θ)⁻¹ = α(θ) I - β(θ) J, α = (θ/2) cot(θ/2), β = θ/2 and
J the rotation by +90°. Angles come out wrapped to (-π, π].
"""

from __future__ import annotations

import numpy as np

# below this |θ|, α(θ) and α'(θ) from their Taylor series (cot(θ/2) loses digits)
_SMALL_ANGLE = 1e-4


def wrap(theta: np.ndarray | float) -> np.ndarray:
    """θ wrapped to (-π, π]: the angle of the rotation R(θ)."""
    wrapped = np.remainder(np.asarray(theta, dtype=float) + np.pi, 2.0 * np.pi) - np.pi
    return np.where(wrapped == -np.pi, np.pi, wrapped)


def compose(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a ∘ b for (..., 3) arrays: (t_a + R(θ_a) t_b, θ_a + θ_b)."""
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    x = a[..., 0] + c * b[..., 0] - s * b[..., 1]
    y = a[..., 1] + s * b[..., 0] + c * b[..., 1]
    return np.stack([x, y, wrap(a[..., 2] + b[..., 2])], axis=-1)


def between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a⁻¹ ∘ b for (..., 3) arrays: (R(θ_a)ᵀ (t_b - t_a), θ_b - θ_a)."""
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    dx, dy = b[..., 0] - a[..., 0], b[..., 1] - a[..., 1]
    return np.stack([c * dx + s * dy, -s * dx + c * dy, wrap(b[..., 2] - a[..., 2])], axis=-1)


def _alpha(theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """α(θ) = (θ/2) cot(θ/2) and its derivative α'(θ) = cot(θ/2)/2 - (θ/4)/sin²(θ/2)."""
    small = np.abs(theta) < _SMALL_ANGLE
    half = np.where(small, 1.0, theta / 2.0)  # a safe argument where the series is used
    cot = np.cos(half) / np.sin(half)
    alpha = np.where(small, 1.0 - theta * theta / 12.0, half * cot)
    dalpha = np.where(small, -theta / 6.0, 0.5 * cot - 0.5 * half / np.sin(half) ** 2)
    return alpha, dalpha


def log(e: np.ndarray) -> np.ndarray:
    """SE(2)'s logarithm of (..., 3) poses, θ wrapped: (V(θ)⁻¹ t, θ)."""
    theta = wrap(e[..., 2])
    alpha, _ = _alpha(theta)
    beta = theta / 2.0
    x, y = e[..., 0], e[..., 1]
    return np.stack([alpha * x + beta * y, -beta * x + alpha * y, theta], axis=-1)


def log_jacobian(e: np.ndarray) -> np.ndarray:
    """∂ log(e) / ∂(x, y, θ) of e, (..., 3, 3): log is smooth in e away from θ = ±π."""
    theta = wrap(e[..., 2])
    alpha, dalpha = _alpha(theta)
    beta = theta / 2.0
    x, y = e[..., 0], e[..., 1]
    out = np.zeros((*e.shape[:-1], 3, 3))
    out[..., 0, 0] = alpha
    out[..., 0, 1] = beta
    out[..., 0, 2] = dalpha * x + 0.5 * y
    out[..., 1, 0] = -beta
    out[..., 1, 1] = alpha
    out[..., 1, 2] = -0.5 * x + dalpha * y
    out[..., 2, 2] = 1.0
    return out
