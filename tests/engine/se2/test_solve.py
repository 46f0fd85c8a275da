"""The engine's estimate against an independent batch Gauss-Newton (reference.py) on small graphs."""

import math
from typing import Any

import numpy as np
import pytest

from slam_service.engine.se2 import SE2SLAM, SE2Settings

from .conftest import load
from .reference import Graph

# the engine keeps its error within 1 + τ (τ = 0.5%) of a lower bound of the optimum
ACCURACY = 1.01


def run(settings: dict[str, Any], steps: list[dict[str, Any]]) -> SE2SLAM:
    slam = SE2SLAM(SE2Settings.parse(settings))
    for step in steps:
        slam.step(step)
    return slam


def apart(a: np.ndarray, b: np.ndarray) -> float:
    """The largest difference of two pose arrays, headings compared as angles."""
    difference = a - b
    difference[:, 2] = np.arctan2(np.sin(difference[:, 2]), np.cos(difference[:, 2]))
    return float(np.abs(difference).max())


def compare(
    settings: dict[str, Any], steps: list[dict[str, Any]], pose_tolerance: float
) -> tuple[SE2SLAM, Graph, np.ndarray]:
    slam = run(settings, steps)
    graph = Graph(settings, steps)
    optimum = graph.solve()
    best = graph.error(optimum)
    ours = np.concatenate([slam.poses().ravel(), np.ravel(list(slam.landmarks().values()))])
    # the engine's own error is the reference's error at the engine's estimate
    assert slam.error() == pytest.approx(graph.error(ours), rel=1e-9, abs=1e-12)
    assert graph.error(ours) <= ACCURACY * best + 1e-9
    poses, _ = graph.split(optimum)
    assert apart(slam.poses(), poses) < pose_tolerance
    assert list(slam.landmarks()) == list(graph.ids)
    return slam, graph, optimum


def test_w100_pose_graph() -> None:
    settings, steps = load("w100")
    compare(settings, steps, 0.1)


def test_example_with_landmarks() -> None:
    settings, steps = load("example")
    slam, graph, optimum = compare(settings, steps, 0.1)
    _, landmarks = graph.split(optimum)
    np.testing.assert_allclose(np.array(list(slam.landmarks().values())), landmarks, atol=0.05)


def square(loop_to_zero: bool = True, turns: int = 3) -> list[dict[str, Any]]:
    """A robot driving a unit square `turns` times, seeing two posts, closing loops to pose 0."""
    rng = np.random.default_rng(3)
    steps = []
    for k in range(4 * turns):
        true_pose = np.array([[0, 0], [1, 0], [1, 1], [0, 1]][k % 4], float)
        heading = (k % 4) * math.pi / 2
        measurements = []
        for name, post in (("a", np.array([0.5, 0.5])), (7, np.array([2.0, 0.5]))):
            d = post - true_pose
            measurements.append([name, float(np.hypot(*d)) + rng.normal(0, 0.02),
                                 math.atan2(d[1], d[0]) - heading + rng.normal(0, 0.01)])
        closures = [[0, 0.01, -0.02, 0.01]] if loop_to_zero and k % 4 == 0 and k > 0 else []
        steps.append({"measurements": measurements, "loop_closures": closures,
                      "motion": [1.0 + rng.normal(0, 0.05), rng.normal(0, 0.05), math.pi / 2 + rng.normal(0, 0.03)]})
    return steps


SQUARE = {"motion_noise": [0.05, 0.05, 0.03], "measurement_noise": [0.02, 0.01], "loop_closure_noise": [0.01] * 3}


def test_loop_closures_to_pose_zero_and_headings_across_pi() -> None:
    steps = square()
    slam, _, _ = compare(SQUARE, steps, 0.01)
    assert slam.loop_closures() == [(0, 4), (0, 8)]
    # the heading of pose 2, 6, 10 is near π: the estimate crosses ±π and stays wrapped
    assert np.all(np.abs(slam.poses()[:, 2]) <= math.pi)
    assert abs(abs(slam.poses()[2, 2]) - math.pi) < 0.2


def test_per_item_sigmas() -> None:
    steps = square()
    steps[5]["measurements"][0] += [0.5, 0.3]  # a poor sighting
    steps[8]["loop_closures"][0] += [1.0, 1.0, 1.0]  # a weak loop closure
    steps[3]["motion_noise"] = [0.5, 0.5, 0.5]
    compare(SQUARE, steps, 0.01)
    with_defaults = run(SQUARE, square())
    assert not np.allclose(run(SQUARE, steps).poses(), with_defaults.poses())


def test_a_landmark_seen_once_is_where_it_was_seen() -> None:
    steps: list[dict[str, Any]] = [{"measurements": [["tree", 5.0, 0.5]], "motion": [1.0, 0.0, 0.1]},
             {"motion": [1.0, 0.0, 0.1]}]
    slam = run({}, steps)
    x, y = slam.landmarks()["tree"]
    assert (x, y) == pytest.approx((5 * math.cos(0.5), 5 * math.sin(0.5)), abs=1e-12)
    assert slam.error() == pytest.approx(0.0, abs=1e-20)
    assert slam.poses()[2] == pytest.approx([1 + math.cos(0.1), math.sin(0.1), 0.2], abs=1e-12)


@pytest.mark.parametrize("kernel", ["huber", "cauchy"])
def test_robust_kernels_against_the_reference(kernel: str) -> None:
    steps = square()
    steps[9]["loop_closures"] = [[2, 5.0, -3.0, 2.0]]  # a false loop closure
    steps[6]["measurements"][1][1] += 4.0  # a wrong range
    settings = {**SQUARE, "robust": {"kernel": kernel, "scale": 1.0}}
    slam, _, _ = compare(settings, steps, 0.05)
    plain = run(SQUARE, steps)
    clean = run(SQUARE, square())
    # the outliers move the robust estimate far less than the plain one
    assert apart(slam.poses(), clean.poses()) < 0.5 * apart(plain.poses(), clean.poses())


def test_determinism_two_engines_give_the_same_floats() -> None:
    settings, steps = load("example")
    a, b = run(settings, steps), run(settings, steps)
    assert a.poses().tobytes() == b.poses().tobytes()
    assert a.landmarks() == b.landmarks()
    assert a.error() == b.error()


def test_the_newest_pose_is_returned_and_counted() -> None:
    slam = SE2SLAM(SE2Settings.parse({}))
    pose = slam.step({"motion": [1.0, 0.5, 0.25]})
    assert pose == pytest.approx((1.0, 0.5, 0.25))
    assert slam.steps == 1 and slam.poses().shape == (2, 3)
    assert slam.nbytes() > 0
