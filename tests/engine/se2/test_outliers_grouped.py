"""A group of agreeing wrong closures on a loosely hinged map (issue 20, ``grouped`` at 20% on w10000).

Two rigid squares (tight odometry) joined by a loop of odometry whose heading σ is loose: the second
square can turn and shift about the hinge for a few units of error. Six wrong closures (j + i, k + i)
share one measurement (identity), a front end's wrong sequence match. Where both squares run alike,
three of them agree, and bending the map to them costs less than their three gates: the truncated
least-squares minimum over every inlier subset keeps them (checked below by dense solves). Their
three mates, on the same diagonal, lie hundreds of gates beyond theirs in that bent map: the match
is contradicted by the odometry, a known inlier, and the engine rejects the whole group, as the
brute force over inlier subsets in which each run of consecutive closures shares one decision does.
And four true closures of one run with a wrong one on their diagonal: the wrong one alone goes, as the
plain brute force says. The references are gnc_reference.py's dense least squares (importing nothing
of the engine).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from slam_service.engine.se2 import SE2SLAM, SE2Settings

from .gnc_reference import Key, Problem, brute_force
from .reference import compose

TLS = {"kernel": "tls", "probability": 0.99}
ACCURACY = 1.01  # the engine keeps its error within 1 + τ (τ = 0.5%) of a lower bound of the optimum
SIDE = 4  # the squares' sides, in 1 m steps
TIGHT = [0.05, 0.05, 0.02]
LOOSE = [0.05, 0.05, 0.3]  # the hinge's heading σ
CLOSURE = [0.05, 0.05, 0.02]
RUN = 10  # consecutive closures (j + i, k + i), |i| ≤ RUN, are one front end's sequence match


def _relative(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a⁻¹ ∘ b, θ wrapped."""
    c, s = math.cos(a[2]), math.sin(a[2])
    dx, dy = b[0] - a[0], b[1] - a[1]
    return np.array([c * dx + s * dy, c * dy - s * dx, math.remainder(b[2] - a[2], 2.0 * math.pi)])


def hinged_squares(wrong: dict[tuple[int, int], list[float]], true: tuple[tuple[int, int], ...] = ()
                   ) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """A square (poses 0..16, tight), a loop back to the origin along the same square with a loose heading
    (16..32), the square again (32..42, tight: in truth pose 32 + m is at pose m), the ``wrong`` closures
    as measured and the ``true`` ones measured with the closures' noise."""
    straight, turn = [1.0, 0.0, 0.0], [1.0, 0.0, math.pi / 2]
    square = ([straight] * (SIDE - 1) + [turn]) * 4
    n = len(square)
    motions = square + square + square[:10]
    truth = [np.zeros(3)]
    for m in motions:
        truth.append(compose(truth[-1], m))
    rng = np.random.default_rng(7)
    steps: list[dict[str, Any]] = []
    for k in range(len(motions)):
        sigmas = LOOSE if n <= k < 2 * n else TIGHT
        steps.append({"measurements": [], "loop_closures": [], "motion_noise": sigmas,
                      "motion": list(_relative(truth[k], truth[k + 1]) + rng.normal(0.0, sigmas))})
    for j, k in true:
        steps[k]["loop_closures"].append([j, *(_relative(truth[j], truth[k]) + rng.normal(0.0, CLOSURE))])
    for (j, k), measured in wrong.items():
        steps[k]["loop_closures"].append([j, *measured])
    header = {"model": "se2", "initial_pose": [0.0, 0.0, 0.0], "prior_noise": [1e-3] * 3, "motion_noise": TIGHT,
              "loop_closure_noise": CLOSURE, "measurement_noise": [0.05, 0.02]}
    return header, steps


def match_off_by_one(first: int) -> dict[tuple[int, int], list[float]]:
    """Six wrong closures (first + i, first + 31 + i) of identity: in truth pose first + 31 + i is at pose
    first − 1 + i, so (5, 36), (6, 37), (7, 38) (both squares straight there) agree with one another and
    the others do not; from ``first`` = 3 two contradicting mates come before them, from 5 every mate after."""
    return {(first + i, first + 31 + i): [0.0, 0.0, 0.0] for i in range(6)}


def run_engine(header: dict[str, Any], steps: list[dict[str, Any]]) -> SE2SLAM:
    slam = SE2SLAM(SE2Settings.parse({**header, "robust": TLS}))
    for step in steps:
        slam.step(step)
    return slam


def assert_the_minimum(slam: SE2SLAM, problem: Problem, outliers: frozenset[Key], x: np.ndarray) -> None:
    """The engine's estimate is the least-squares minimum x over the inliers (every factor but ``outliers``):
    its error there within the solver's 1 + τ of x's, its poses within the closures' σ (5 cm) of x's
    (the loose hinge lets the poses move more than the error for the solver's τ)."""
    inliers = np.array([key not in outliers for key in problem.keys], dtype=float)
    ours = slam.poses()
    best = float(inliers @ problem.squared(x))
    assert best <= float(inliers @ problem.squared(ours.ravel())) <= ACCURACY * best + 1e-9
    d = ours - x.reshape(-1, 3)
    d[:, 2] = np.arctan2(np.sin(d[:, 2]), np.cos(d[:, 2]))
    assert float(np.abs(d).max()) < 0.05


