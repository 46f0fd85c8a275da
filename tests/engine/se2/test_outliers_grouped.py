"""A group of agreeing wrong closures on a loosely hinged map (issue 20, ``grouped`` at 20% on w10000).

Two rigid squares (tight odometry) joined by a loop of odometry whose heading σ is loose: the second
square can turn and shift about the hinge for a few units of error. Six wrong closures (j + i, k + i)
share one measurement (identity), a front end's wrong sequence match. Where both squares run alike,
three of them agree, and bending the map to them costs less than their three gates: the truncated
least-squares minimum over every inlier subset keeps them (checked below by dense solves). Their
three mates, on the same diagonal, lie hundreds of gates beyond theirs in that bent map: the match
is contradicted by the odometry, a known inlier, and the engine rejects the whole group, as the
brute force over inlier subsets in which each run of consecutive closures shares one decision does.
The references are gnc_reference.py's dense least squares (importing nothing of the engine).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from slam_service.engine.se2 import SE2SLAM, SE2Settings

from .gnc_reference import Key, Problem
from .reference import compose

TLS = {"kernel": "tls", "probability": 0.99}
SIDE = 4  # the squares' sides, in 1 m steps
TIGHT = [0.05, 0.05, 0.02]
LOOSE = [0.05, 0.05, 0.3]  # the hinge's heading σ
RUN = 10  # consecutive closures (j + i, k + i), |i| ≤ RUN, are one front end's sequence match


def _relative(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a⁻¹ ∘ b, θ wrapped."""
    c, s = math.cos(a[2]), math.sin(a[2])
    dx, dy = b[0] - a[0], b[1] - a[1]
    return np.array([c * dx + s * dy, c * dy - s * dx, math.remainder(b[2] - a[2], 2.0 * math.pi)])


def hinged_squares(first: int) -> tuple[dict[str, Any], list[dict[str, Any]], list[tuple[int, int]]]:
    """A square (poses 0..16, tight), a loop back to the origin along the same square with a loose heading
    (16..32), the square again (32..42, tight), and six wrong closures (first + i, first + 31 + i) of
    identity. In truth pose first + 31 + i is at pose first − 1 + i: the match is off by one pose, so
    (5, 36), (6, 37), (7, 38) (both squares straight there) agree with one another and the others do
    not; from ``first`` = 3 two contradicting mates come before them, from 5 every mate after."""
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
    wrong = [(first + i, 2 * n - 1 + first + i) for i in range(6)]
    for j, k in wrong:
        steps[k]["loop_closures"].append([j, 0.0, 0.0, 0.0])
    header = {"model": "se2", "initial_pose": [0.0, 0.0, 0.0], "prior_noise": [1e-3] * 3, "motion_noise": TIGHT,
              "loop_closure_noise": [0.05, 0.05, 0.02], "measurement_noise": [0.05, 0.02]}
    return header, steps, wrong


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
    header, steps, wrong = hinged_squares(first)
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
    slam = SE2SLAM(SE2Settings.parse({**header, "robust": TLS}))
    for step in steps:
        slam.step(step)
    assert frozenset((int(j), int(k)) for j, k in slam.outliers()["loop_closures"]) == reference
    n = len(steps) + 1
    poses = x[: 3 * n].reshape(n, 3)
    d = slam.poses() - poses
    d[:, 2] = np.arctan2(np.sin(d[:, 2]), np.cos(d[:, 2]))
    assert float(np.abs(d).max()) < 5e-3
