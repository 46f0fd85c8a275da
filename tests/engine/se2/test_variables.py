"""The key → (offset, dimension) table, the factor kinds' rows, and a failed step's undo."""

import pickle
from typing import Any

import numpy as np
import pytest

from slam_service.engine.se2 import SE2SLAM, SE2Settings
from slam_service.engine.se2.solver import Solver
from slam_service.engine.se2.variables import LandmarkKey, PoseKey, Variables

from .reference import Graph
from .test_solve import ACCURACY, SQUARE, square


def test_offsets_in_creation_order_with_each_kind_s_dimension() -> None:
    v = Variables()
    v.add(PoseKey(0), [0.0, 0.0, 0.0])
    v.add(LandmarkKey("a"), [1.0, 2.0])
    v.add(PoseKey(1), [1.0, 0.0, 0.5])
    v.add(PoseKey(0, robot=1), [5.0, 5.0, 0.0])
    v.add(LandmarkKey("0"), [3.0, 4.0])
    assert [v.offset(k) for k in (PoseKey(0), LandmarkKey("a"), PoseKey(1), PoseKey(0, 1), LandmarkKey("0"))] == \
        [(0, 3), (3, 2), (5, 3), (8, 3), (11, 2)]
    assert v.dim == 13
    assert v.row(PoseKey(0, robot=1)) == 2 and v.row(LandmarkKey("0")) == 1
    np.testing.assert_array_equal(v.poses.values.view[v.row(PoseKey(1))], [1.0, 0.0, 0.5])
    with pytest.raises(ValueError, match="already"):
        v.add(LandmarkKey("a"), [0.0, 0.0])
    with pytest.raises(KeyError):
        v.offset(PoseKey(2))


def test_keys_of_different_kinds_never_meet() -> None:
    others: list[object] = [LandmarkKey("0"), (0, 0), (0,), PoseKey(0, robot=1)]
    assert all(PoseKey(0) != other for other in others)
    assert len({PoseKey(3), PoseKey(3), LandmarkKey("3"), PoseKey(3, robot=1)}) == 3
    assert pickle.loads(pickle.dumps(PoseKey(4, 2))) == PoseKey(4, 2)


def test_truncate_forgets_the_keys_and_reuses_their_offsets() -> None:
    v = Variables()
    v.add(PoseKey(0), [0.0, 0.0, 0.0])
    counts, dim = v.counts(), v.dim
    v.add(LandmarkKey("a"), [1.0, 2.0])
    v.add(PoseKey(1), [1.0, 0.0, 0.5])
    v.truncate(counts, dim)
    assert LandmarkKey("a") not in v and PoseKey(1) not in v and v.dim == 3
    v.add(PoseKey(1), [2.0, 0.0, 0.0])
    assert v.offset(PoseKey(1)) == (3, 3)
    copy = pickle.loads(pickle.dumps(v))
    assert copy.offset(PoseKey(1)) == (3, 3) and copy.poses.keys == [PoseKey(0), PoseKey(1)]


def test_a_step_that_fails_half_way_leaves_nothing_behind(monkeypatch: pytest.MonkeyPatch) -> None:
    steps = square()
    slam = SE2SLAM(SE2Settings.parse(SQUARE))
    for step in steps[:6]:
        slam.step(step)
    before = (slam.graph.checkpoint(), slam.poses(), slam.landmarks(), slam.loop_closures())

    def interrupted(self: object, graph: object) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(Solver, "relinearize", interrupted)
    failing = {"measurements": [["new", 1.0, 0.3], ["a", 0.7, 0.1]], "loop_closures": [[1, 0.0, 1.0, 0.0]],
               "motion": [1.0, 0.0, 0.0]}
    slam.solver.factor = None  # so that the step relinearizes, and fails there
    with pytest.raises(KeyboardInterrupt):
        slam.step(failing)
    assert slam.graph.checkpoint() == before[0]
    assert LandmarkKey("new") not in slam.graph.variables and PoseKey(7) not in slam.graph.variables
    assert slam.poses().tobytes() == before[1].tobytes()
    assert (slam.landmarks(), slam.loop_closures()) == before[2:]
    assert [kind.weights.n for kind in slam.graph.kinds] == list(before[0].factors)
    monkeypatch.undo()
    for step in steps[6:]:
        slam.step(step)
    # as an engine that never saw the failed step, and relinearized at step 6 (as a failure makes it)
    unharmed = SE2SLAM(SE2Settings.parse(SQUARE))
    for k, step in enumerate(steps):
        if k == 6:
            unharmed.solver.factor = None
        unharmed.step(step)
    assert slam.poses().tobytes() == unharmed.poses().tobytes() and slam.landmarks() == unharmed.landmarks()


