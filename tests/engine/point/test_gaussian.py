"""The moment-form Gaussian (engine/point/gaussian.py) against a dense Kalman filter written here.

Every operation is mirrored on a dense mean and covariance with the textbook update
(K = P Hᵀ S⁻¹, μ += K ν, P -= K H P); the kept form P₀ - U Vᵀ, its pending columns and
their application to P₀ in place (through growth past the capacity) must agree with it.
"""

from __future__ import annotations

import numpy as np
import pytest

from slam_service.engine.point.gaussian import RANK, Gaussian


@pytest.mark.parametrize("seed", range(6))
def test_every_operation_agrees_with_a_dense_kalman_filter(seed: int) -> None:
    rng = np.random.default_rng(seed)
    gaussian = Gaussian(capacity=4)
    mean = np.zeros((0, 2))
    cov = np.zeros((0, 0))
    for step in range(120):
        n = len(mean)
        action = rng.integers(4) if n > 1 else 0
        if action == 0:  # a new variable correlated with the others
            m = rng.normal(0, 5, 2)
            c = cov[0] * rng.uniform(0.2, 0.9) if n else np.zeros(0)
            variance = float((c @ np.linalg.pinv(cov) @ c if n else 0.0) + rng.uniform(0.5, 2.0))
            gaussian.append(m, c, variance)
            mean = np.vstack([mean, m])
            cov = np.block([[cov, c[:, None]], [c[None, :], np.array([[variance]])]])
        elif action == 1:  # a motion of variable 0
            d, q = rng.normal(0, 1, 2), float(rng.uniform(0.1, 1.0))
            gaussian.shift(0, float(d[0]), float(d[1]), q)
            mean[0] += d
            cov[0, 0] += q
        elif action == 2:  # k sightings v_j - v_0 = z at once
            k = int(rng.integers(1, min(n - 1, RANK + 3) + 1))
            index = [int(i) for i in rng.choice(np.arange(1, n), size=k, replace=False)]
            z = rng.normal(0, 3, (k, 2))
            variances = rng.uniform(0.05, 1.0, k)
            gaussian.observe(index, [(float(x), float(y)) for x, y in z], variances.tolist())
            h = np.zeros((k, n))
            h[np.arange(k), index] = 1.0
            h[:, 0] -= 1.0
            s = h @ cov @ h.T + np.diag(variances)
            gain = cov @ h.T @ np.linalg.inv(s)
            mean = mean + gain @ (z - h @ mean)
            cov = cov - gain @ h @ cov
        else:  # the pending columns into P₀
            gaussian.apply_updates()
        scale = 1.0 + np.abs(cov).max()
        np.testing.assert_allclose(gaussian.cov, cov, rtol=0, atol=1e-9 * scale, err_msg=f"step {step}")
        np.testing.assert_allclose(gaussian.mean, mean, rtol=0, atol=1e-9 * (1 + np.abs(mean).max()))
    gaussian.apply_updates()
    np.testing.assert_allclose(gaussian.cov, cov, rtol=0, atol=1e-9 * (1.0 + np.abs(cov).max()))
    assert gaussian.size == len(mean) > 4  # it grew past its first capacity
