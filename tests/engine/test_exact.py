"""The online estimate is the batch estimate, after every step."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from clients.robot import make_data
from slam_service.engine import GraphSLAM
from slam_service.engine.point.gaussian import RANK

from .reference import dense_solve, sparse_solve

# The two priors a fold can leave: dense (Σ₀, the default for small maps) and sparse (Ω factored, for
# large ones), the sparse one forced from the first fold on, with a small active set to fold often.
PRIORS: dict[str, dict[str, Any]] = {"dense": {}, "sparse": {"sparse_above": 0, "sparse_active_limit": 12}}
prior = pytest.mark.parametrize("prior", list(PRIORS))


def assert_matches(slam: GraphSLAM, data: Any, world_size: float, tol: float=1e-9, **model: Any) -> None:
    """poses(), landmarks() and the newest pose against a sparse batch solve."""
    start = slam.settings.start
    poses, landmarks = sparse_solve(data, start, slam.settings.motion_noise,
                                    slam.settings.measurement_noise, slam.settings.noise_model)
    scale = tol * world_size
    np.testing.assert_allclose(slam.poses(), poses, rtol=0, atol=scale)
    estimate = slam.landmarks()
    assert estimate.keys() == landmarks.keys()
    for ident, value in landmarks.items():
        np.testing.assert_allclose(estimate[ident], value, rtol=0, atol=scale)


@pytest.mark.parametrize("seed", range(5))
def test_notebook_world_matches_the_dense_notebook_solve_after_every_step(seed: int) -> None:
    world = make_data(20, 5, 100.0, 50.0, 2.0, 2.0, 20.0, seed=seed)
    slam = GraphSLAM(world_size=100.0, motion_noise=2.0, measurement_noise=2.0)
    for t, (measurements, motion) in enumerate(world.data):
        newest = slam.step(measurements, motion)
        if not any(m for m, _ in world.data[: t + 1]):
            continue  # no landmark yet: the dense Ω of the notebook would be singular
        mu, omega, xi, ids = dense_solve(world.data[: t + 1], (50.0, 50.0), 2.0, 2.0)
        assert ids == slam.landmark_ids
        np.testing.assert_allclose(slam.mu(), mu, rtol=0, atol=1e-7)
        np.testing.assert_allclose(newest, mu[2 * (t + 1) : 2 * (t + 2)], rtol=0, atol=1e-7)
        dense_omega, engine_xi = slam.information()
        np.testing.assert_array_equal(dense_omega.toarray(), omega)
        np.testing.assert_allclose(engine_xi, xi, rtol=0, atol=1e-12)


def test_mu_layout_is_poses_then_landmarks_by_first_sighting() -> None:
    slam = GraphSLAM(world_size=10.0, motion_noise=1.0, measurement_noise=1.0)
    slam.step([("b", 1.0, 0.0)], (1.0, 0.0))
    slam.step([("a", 0.0, 2.0), ("b", 0.0, 0.0)], (1.0, 0.0))
    mu = slam.mu()
    assert slam.landmark_ids == ["b", "a"]
    assert mu.shape == (2 * (3 + 2),)
    np.testing.assert_allclose(mu[:6], slam.poses().ravel())
    np.testing.assert_allclose(mu[6:8], slam.landmarks()["b"])
    np.testing.assert_allclose(mu[8:10], slam.landmarks()["a"])
    np.testing.assert_allclose(mu[:2], (5.0, 5.0))  # p_0 pinned at the centre


ids = st.one_of(st.integers(0, 6), st.sampled_from(["north", "tree 7", "5"]))
numbers = st.floats(-60.0, 60.0, allow_nan=False)
noises = st.floats(0.05, 5.0)
measurement = st.one_of(
    st.tuples(ids, numbers, numbers),
    st.tuples(ids, numbers, numbers, noises),
)
step = st.tuples(
    st.lists(measurement, max_size=4),
    st.tuples(numbers, numbers),
    st.one_of(st.none(), noises),
)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    steps=st.lists(step, min_size=1, max_size=30),
    noise_model=st.sampled_from(["seed", "gaussian"]),
    active_limit=st.sampled_from([2, 3, 5, 256]),
    motion_noise=noises,
    measurement_noise=noises,
    sparse_active_limit=st.one_of(st.none(), st.sampled_from([2, 3, 7])),
)
def test_random_worlds_match_a_sparse_batch_solve_after_every_step(
    steps: Any, noise_model: str, active_limit: int, motion_noise: Any, measurement_noise: Any,
    sparse_active_limit: int | None,
) -> None:
    sparse: dict[str, Any]
    sparse = {} if sparse_active_limit is None else {"sparse_above": 0, "sparse_active_limit": sparse_active_limit}
    slam = GraphSLAM(world_size=100.0, motion_noise=motion_noise, measurement_noise=measurement_noise,
                     noise_model=noise_model, active_limit=active_limit, **sparse)
    data = []
    for measurements, motion, own_noise in steps:
        newest = slam.step(measurements, motion, motion_noise=own_noise)
        data.append((measurements, motion, own_noise))
        assert_matches(slam, data, 100.0)
        np.testing.assert_allclose(newest, slam.poses()[-1], rtol=0, atol=1e-7)


@pytest.mark.parametrize(("active_limit", "prior"), [(8, "dense"), (256, "dense"), (8, "sparse")])
def test_a_large_world_matches_a_sparse_batch_solve(active_limit: int, prior: str) -> None:
    world = make_data(2001, 200, 450.0, 50.0, 2.0, 2.0, 20.0, seed=7)
    slam = GraphSLAM(world_size=450.0, active_limit=active_limit, **PRIORS[prior])
    for t, (measurements, motion) in enumerate(world.data):
        slam.step(measurements, motion)
        if t in (99, 999):
            assert_matches(slam, world.data[: t + 1], 450.0)
    assert_matches(slam, world.data, 450.0)


@prior
@pytest.mark.parametrize("active_limit", [8, 256])
def test_steps_with_more_sightings_than_the_pending_updates_hold_match_the_dense_solve(
    active_limit: int, prior: str
) -> None:
    """Every landmark in range of every pose: a step's re-sightings outnumber gaussian.RANK."""
    world = make_data(12, 3 * RANK, 100.0, 200.0, 2.0, 2.0, 20.0, seed=5)
    assert max(len(m) for m, _ in world.data) > RANK
    slam = GraphSLAM(world_size=100.0, active_limit=active_limit, **PRIORS[prior])
    for t, (measurements, motion) in enumerate(world.data):
        slam.step(measurements, motion)
        mu, *_ = dense_solve(world.data[: t + 1], (50.0, 50.0), 2.0, 2.0)
        np.testing.assert_allclose(slam.mu(), mu, rtol=0, atol=1e-7)


