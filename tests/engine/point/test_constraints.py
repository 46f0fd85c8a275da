"""Ω and ξ as the constraints assemble them, against tests/engine/reference.py's triplets (written apart from
the engine: each constraint adds its 2 x 2 block, summed by a dense accumulation here)."""

from __future__ import annotations

from typing import Any

import numpy as np

from clients.robot import make_data
from slam_service.engine import GraphSLAM

from ..reference import triplets


def with_own_noises(data: list[Any], seed: int) -> list[Any]:
    """Every sighting and motion with a noise of its own, and some landmarks sighted twice in one step (a
    repeated pose-landmark pair, whose two weights Ω sums into one entry)."""
    rng = np.random.default_rng(seed)
    steps = []
    for k, (measurements, motion) in enumerate(data):
        sightings = [[i, dx, dy, float(rng.uniform(0.5, 4.0))] for i, dx, dy in measurements]
        if sightings and k % 3 == 0:
            i, dx, dy, _ = sightings[0]
            sightings.append([i, dx + 0.25, dy - 0.5, float(rng.uniform(0.5, 4.0))])
        steps.append([sightings, list(motion), float(rng.uniform(0.5, 4.0))])
    return steps


def test_omega_and_xi_are_the_sum_of_every_constraints_block() -> None:
    data = with_own_noises(make_data(120, 25, 200.0, 40.0, 2.0, 2.0, 15.0, seed=8).data, seed=8)
    start = (100.0, 100.0)
    slam = GraphSLAM(world_size=200.0, initial_pose=start)
    for measurements, motion, noise in data:
        slam.step(measurements, motion, noise)
    assert any(len({m[0] for m in s}) < len(s) for s, *_ in data)  # a pair repeated within a step
    omega, xi = slam._constraints.axis_information(len(slam.landmark_ids))
    rows, cols, vals, want_xi, ids = triplets(data, start, 2.0, 2.0)
    want = np.zeros(omega.shape)
    np.add.at(want, (rows, cols), vals)
    assert ids == slam.landmark_ids
    np.testing.assert_allclose(omega.toarray(), want, rtol=1e-14, atol=1e-14)
    np.testing.assert_allclose(xi, want_xi, rtol=1e-13, atol=1e-12)
    assert omega.has_canonical_format  # a repeated pair is one entry


def test_before_any_step_omega_is_the_prior_on_the_first_pose() -> None:
    slam = GraphSLAM(world_size=10.0, initial_pose=(3.0, 4.0))
    omega, xi = slam._constraints.axis_information(0)
    assert omega.toarray().tolist() == [[1.0]]
    assert omega.dtype == np.float64
    assert xi.tolist() == [[3.0, 4.0]]
