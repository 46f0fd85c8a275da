"""Both priors answer the frontier's questions alike: against a dense inverse of the problem's Ω.

A frontier is driven through a world's steps, then folded: after the fold its
prior must hold N(m₀, Σ₀) over the newest pose and every landmark, the marginal
of the batch problem, whichever strategy holds it (the dense one with its fold's
update still owed, then paid).
"""

from __future__ import annotations

import numpy as np
import pytest

from clients.robot import World, make_data
from slam_service.engine.point.constraints import Constraints
from slam_service.engine.point.dense_prior import DensePrior
from slam_service.engine.point.frontier import Frontier
from slam_service.engine.point.prior import Prior
from slam_service.engine.point.sparse_prior import SparsePrior

from .reference import triplets

START, NOISE = (100.0, 100.0), 2.0  # seed noise model: a variance of 2, a weight of 1/2


def driven(world: World, kind: str, fold_every: int) -> tuple[Frontier, Constraints]:
    """A frontier and the problem after ``world``'s steps, folded every ``fold_every`` steps and at the end."""
    problem = Constraints(START)
    frontier = Frontier(DensePrior(START, 1.0, active_limit=1000))
    index: dict[int, int] = {}
    for t, (measurements, (dx, dy)) in enumerate(world.data):
        for ident, mx, my in measurements:
            if ident in index:
                frontier.observe([frontier.position(index[ident])], [(mx, my)], [NOISE])
            else:
                index[ident] = frontier.new_landmark(mx, my, NOISE)
            problem.add_sightings(t, [index[ident]], [mx], [my], [1.0 / NOISE])
        frontier.move(dx, dy, NOISE)
        problem.add_motion(dx, dy, 1.0 / NOISE)
        frontier.maintain()
        if (t + 1) % fold_every == 0 or t + 1 == len(world.data):
            if kind == "sparse" and frontier.landmarks:
                frontier = Frontier(SparsePrior.of(problem, frontier.landmarks, limit=1000))
            else:
                frontier = frontier.fold(problem)
    return frontier, problem


def marginal(world: World) -> tuple[np.ndarray, np.ndarray]:
    """(m₀, Σ₀) over the newest pose and the landmarks, from a dense inverse of the batch Ω."""
    rows, cols, vals, xi, _ = triplets(world.data, START, NOISE, NOISE)
    n = len(xi)
    omega = np.zeros((n, n))
    np.add.at(omega, (rows, cols), vals)
    sigma = np.linalg.inv(omega)
    keep = np.arange(len(world.data), n)  # the newest pose, then landmarks by first sighting
    return (sigma @ xi)[keep], sigma[np.ix_(keep, keep)]


def assert_answers(prior: Prior, m0: np.ndarray, s0: np.ndarray) -> None:
    size = len(m0)
    assert prior.size == size
    np.testing.assert_allclose(prior.mean[:size], m0, rtol=0, atol=1e-9)
    prior.clear_anchors()
    anchors: list[int] = []
    for i in [0, size - 1, 2, 5, 1]:
        b, variance = prior.anchor(i, np.array(anchors, dtype=np.intp))
        np.testing.assert_allclose(b, s0[i, anchors], rtol=0, atol=1e-9)
        assert variance == pytest.approx(s0[i, i], abs=1e-9)
        anchors.append(i)
    shift = np.random.default_rng(0).normal(size=(len(anchors), 2))
    expected = m0 + s0[:, anchors] @ shift
    np.testing.assert_allclose(prior.shifted(shift), expected[1:], rtol=0, atol=1e-9)
    some = np.array([size - 1, 3, 1])
    np.testing.assert_allclose(prior.shifted_of(some, shift), expected[some], rtol=0, atol=1e-9)
    assert prior.nbytes() > 0


@pytest.mark.parametrize(("kind", "fold_every"), [("dense", 7), ("dense", 1000), ("sparse", 7)])
def test_a_folded_prior_holds_the_batch_marginal_over_the_frontier(kind: str, fold_every: int) -> None:
    world = make_data(40, 12, 200.0, 60.0, NOISE, NOISE, 20.0, seed=3)
    frontier, problem = driven(world, kind, fold_every)
    m0, s0 = marginal(world)
    assert isinstance(frontier.prior, SparsePrior if kind == "sparse" else DensePrior)
    np.testing.assert_allclose(frontier.landmark_means(), m0[1:], rtol=0, atol=1e-9)
    np.testing.assert_allclose(frontier.landmark_variances(problem), np.diagonal(s0)[1:], rtol=0, atol=1e-9)
    np.testing.assert_allclose(frontier.pose_variance(), s0[0, 0], rtol=0, atol=1e-9)
    assert_answers(frontier.prior, m0, s0)  # a dense one with its fold's update owed ...
    for _ in range(60):
        frontier.prior.maintain()
    assert_answers(frontier.prior, m0, s0)  # ... and paid