@prior
@pytest.mark.parametrize("active_limit", [3, 8, 256])
def test_the_landmarks_of_a_step_alone_match_a_sparse_batch_solve(active_limit: int, prior: str) -> None:
    """landmarks(ids): the ones just sighted (active) and ones seen long ago (passive)."""
    world = make_data(400, 40, 200.0, 40.0, 2.0, 2.0, 15.0, seed=3)
    slam = GraphSLAM(world_size=200.0, active_limit=active_limit, **PRIORS[prior])
    for t, (measurements, motion) in enumerate(world.data):
        slam.step(measurements, motion)
        if t % 50 == 49:
            _, truth = sparse_solve(world.data[: t + 1], (100.0, 100.0), 2.0, 2.0)
            sighted = [m[0] for m in measurements]
            old: list[Any] = slam.landmark_ids[: 5]
            for ids in (sighted, old, old + sighted + old[:2]):
                some = slam.landmarks(ids)
                assert list(some) == list(dict.fromkeys(ids))
                for ident in ids:
                    np.testing.assert_allclose(some[ident], truth[ident], rtol=0, atol=1e-9 * 200.0)


def test_landmarks_of_an_unknown_id_is_a_key_error_naming_it() -> None:
    slam = GraphSLAM(world_size=10.0)
    slam.step([(1, 1.0, 0.0)], (1.0, 0.0))
    with pytest.raises(KeyError, match="'nope'"):
        slam.landmarks([1, "nope"])
    assert slam.landmarks([1]).keys() == {1}


