"""``robust: {"kernel": "tls"}``: the engine's outlier decisions against an independent GNC-TLS.

gnc_reference.py (importing nothing of the engine) solves each fixture by dense GNC-TLS and, in
test_gnc_reference.py, is checked against brute force over every inlier subset; here the engine,
fed the same steps one at a time, must reject the same factors and reach the same estimate, also
at the prefixes where a decision flips. On clean data tls is no kernel; snapshots and replays give
the same decisions to the bit.
"""

from __future__ import annotations

import pickle
from typing import Any

import numpy as np
import pytest

from slam_service.engine.se2 import SE2SLAM, SE2Settings

from .conftest import load
from .gnc_reference import CASES, Case, Key, Problem, gnc

TLS = {"kernel": "tls", "probability": 0.99}
ACCURACY = 1.01  # the engine keeps its error within 1 + τ (τ = 0.5%) of a lower bound of the optimum


def run(settings: dict[str, Any], steps: list[dict[str, Any]]) -> SE2SLAM:
    slam = SE2SLAM(SE2Settings.parse(settings))
    for step in steps:
        slam.step(step)
    return slam


def rejected(slam: SE2SLAM) -> frozenset[Key]:
    out = slam.outliers()
    closures: list[Key] = [(int(j), int(k)) for j, k in out["loop_closures"]]
    sightings: list[Key] = [(int(k), str(name)) for k, name in out["measurements"]]
    return frozenset(closures + sightings)


def apart(a: np.ndarray, b: np.ndarray) -> float:
    """The largest difference of two pose arrays, headings compared as angles."""
    d = a - b
    d[:, 2] = np.arctan2(np.sin(d[:, 2]), np.cos(d[:, 2]))
    return float(np.abs(d).max())


@pytest.fixture(params=CASES, ids=lambda make: make.__name__)
def case(request: pytest.FixtureRequest) -> Case:
    return request.param()


def test_rejects_what_the_reference_rejects(case: Case) -> None:
    """The engine's outliers are the reference GNC's (and the fixture's), its estimate the
    least-squares minimum over the same inliers: its error there within the solver's 1 + τ of the
    reference's minimum, its poses and landmarks within a tenth of the fixtures' σ (5 cm) of it."""
    slam = run({**case.header, "robust": TLS}, case.steps)
    problem = Problem(case.header, case.steps)
    reference = gnc(problem)
    assert rejected(slam) == reference.outliers == case.outliers
    x = np.concatenate([slam.poses().ravel(), np.ravel(list(slam.landmarks().values()))])
    inliers = (reference.weights > 0.5).astype(float)
    best = float(inliers @ problem.squared(reference.x))
    assert best <= float(inliers @ problem.squared(x)) <= ACCURACY * best + 1e-9
    n = len(case.steps) + 1
    assert apart(slam.poses(), reference.x[: 3 * n].reshape(n, 3)) < 5e-3
    np.testing.assert_allclose(x[3 * n:], reference.x[3 * n:], atol=5e-3)


def test_a_decision_flips_as_evidence_arrives() -> None:
    """(2, 26) is an inlier after 27 steps (alone, it costs less than its gate) and an outlier once
    the true closures of the same loop arrive: the engine revisits it, as the reference decides."""
    case = next(make() for make in CASES if make.__name__ == "flips_with_evidence")
    slam = SE2SLAM(SE2Settings.parse({**case.header, "robust": TLS}))
    seen = {}
    for n, step in enumerate(case.steps, start=1):
        slam.step(step)
        if n in case.prefixes:
            seen[n] = rejected(slam)
            assert seen[n] == gnc(Problem(case.header, case.steps[:n])).outliers == case.prefixes[n]
    assert len(set(seen.values())) == 2


def test_outliers_answer_in_the_contracts_shape() -> None:
    case = next(make() for make in CASES if make.__name__ == "wrong_sighting")
    out = run({**case.header, "robust": TLS}, case.steps).outliers()
    assert out == {"loop_closures": [], "measurements": [[8, "a"]]}
    assert run(case.header, case.steps).outliers() == {"loop_closures": [], "measurements": []}


@pytest.mark.parametrize("name", ["w100", "example"])
def test_tls_on_clean_data_is_no_kernel(name: str) -> None:
    """No real closure or sighting of these sets lies beyond its gate at the prefix optima, so tls
    decides nothing and computes exactly what no kernel does."""
    settings, steps = load(name)
    plain, tls = run(settings, steps), run({**settings, "robust": TLS}, steps)
    assert rejected(tls) == frozenset()
    np.testing.assert_allclose(tls.poses(), plain.poses(), rtol=0, atol=1e-9)
    np.testing.assert_allclose(np.array(list(tls.landmarks().values())).reshape(-1, 2),
                               np.array(list(plain.landmarks().values())).reshape(-1, 2), rtol=0, atol=1e-9)


@pytest.mark.parametrize("make", [c for c in CASES if c.__name__ in ("grouped_outlier", "flips_with_evidence")],
                         ids=lambda make: make.__name__)
def test_replays_decide_the_same_to_the_bit(make: type) -> None:
    """Two replays of the steps end with the same inlier set, weights and estimate, bit for bit.
    (An SE(2) engine holds a CHOLMOD factor and does not pickle: snapshots.py stores none for it and
    the service replays its log, which is this.)"""
    case = make()
    settings = {**case.header, "robust": TLS}
    first, second = run(settings, case.steps), run(settings, case.steps)
    assert first.outliers() == second.outliers()
    assert np.array_equal(first.poses(), second.poses())
    for a, b in zip(first.graph.kinds, second.graph.kinds, strict=True):
        assert np.array_equal(a.weights.view, b.weights.view)
    assert rejected(first) == case.outliers
    with pytest.raises(TypeError):
        pickle.dumps(first)


def test_a_failed_step_leaves_the_decisions_as_they_were() -> None:
    """A step refused half-way (a loop closure to a future pose) changes no decision."""
    case = next(make() for make in CASES if make.__name__ == "false_closure")
    slam = run({**case.header, "robust": TLS}, case.steps)
    before = slam.outliers(), slam.poses()
    bad = {**case.steps[0], "loop_closures": [[0, 0.0, 0.0, 0.0], [99, 0.0, 0.0, 0.0]]}
    with pytest.raises(Exception, match="loop_closures"):
        slam.step(bad)
    assert slam.outliers() == before[0]
    assert np.array_equal(slam.poses(), before[1])


@pytest.mark.parametrize("make", [c for c in CASES if c.__name__ in ("grouped_outlier", "wrong_sighting",
                                                                     "outliers_on_one_pose")],
                         ids=lambda make: make.__name__)
def test_a_steps_own_outliers_are_the_whole_lists_filtered(make: type) -> None:
    """``outliers(step=k)`` is the whole answer's loop closures [j, k] and sightings [k, id], in order, after
    every step (the fixture's own outliers seen by some step), and empty for a step not in the graph."""
    case = make()
    slam = SE2SLAM(SE2Settings.parse({**case.header, "robust": TLS}))
    seen = set()
    for step in case.steps:
        slam.step(step)
        every = slam.outliers()
        for k in range(slam.steps):
            own = slam.outliers(k)
            assert own == {"loop_closures": [p for p in every["loop_closures"] if p[1] == k],
                           "measurements": [p for p in every["measurements"] if p[0] == k]}
            seen |= {(int(j), int(i)) for j, i in own["loop_closures"]} | {(int(i), str(m)) for i, m in
                                                                        own["measurements"]}
    assert case.outliers <= seen
    assert slam.outliers(slam.steps) == slam.outliers(-1) == {"loop_closures": [], "measurements": []}
