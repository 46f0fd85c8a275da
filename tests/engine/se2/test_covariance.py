"""Joint marginal covariances from the kept factor against a dense inverse of JᵀJ built here.

J is the reference's (reference.py: central differences of its own residuals, rows
reweighted by its own kernels), at the point the engine says its factor was
linearized at; JᵀJ and its inverse are dense numpy.
"""

import math
from typing import Any

import numpy as np
import pytest

from slam_service.engine.se2 import SE2SLAM, SE2Settings
from slam_service.engine.se2.variables import Key, LandmarkKey, PoseKey

from .conftest import load
from .reference import Graph
from .test_solve import SQUARE, run, square


def linearization_point(slam: SE2SLAM) -> np.ndarray:
    """x̄ in the reference's layout (poses, then landmarks in first-seen order)."""
    poses, landmarks = (rows.view for rows in slam.solver.lin)
    return np.concatenate([poses.ravel(), landmarks.ravel()])


def estimate(slam: SE2SLAM) -> np.ndarray:
    return np.concatenate([slam.poses().ravel(), np.ravel(list(slam.landmarks().values()))])


def dense_covariance(graph: Graph, x: np.ndarray, keys: list[Key]) -> np.ndarray:
    """(JᵀJ)⁻¹ at x, its rows and columns of ``keys``."""
    _, j = graph.system(x)
    inverse = np.linalg.inv(j.T @ j)
    names = list(graph.ids)
    index = np.concatenate([
        np.arange(3 * key.index, 3 * key.index + 3) if isinstance(key, PoseKey)
        else 3 * graph.n_poses + 2 * names.index(key.id) + np.arange(2) for key in keys])
    return inverse[np.ix_(index, index)]


KEYS: list[Key] = [PoseKey(12), LandmarkKey("a"), PoseKey(3), LandmarkKey("7"), PoseKey(0)]


@pytest.mark.parametrize("robust", [None, {"kernel": "cauchy", "scale": 1.0}, {"kernel": "huber", "scale": 0.5}])
def test_the_joint_covariance_of_a_few_variables_is_the_dense_inverse(robust: dict[str, Any] | None) -> None:
    steps = square()
    steps[6]["measurements"][1][1] += 0.5  # a poor range, that a kernel weighs down
    settings = {**SQUARE, "robust": robust}
    slam = run(settings, steps)
    graph = Graph(settings, steps)
    joint = slam.covariance(KEYS)
    assert joint.shape == (13, 13)
    expected = dense_covariance(graph, linearization_point(slam), KEYS)
    np.testing.assert_allclose(joint, expected, rtol=1e-7, atol=1e-9 * np.abs(expected).max())
    # the parts the service reads are blocks of it
    np.testing.assert_allclose(slam.pose_covariance(), joint[:3, :3], rtol=1e-12)
    np.testing.assert_allclose(slam.landmark_covariances()["7"], joint[8:10, 8:10], rtol=1e-12)
    assert list(slam.landmark_covariances()) == ["a", "7"]
    np.testing.assert_array_equal(joint, joint.T)


def test_factors_not_in_the_factor_yet_join_a_copy_and_nothing_changes() -> None:
    steps = square()
    leaves: list[dict[str, Any]] = [{"measurements": [["far", 3.0, 0.4]], "motion": [0.5, 0.0, 0.1]},
                                    {"motion": [0.5, 0.1, 0.0]}]
    slam = run(SQUARE, steps + leaves)
    assert slam.solver.pending is not None  # the leaves' factors wait for the next step that solves
    keys: list[Key] = [PoseKey(14), LandmarkKey("far"), PoseKey(12)]
    expected = dense_covariance(Graph(SQUARE, steps + leaves), linearization_point(slam), keys)
    np.testing.assert_allclose(slam.covariance(keys), expected, rtol=1e-7, atol=1e-12)
    # asking changed nothing: the engine goes on as one that was never asked
    more: list[dict[str, Any]] = square()[:4]
    for step in more:
        slam.step(step)
    unasked = run(SQUARE, steps + leaves + more)
    assert slam.poses().tobytes() == unasked.poses().tobytes() and slam.landmarks() == unasked.landmarks()