def tls_minimum(problem: Problem, inlier: np.ndarray) -> tuple[float, np.ndarray]:
    """The truncated least-squares objective at the least-squares minimum over the known inliers and the
    candidates marked ``inlier`` (½ c̄² for each candidate out), and that minimum: a dense solve."""
    weights = np.where(problem.candidate, inlier, True).astype(float)
    x = problem.solve(weights, problem.x0)
    u = problem.squared(x)
    return 0.5 * float(weights @ u + (1.0 - weights) @ problem.gates), x


def runs(keys: list[Key]) -> list[list[int]]:
    """The candidates (their places in ``keys``) grouped into runs: closures on one diagonal, k − j alike,
    each within ``RUN`` poses of the run's previous member."""
    out: list[list[int]] = []
    last: dict[int, tuple[int, int]] = {}  # k − j -> (the latest member's k, its run)
    for at, key in enumerate(keys):
        j, k = key
        assert isinstance(k, int)
        span = k - j
        if span in last and k - last[span][0] <= RUN:
            run = last[span][1]
        else:
            run = len(out)
            out.append([])
        out[run].append(at)
        last[span] = (k, run)
    return out


def run_brute_force(problem: Problem) -> tuple[frozenset[Key], np.ndarray]:
    """The TLS minimum over the inlier subsets in which every run shares one decision (every subset of runs)."""
    where = np.flatnonzero(problem.candidate)
    keys = [problem.keys[i] for i in where]
    best: tuple[float, frozenset[Key], np.ndarray] | None = None
    grouped = runs([k for k in keys if k is not None])
    for chosen in range(2 ** len(grouped)):
        inlier = np.zeros(len(problem.dims), dtype=bool)
        for r, members in enumerate(grouped):
            if chosen >> r & 1:
                inlier[where[members]] = True
        cost, x = tls_minimum(problem, inlier)
        if best is None or cost < best[0]:
            best = (cost, problem.outliers(np.where(problem.candidate, inlier, True)), x)
    assert best is not None
    return best[1], best[2]


@pytest.mark.parametrize("first", [3, 5], ids=["mates before", "mates after"])
def test_a_group_whose_mates_contradict_it_is_rejected_whole(first: int) -> None:
    """TLS alone keeps the three that agree (the engine before this test did, in either order); the engine
    rejects the six, as the brute force over run-shared decisions, and its estimate is that minimum."""
    wrong = match_off_by_one(first)
    header, steps = hinged_squares(wrong)
    problem = Problem(header, steps)
    agreeing = [(5, 36), (6, 37), (7, 38)]
    index = {key: i for i, key in enumerate(problem.keys) if key is not None}
    three = np.zeros(len(problem.dims), dtype=bool)
    three[[index[key] for key in agreeing]] = True
    bent, x_bent = tls_minimum(problem, three)
    none, _ = tls_minimum(problem, np.zeros(len(problem.dims), dtype=bool))
    # TLS alone keeps the three that agree: the bend costs less than their gates
    assert bent < none - 5.0
    # and in that bent map their mates lie far beyond their gates (the match is contradicted)
    u = problem.squared(x_bent)
    mates = [index[key] for key in wrong if key not in agreeing]
    assert np.all(u[mates] > 25.0 * problem.gates[mates])
    reference, x = run_brute_force(problem)
    assert reference == frozenset(wrong)
    slam = run_engine(header, steps)
    assert frozenset((int(j), int(k)) for j, k in slam.outliers()["loop_closures"]) == reference
    assert_the_minimum(slam, problem, reference, x)


def test_a_wrong_closure_on_a_true_runs_diagonal_is_rejected_alone() -> None:
    """Four true closures (2 + i, 34 + i) close the loop across the hinge (the map bends to them: they lie
    far beyond their gates before), and a wrong one, (7, 39), 3 m off, lands on their diagonal after
    them: it is one against four, so the true run stays and the wrong one goes, as the brute force over
    every inlier subset decides (plain TLS: one factor, one decision). Refusing a run for any contradicting
    mate rejected the four true closures with it."""
    true = tuple((2 + i, 34 + i) for i in range(4))
    header, steps = hinged_squares({(7, 39): [3.0, 0.0, 0.0]}, true)
    problem = Problem(header, steps)
    reference = brute_force(problem)
    assert reference.outliers == frozenset({(7, 39)})
    slam = run_engine(header, steps)
    assert frozenset((int(j), int(k)) for j, k in slam.outliers()["loop_closures"]) == reference.outliers
    assert_the_minimum(slam, problem, reference.outliers, reference.x)
