"""The SE(2) engine against GTSAM's iSAM2, side by side in one process, on the same steps.

    python3 benchmarks/se2.py                                # w10000 and Victoria Park
    python3 benchmarks/se2.py --data w10000 --corrupt        # and the robustness rows

Peers, each fed one step at a time and asked for the newest pose after every step:
this engine (SE2SLAM) and iSAM2 default (relinearizeThreshold 0.1, relinearizeSkip 10),
on the graph GTSAM builds from the same steps (PriorFactorPose2, BetweenFactorPose2,
BearingRangeFactor2D, the same sigmas). At every 500th step and at the end each peer's
whole estimate is kept (outside the timing); afterwards GTSAM's LevenbergMarquardt is
run on that prefix from dead reckoning, from iSAM2's answer and from ours, and the best
of the three (and of the peers' own errors) is the best known. Accuracy = a peer's
graph.error (GTSAM's, on its estimate) / best known: the worst over the checkpoints,
and at the end.

--corrupt: w10000 with σ × 0.05 and 5% wrong loop closures added by each of vertigo's
policies, this engine with and without Cauchy beside GTSAM's GNC-TLS, LM and iSAM2 with
Cauchy (benchmarks/outliers.py, which has every policy, rate and the sightings).
BLAS runs on one thread (the machine is shared).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from threadpoolctl import threadpool_limits

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from slam_service.engine.se2 import SE2SLAM, SE2Settings  # noqa: E402

DATA = ROOT / "data" / "se2"
SETTINGS = ("model", "initial_pose", "prior_noise", "motion_noise", "measurement_noise", "loop_closure_noise")
CHECKPOINT = 500
CAUCHY = {"kernel": "cauchy", "scale": 1.0}


def load(name: str) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    header, *lines = (DATA / f"{name}.jsonl").read_text().splitlines()
    raw = json.loads(header)
    return {k: raw[k] for k in SETTINGS if k in raw}, [json.loads(line) for line in lines]


# -- GTSAM's graph of the same steps ---------------------------------------------


class Gtsam:
    """The factors of a step list as GTSAM builds them, and the values of dead reckoning."""

    def __init__(
        self, settings: dict[str, Any], steps: list[dict[str, Any]], robust: dict[str, Any] | None = None
    ) -> None:
        import gtsam

        self.g = gtsam
        s = SE2Settings.parse({**settings, "robust": robust})
        self.X: Callable[[int], int] = lambda k: gtsam.symbol("x", k)
        self.L: Callable[[int], int] = lambda i: gtsam.symbol("l", i)
        sigmas = gtsam.noiseModel.Diagonal.Sigmas
        kernel = None
        if robust is not None:
            kernel = (gtsam.noiseModel.mEstimator.Cauchy if robust["kernel"] == "cauchy"
                      else gtsam.noiseModel.mEstimator.Huber).Create(robust["scale"])
        wrap = (lambda model: gtsam.noiseModel.Robust.Create(kernel, model)) if kernel else (lambda m: m)
        self.ids: dict[str, int] = {}
        self.steps: list[tuple[Any, Any]] = []  # per step: (factors, new values of dead reckoning)
        self.new_landmarks: list[list[tuple[int, float, float]]] = []  # per step: (index, range, bearing)
        self.motions: list[Any] = []
        pose = gtsam.Pose2(*s.initial_pose)
        first = gtsam.NonlinearFactorGraph()
        first.add(gtsam.PriorFactorPose2(self.X(0), pose, sigmas(np.array(s.prior_noise))))
        first_values = gtsam.Values()
        first_values.insert(self.X(0), pose)
        pending = (first, first_values)
        for k, raw in enumerate(steps):
            step = s.parse_step(raw)
            graph, values = pending
            self.new_landmarks.append([])
            for m in step.measurements:
                assert m.landmark is not None  # the data sets name every landmark
                if m.landmark not in self.ids:
                    self.ids[m.landmark] = len(self.ids)
                    self.new_landmarks[-1].append((self.ids[m.landmark], m.range, m.bearing))
                    values.insert(self.L(self.ids[m.landmark]),
                                  pose.transformFrom(np.array([m.range * math.cos(m.bearing),
                                                               m.range * math.sin(m.bearing)])))
                sr, sb = m.sigmas or s.measurement_noise
                graph.add(gtsam.BearingRangeFactor2D(self.X(k), self.L(self.ids[m.landmark]), gtsam.Rot2(m.bearing),
                                                     m.range, wrap(sigmas(np.array([sb, sr])))))
            for c in step.loop_closures:
                graph.add(gtsam.BetweenFactorPose2(self.X(c.pose), self.X(k), gtsam.Pose2(c.dx, c.dy, c.dtheta),
                                                   wrap(sigmas(np.array(c.sigmas or s.closure_noise)))))
            motion = gtsam.Pose2(*step.motion)
            self.motions.append(motion)
            graph.add(gtsam.BetweenFactorPose2(self.X(k), self.X(k + 1), motion,
                                               sigmas(np.array(step.motion_noise or s.motion_noise))))
            pose = pose.compose(motion)
            values.insert(self.X(k + 1), pose)
            self.steps.append((graph, values))
            pending = (gtsam.NonlinearFactorGraph(), gtsam.Values())

    def prefix(self, n: int) -> tuple[Any, Any]:
        """The graph and dead-reckoning values of steps 0..n-1."""
        graph, values = self.g.NonlinearFactorGraph(), self.g.Values()
        for f, v in self.steps[:n]:
            graph.push_back(f)
            values.insert(v)
        return graph, values

    def values(self, poses: np.ndarray, landmarks: dict[str, tuple[float, float]]) -> Any:
        v = self.g.Values()
        for k, p in enumerate(poses):
            v.insert(self.X(k), self.g.Pose2(*p))
        for name, point in landmarks.items():
            v.insert(self.L(self.ids[name]), np.array(point))
        return v

    def poses(self, values: Any, n: int) -> np.ndarray:
        return np.array([[p.x(), p.y(), p.theta()] for p in (values.atPose2(self.X(k)) for k in range(n))])

    def lm(self, graph: Any, initial: Any) -> Any:
        params = self.g.LevenbergMarquardtParams()
        params.setMaxIterations(200)
        return self.g.LevenbergMarquardtOptimizer(graph, initial, params).optimize()


# -- peers -----------------------------------------------------------------------


@dataclass
class Run:
    peer: str
    times: list[float] = field(default_factory=list)
    kept: dict[int, object] = field(default_factory=dict)  # step count -> estimate (GTSAM Values)
    extra: str = ""
    decisions: dict[str, Any] | None = None  # the peer's own outliers, as slam.outliers() answers, where it has them

    @property
    def total(self) -> float:
        return float(np.sum(self.times))

    def ms(self, q: float) -> float:
        return float(np.percentile(self.times, q) * 1e3)


def checkpoints(n: int) -> list[int]:
    return sorted(set(range(CHECKPOINT, n + 1, CHECKPOINT)) | {n})


def run_ours(settings: dict[str, Any], steps: list[dict[str, Any]], g: Gtsam, robust: dict[str, Any] | None = None,
             marks: set[int] | None = None, budget: float = math.inf) -> Run:
    """This engine one step at a time; the estimate kept after each step count in ``marks`` (by default
    every CHECKPOINT-th and the last); it stops once ``budget`` seconds of steps are spent."""
    s = SE2Settings.parse({**settings, "robust": robust})
    parsed = [s.parse_step(raw) for raw in steps]  # the service parses at its boundary
    slam = SE2SLAM(s)
    out = Run("ours" if robust is None else f"ours, {robust['kernel']}")
    marks = set(checkpoints(len(steps))) if marks is None else marks
    spent = 0.0
    for k, step in enumerate(parsed):
        t = time.perf_counter()
        slam.apply(step)
        out.times.append(time.perf_counter() - t)
        spent += out.times[-1]
        if k + 1 in marks or spent > budget:
            out.kept[k + 1] = g.values(slam.poses(), slam.landmarks())
        if spent > budget:
            break
    out.extra = f"{slam.solver.solves} relinearizations, {slam.solver.iterations} GN iterations"
    out.decisions = slam.outliers() if hasattr(slam, "outliers") else None
    return out


def run_isam2(g: Gtsam, n: int, name: str = "iSAM2 default", marks: set[int] | None = None,
              budget: float = math.inf) -> Run:
    """iSAM2 default one step at a time, kept and stopped as ``run_ours``."""
    gtsam = g.g
    params = gtsam.ISAM2Params()
    params.setRelinearizeThreshold(0.1)
    params.relinearizeSkip = 10
    isam = gtsam.ISAM2(params)
    out = Run(name)
    marks = set(checkpoints(n)) if marks is None else marks
    pose = g.steps[0][1].atPose2(g.X(0))
    spent = 0.0
    for k, (graph, _) in enumerate(g.steps[:n]):
        t = time.perf_counter()
        # new variables start from iSAM2's own estimate of p_k, as ours do from ours
        values = gtsam.Values()
        if k == 0:
            values.insert(g.X(0), pose)
        for index, distance, bearing in g.new_landmarks[k]:
            values.insert(g.L(index), pose.transformFrom(np.array([distance * math.cos(bearing),
                                                                   distance * math.sin(bearing)])))
        values.insert(g.X(k + 1), pose.compose(g.motions[k]))
        isam.update(graph, values)
        pose = isam.calculateEstimatePose2(g.X(k + 1))
        out.times.append(time.perf_counter() - t)
        spent += out.times[-1]
        if k + 1 in marks or spent > budget:
            out.kept[k + 1] = isam.calculateEstimate()
        if spent > budget:
            break
    return out


def accuracy(g: Gtsam, runs: list[Run], n: int) -> tuple[dict[str, tuple[float, float]], dict[int, float], float]:
    """Per peer (worst ratio over the checkpoints, ratio at the end); best known per prefix."""
    worst = {r.peer: 0.0 for r in runs}
    final: dict[str, float] = {}
    best_at: dict[int, float] = {}
    lm_time = 0.0
    for c in checkpoints(n):
        graph, dead_reckoning = g.prefix(c)
        errors = {r.peer: graph.error(r.kept[c]) for r in runs}
        t = time.perf_counter()
        candidates = [graph.error(g.lm(graph, dead_reckoning))]
        candidates += [graph.error(g.lm(graph, r.kept[c])) for r in runs]
        lm_time += time.perf_counter() - t
        best = min(candidates + list(errors.values()))
        best_at[c] = best
        for peer, e in errors.items():
            worst[peer] = max(worst[peer], e / best)
            if c == n:
                final[peer] = e / best
    return {p: (worst[p], final[p]) for p in worst}, best_at, lm_time


def table(name: str, runs: list[Run], ratios: dict[str, Any], best: float, n: int, g: Gtsam) -> None:
    graph, _ = g.prefix(n)
    base = next(r for r in runs if r.peer.startswith("iSAM2"))
    print(f"\n## {name}: {n} steps, best known error at the end {best:.2f}")
    print("| peer | total s | time / iSAM2 | p50 ms | p99 ms | max ms | final error | worst ratio to best "
          "(checkpoints) | ratio at end | notes |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for r in runs:
        worst, final = ratios[r.peer]
        print(f"| {r.peer} | {r.total:.1f} | {r.total / base.total:.2f} | {r.ms(50):.2f} | {r.ms(99):.1f} | "
              f"{max(r.times) * 1e3:.0f} | {graph.error(r.kept[n]):.2f} | {worst:.4f} | {final:.4f} | {r.extra} |")
    sys.stdout.flush()


def benchmark(name: str, limit: int | None) -> None:
    settings, steps = load(name)
    steps = steps[:limit] if limit else steps
    n = len(steps)
    g = Gtsam(settings, steps)
    runs = [run_ours(settings, steps, g), run_isam2(g, n)]
    ratios, best_at, lm_time = accuracy(g, runs, n)
    table(name, runs, ratios, best_at[n], n, g)
    print(f"(checkpoints every {CHECKPOINT} steps and at the end: {len(best_at)}; "
          f"LM for the best known took {lm_time:.0f} s)")
    targets(name, runs[0], runs[1], ratios[runs[0].peer][0])


def targets(name: str, ours: Run, isam2: Run, worst: float) -> None:
    """The SE(2) engine's targets (issues 20 and 24), each with what this run measured."""
    rows = [("time / iSAM2 default's (aim)", ours.total / isam2.total, 0.5, "x"),
            ("time / iSAM2 default's", ours.total / isam2.total, 1.0, "x"),
            ("worst error / best known at every checkpoint", worst, 1.01, "x"),
            ("p99 per step", ours.ms(99), 50.0, " ms")]
    print(f"\n| {name}: target | measured | target | |\n|---|---|---|---|")
    for what, value, bound, unit in rows:
        print(f"| {what} | {value:.{4 if bound == 1.01 else 2}f}{unit} | <= {bound:g}{unit} | "
              f"{'met' if value <= bound else 'NOT met'} |")
    sys.stdout.flush()


def rms(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum((a[:, :2] - b[:, :2]) ** 2, axis=1))))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--data", default="w10000,victoria_park")
    parser.add_argument("--corrupt", action="store_true",
                        help="also the outlier rows: w10000, σ × 0.05, 5%% wrong closures of each policy "
                             "(benchmarks/outliers.py has every option)")
    parser.add_argument("--steps", type=int, default=None, help="only the first N steps (a quick look)")
    args = parser.parse_args()
    with threadpool_limits(1):
        for name in args.data.split(","):
            if name:
                benchmark(name, args.steps)
        if args.corrupt:
            from outliers import PEERS, POLICIES, closures_table  # type: ignore[import-not-found]  # beside this file
            closures_table("w10000", "scaled", args.steps, POLICIES, (0.05,), PEERS, 900.0)


if __name__ == "__main__":
    main()
