"""nbytes(): what the engine holds, and a bound, before a step, on what it will hold after it."""

from __future__ import annotations

from typing import Any

import pytest

from clients.robot import make_data
from slam_service.engine import GraphSLAM


@pytest.mark.parametrize(("active_limit", "sparse"), [(3, {}), (16, {}), (128, {}),
                                                     (8, {"sparse_above": 0, "sparse_active_limit": 30}),
                                                     (8, {"sparse_above": 20, "sparse_active_limit": 5})])
def test_the_bound_before_a_step_holds_after_it(active_limit: int, sparse: dict[str, Any]) -> None:
    world = make_data(600, 60, 200.0, 40.0, 2.0, 2.0, 15.0, seed=8)
    slam = GraphSLAM(world_size=200.0, active_limit=active_limit, **sparse)
    for measurements, motion in world.data:
        step = slam.settings.parse_step(measurements, motion)
        before, bound = slam.nbytes(), slam.nbytes(step)
        assert bound >= before
        slam.apply(step)
        assert slam.nbytes() <= bound
    assert slam.sparse == bool(sparse)


def test_nbytes_counts_the_dense_prior_over_every_landmark() -> None:
    """A small map's frontier holds Σ₀ over the pose and every landmark: at least 8 (L + 1)² bytes."""
    world = make_data(400, 80, 300.0, 50.0, 2.0, 2.0, 20.0, seed=2)
    slam = GraphSLAM(world_size=300.0, active_limit=8)
    for measurements, motion in world.data:
        slam.step(measurements, motion)
    landmarks = len(slam.landmark_ids)
    assert landmarks == 80
    assert slam.nbytes() >= 8 * (landmarks + 1) ** 2


def test_a_step_with_a_hundred_new_landmarks_raises_the_bound_by_their_covariance() -> None:
    slam = GraphSLAM(world_size=100.0)
    slam.step([(0, 1.0, 1.0)], (1.0, 0.0))
    step = slam.settings.parse_step([(i, float(i % 10), 1.0) for i in range(1, 101)], (1.0, 0.0))
    assert slam.nbytes(step) - slam.nbytes() >= 8 * 101**2


def test_a_sparse_prior_holds_far_less_than_the_dense_one_would() -> None:
    """Ω's factor grows like n log n, Σ₀ like L²: at 1,500 landmarks the whole engine is a fraction of Σ₀."""
    world = make_data(3000, 1500, 1100.0, 50.0, 2.0, 2.0, 20.0, seed=1)
    slam = GraphSLAM(world_size=1100.0, sparse_above=0, sparse_active_limit=64)
    for measurements, motion in world.data:
        slam.step(measurements, motion)
    landmarks = len(slam.landmark_ids)
    assert slam.sparse
    assert landmarks > 1000
    assert slam.nbytes() < 8 * (landmarks + 1) ** 2 / 3