def test_without_a_factor_the_covariance_is_at_the_estimate() -> None:
    prior = [1e-3, 2e-3, 0.01]
    fresh = SE2SLAM(SE2Settings.parse({"prior_noise": prior}))
    np.testing.assert_allclose(fresh.pose_covariance(), np.diag(np.square(prior)), rtol=1e-12)
    assert fresh.landmark_covariances() == {}
    slam = run(SQUARE, square())
    slam.solver.factor = None  # as after a step that failed
    keys: list[Key] = [PoseKey(12), LandmarkKey("a")]
    expected = dense_covariance(Graph(SQUARE, square()), estimate(slam), keys)
    np.testing.assert_allclose(slam.covariance(keys), expected, rtol=1e-7, atol=1e-12)


def test_a_dataset_s_landmarks_and_poses_far_apart() -> None:
    settings, steps = load("example")
    slam = run(settings, steps)
    graph = Graph(settings, steps)
    ids = list(graph.ids)
    keys: list[Key] = [PoseKey(len(steps)), LandmarkKey(ids[0]), PoseKey(len(steps) // 2), LandmarkKey(ids[-1])]
    expected = dense_covariance(graph, linearization_point(slam), keys)
    np.testing.assert_allclose(slam.covariance(keys), expected, rtol=1e-6, atol=1e-9 * np.abs(expected).max())
    # the estimate's own JᵀJ is near (x = x̄ ⊕ δ, δ small), not equal
    at_estimate = dense_covariance(graph, estimate(slam), keys)
    assert np.abs(slam.covariance(keys) - at_estimate).max() < 0.1 * np.abs(at_estimate).max()


def test_an_unknown_key_is_a_key_error() -> None:
    slam = run(SQUARE, square()[:2])
    with pytest.raises(KeyError):
        slam.covariance([PoseKey(5)])
    with pytest.raises(KeyError):
        slam.covariance([LandmarkKey("nowhere")])
    assert slam.covariance([]).shape == (0, 0)
    assert math.isfinite(float(slam.covariance([PoseKey(2)]).sum()))


def test_a_step_s_pose_read_then_its_joint_read_reuse_the_pose_s_solve_across_pending_leaves() -> None:
    """A decision's two reads (the newest pose, then the pose with candidates) against the dense inverse:
    with every factor in the factor, with two steps of leaves pending (a pose and a landmark seen from
    it not in the factor yet, chained to an old pose), and after a step that changes the factor."""
    steps = square()
    leaves: list[dict[str, Any]] = [{"measurements": [["far", 3.0, 0.4]], "motion": [0.5, 0.0, 0.1]},
                                    {"measurements": [["farther", 2.0, -0.3]], "motion": [0.5, 0.1, 0.0]}]
    solving: list[dict[str, Any]] = [{"measurements": [["far", 2.6, 0.5], ["a", 1.0, 2.0]], "motion": [0.4, 0.0, 0.2]}]

    def reads(slam: SE2SLAM, graph: Graph, candidates: list[str], kept: int) -> None:
        k = slam.steps
        expected = dense_covariance(graph, linearization_point(slam), [PoseKey(k), *map(LandmarkKey, candidates)])
        np.testing.assert_allclose(slam.pose_covariance(), expected[:3, :3], rtol=1e-7, atol=1e-12)
        assert len(slam.solver.kept) == kept  # the solve that the joint read reuses
        joint = slam.joint_covariance(candidates)
        np.testing.assert_allclose(joint, expected, rtol=1e-7, atol=1e-12)
        np.testing.assert_array_equal(joint[:3, :3], slam.pose_covariance())
        np.testing.assert_array_equal(joint, joint.T)

    slam = run(SQUARE, steps)
    pending = [slam.solver.pending is not None]
    reads(slam, Graph(SQUARE, steps), ["7", "a"], kept=3)
    for step in leaves:
        slam.step(step)
    pending.append(slam.solver.pending is not None)
    # p_14 and p_13 are pending, p_12 the old pose they hang from: its 3 columns are what is solved
    reads(slam, Graph(SQUARE, steps + leaves), ["far", "a", "farther", "7"], kept=3)
    slam.step(solving[0])  # the factor changes: what was kept of it is dropped
    pending.append(slam.solver.pending is not None)
    reads(slam, Graph(SQUARE, steps + leaves + solving), ["farther", "far"], kept=3)
    assert pending == [False, True, False]
