"""The sparse prior's reads against Σ₀ = Ω⁻¹ and m₀ = Ω⁻¹ ξ computed densely."""

from __future__ import annotations

import numpy as np
import pytest

from slam_service.engine.point.sparse_prior import SparsePrior
from tests.engine.test_supernodal import information


@pytest.mark.parametrize(("poses", "landmarks", "seed"), [(3, 1, 0), (20, 60, 1), (150, 250, 2)])
def test_block_and_shifted_of_are_the_dense_prior_s(poses: int, landmarks: int, seed: int) -> None:
    """Anchors taken one by one (their Σ₀ row checked as they come), then Σ₀[i, a], Σ₀[i, i] and
    m₀[i] + Σ₀[i, a] shift for sets i: one landmark, repeats, neighbours, random."""
    n = poses + landmarks
    omega = information(n, seed)
    rng = np.random.default_rng(seed)
    xi = rng.normal(size=(n, 2))
    prior = SparsePrior(omega, xi, poses, landmarks)
    dense = omega.toarray()
    sigma = np.linalg.inv(dense)[poses - 1 :, poses - 1 :]  # prior index 0: the newest pose
    mean = np.linalg.solve(dense, xi)[poses - 1 :]
    anchors: list[int] = []
    for i in [0, *rng.permutation(np.arange(1, landmarks + 1))[: min(landmarks, 30)].tolist()]:
        b, variance = prior.anchor(i, np.array(anchors, dtype=np.intp))
        np.testing.assert_allclose(b, sigma[i, anchors], rtol=0, atol=1e-9)
        assert variance == pytest.approx(sigma[i, i], abs=1e-9)
        anchors.append(i)
    a = np.array(anchors, dtype=np.intp)
    shift = rng.normal(size=(len(a), 2))
    sets = [[landmarks], [1, 1, landmarks], list(range(1, min(landmarks, 12) + 1)),
            rng.integers(1, landmarks + 1, 40).tolist(), anchors[1:4] or [1]]
    for i in sets:
        cross, own = prior.block(i, a)
        np.testing.assert_allclose(cross, sigma[np.ix_(i, a)], rtol=0, atol=1e-9)
        np.testing.assert_allclose(own, sigma[np.ix_(i, i)], rtol=0, atol=1e-9)
        shifted = prior.shifted_of(np.array(i, dtype=np.intp), shift)
        np.testing.assert_allclose(shifted, mean[i] + sigma[np.ix_(i, a)] @ shift, rtol=0, atol=1e-9)
    prior.clear_anchors()
    cross, own = prior.block([landmarks, 1], np.empty(0, dtype=np.intp))
    assert cross.shape == (2, 0)
    np.testing.assert_allclose(own, sigma[np.ix_([landmarks, 1], [landmarks, 1])], rtol=0, atol=1e-9)