@prior
def test_reading_the_estimate_or_covariances_changes_no_later_float(prior: str) -> None:
    """The service rebuilds a session by replaying its steps, and a replay reads nothing in between."""
    world = make_data(300, 40, 200.0, 40.0, 2.0, 2.0, 15.0, seed=8)
    quiet, read = (GraphSLAM(world_size=200.0, active_limit=16, **PRIORS[prior]) for _ in range(2))
    for t, (measurements, motion) in enumerate(world.data):
        assert quiet.step(measurements, motion) == read.step(measurements, motion)
        if t % 7 == 3:
            read.poses(), read.landmark_covariances(), read.pose_covariance(), read.mu()
            read.landmarks(read.landmark_ids[::3] + [m[0] for m in measurements])
        assert quiet.landmarks() == read.landmarks()
    assert (quiet.poses() == read.poses()).all()


@pytest.mark.parametrize("prior", ["dense", "sparse"])
def test_victoria_park_matches_a_sparse_batch_solve(
    victoria_park: tuple[dict[str, Any], list[dict[str, Any]]], prior: str
) -> None:
    header, steps = victoria_park
    sparse = {"sparse_above": 0} if prior == "sparse" else {}  # the default active set: 7,000 steps
    slam = GraphSLAM(world_size=1.0, motion_noise=header["motion_noise"],
                     measurement_noise=header["measurement_noise"],
                     initial_pose=header["initial_pose"], noise_model="gaussian", **sparse)
    data = [(s["measurements"], s["motion"]) for s in steps]
    for measurements, motion in data:
        slam.step(measurements, motion)
    extent = np.ptp(slam.poses(), axis=0).max()  # the data set has no world size: use the map's
    assert extent > 100.0
    assert_matches(slam, data, extent)


@prior
@pytest.mark.parametrize("active_limit", [3, 256])
def test_covariances_are_the_dense_inverse_of_omega(active_limit: int, prior: str) -> None:
    world = make_data(60, 12, 150.0, 40.0, 2.0, 1.0, 15.0, seed=4)
    slam = GraphSLAM(world_size=150.0, motion_noise=2.0, measurement_noise=1.0, active_limit=active_limit,
                     **PRIORS[prior])
    for t, (measurements, motion) in enumerate(world.data):
        slam.step(measurements, motion)
        if t % 10 == 9 and slam.landmark_ids:
            _, omega, _, ids = dense_solve(world.data[: t + 1], (75.0, 75.0), 2.0, 1.0)
            sigma = np.linalg.inv(omega)
            n = t + 2
            np.testing.assert_allclose(slam.pose_covariance(), sigma[2 * n - 2 : 2 * n, 2 * n - 2 : 2 * n], atol=1e-9)
            np.testing.assert_allclose(slam.pose_covariance(3), sigma[6:8, 6:8], atol=1e-9)
            covariances = slam.landmark_covariances()
            for i, ident in enumerate(ids):
                block = sigma[2 * (n + i) : 2 * (n + i) + 2, 2 * (n + i) : 2 * (n + i) + 2]
                np.testing.assert_allclose(covariances[ident], block, atol=1e-9)


def test_a_map_that_outgrows_the_dense_prior_continues_exactly_on_a_sparse_one() -> None:
    """The first fold past ``sparse_above`` landmarks changes the prior's kind; the estimate stays the batch's."""
    world = make_data(500, 60, 200.0, 40.0, 2.0, 2.0, 15.0, seed=6)
    slam = GraphSLAM(world_size=200.0, active_limit=10, sparse_above=30, sparse_active_limit=25)
    kinds = []
    for t, (measurements, motion) in enumerate(world.data):
        slam.step(measurements, motion)
        kinds.append(slam.sparse)
        if t % 25 == 0 or kinds[-2:] == [False, True]:
            assert_matches(slam, world.data[: t + 1], 200.0)
    assert not kinds[0] and kinds[-1]
    assert len(slam.landmark_ids) > 30
    assert kinds == sorted(kinds)  # dense, then sparse for good


def test_a_negative_sparse_above_is_refused_by_name() -> None:
    with pytest.raises(ValueError, match="sparse_above"):
        GraphSLAM(world_size=100.0, sparse_above=-1)