FALSE = [2, 0.3, 0.8, -1.47]


def false_closure() -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """The square with a false loop closure at step 9 (p_2 to p_9 is (0, 1, -π/2)), and without it."""
    steps = square()
    steps[9]["loop_closures"] = [FALSE]
    clean = square()
    clean[9]["loop_closures"] = []
    return steps, clean


def reweighed(steps: list[dict[str, Any]], weight: float) -> SE2SLAM:
    """The engine on ``steps``, the loop closure of step 9 given ``weight``, relinearized."""
    slam = SE2SLAM(SE2Settings.parse(SQUARE))
    for step in steps:
        slam.step(step)
    between = slam.graph.between
    ends = [slam.graph.variables.row(PoseKey(k)) for k in (2, 9)]
    (row,) = np.flatnonzero((between.index.view == ends).all(axis=1))
    between.set_weights(np.array([row]), np.array([weight]))
    slam.solver.reweigh(slam.graph)
    return slam


def test_a_factor_of_weight_zero_pulls_nothing() -> None:
    steps, clean = false_closure()
    graph = Graph(SQUARE, clean)
    best = graph.error(graph.solve())
    for weight, near in ((0.0, True), (1.0, False)):
        slam = reweighed(steps, weight)
        ours = np.concatenate([slam.poses().ravel(), np.ravel(list(slam.landmarks().values()))])
        assert (graph.error(ours) <= ACCURACY * best + 1e-9) == near
        # the engine's error is the clean graph's exactly when the closure weighs nothing
        assert (slam.error() == pytest.approx(graph.error(ours), rel=1e-9)) == near


def test_a_weight_scales_the_factor_s_information() -> None:
    steps, _ = false_closure()
    slam = reweighed(steps, 0.25)
    doubled = square()
    doubled[9]["loop_closures"] = [[*FALSE, *[2 * s for s in SQUARE["loop_closure_noise"]]]]
    graph = Graph(SQUARE, doubled)  # s = 1/4 on e²/2 is σ twice as large
    ours = np.concatenate([slam.poses().ravel(), np.ravel(list(slam.landmarks().values()))])
    assert slam.error() == pytest.approx(graph.error(ours), rel=1e-9)
    assert graph.error(ours) <= ACCURACY * graph.error(graph.solve()) + 1e-9


def test_pickling_as_snapshots_expect_it() -> None:
    slam = SE2SLAM(SE2Settings.parse(SQUARE))
    for step in square()[:5]:
        slam.step(step)
    with pytest.raises(TypeError):  # a CHOLMOD factor does not pickle: snapshots replay the engine instead
        pickle.dumps(slam)
    slam.solver.factor = None  # as after a failed step: then the engine pickles, keys and all
    copy = pickle.loads(pickle.dumps(slam))
    for step in square()[5:]:
        slam.step(step)
        copy.step(step)
    assert copy.poses().tobytes() == slam.poses().tobytes() and copy.landmarks() == slam.landmarks()
    assert copy.covariance([LandmarkKey("a")]).tobytes() == slam.covariance([LandmarkKey("a")]).tobytes()
