"""Outliers in the SE(2) model (issue 20): wrong loop closures and wrong sightings, and who rejects them.

    python3 benchmarks/outliers.py --quick                  # w10000's first 3,000 steps, 5% near, σ × 0.05
    python3 benchmarks/outliers.py --policies near --rates 0.05,0.2 --noise scaled
    python3 benchmarks/outliers.py --sightings              # Victoria Park, 5% and 20% of sightings wrong
    python3 benchmarks/outliers.py --quick --profile --rates 0.05,0.2   # where tls's time goes (cProfile)
    python3 benchmarks/outliers.py --quick --trace --policies random     # which wrong closures stayed accepted, when

The generator follows vertigo's policies (Sünderhauf's ``generateDataset.py``), seeded, each
wrong loop closure added (the real ones all stay) and sent with the step of its later pose k:

- ``random``: j uniform over the older, non-adjacent poses 0..k-2;
- ``local``: j uniform over k-20..k-2;
- ``grouped``: 10 consecutive edges (j+i, k+i) sharing one wrong measurement;
- ``near``: j uniform over the poses 3-15 m from p_k in the clean optimum that are at least
  20 poses older (a place recognizer's likely mistake; w10000's real closures span ≥ 19 poses).

The wrong measurement is near identity, x, y ~ N(0, 0.3 m), θ ~ N(0, 10°); for ``near`` it is a
real closure's measurement drawn at random (as large as real ones). Wrong closures carry the real
closures' noise (the session's ``loop_closure_noise``). The number added is the rate times the
number of real closures of the steps replayed.

Sightings (Victoria Park): a share of the sightings keep their range and bearing but name another
landmark, one seen in the 500 steps before (and not at this step).

Noise: ``declared`` is the file's; ``scaled`` multiplies every motion and loop-closure σ by 0.05,
which leaves the optimum where it is and states the noise w10000 has (residuals of about 4 cm at
its optimum). Victoria Park's sightings get σ 0.632 m and 0.05 rad.

References (cached under benchmarks/results/): the clean optimum (GTSAM's LM on the clean graph
from dead reckoning; on Victoria Park the lowest error of LM started from dead reckoning, from
iSAM2's answer and from ours, on the graph without the wrong sightings) and the clean prefix optima
at every 1,000th step. RMS = √mean ‖t - t*‖² over every pose (pose 0 held by the prior, no
alignment) and, for sightings, over the landmarks of the reference.

Decisions: a peer with its own (GNC-TLS: a weight below 0.5; this engine by its
``outliers()``) is judged by them; the others by the gate the contract states: a loop closure or a
sighting whose whitened squared residual at the final estimate exceeds the χ² quantile of its
dimension at ``--probability`` (0.99: 11.34 for 3, 9.21 for 2), on the declared-or-scaled σ of the run.
The table's head says how many real factors lie beyond their gate at the clean optimum: a TLS
estimate near it rejects them too, which bounds precision (on all of w10000 at σ × 0.05: 142 of
54,311 at 0.99, 9 at 0.999, 2 at 0.9999).

Peers: this engine as it is (no kernel; Cauchy 1.0) and iSAM2 default with Cauchy, one step at a
time; GTSAM's batch LM with Cauchy and GNC-TLS (``GncLMOptimizer``, TLS, prior and odometry as known
inliers, thresholds at the same probability, from dead reckoning) on the final graph. Online runs stop
after ``--budget`` seconds of steps (the row says how far they got). BLAS runs on one thread.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import sys
import time
import types
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy.stats import chi2
from threadpoolctl import threadpool_limits

sys.path.insert(0, str(Path(__file__).resolve().parent))

import se2  # type: ignore[import-not-found]  # put on the path above
from se2 import (
    CAUCHY,
    Gtsam,
    Run,
    accuracy,
    load,
    rms,
    run_isam2,
    run_ours,
    table,
)

RESULTS = Path(__file__).resolve().parent / "results"
POLICIES = ("random", "local", "grouped", "near")
RATES = (0.01, 0.05, 0.10, 0.20, 0.50)
SIGHTING_SHARES = (0.05, 0.20)
GROUP = 10
LOCAL = 20
NEAR = (3.0, 15.0)
IDENTITY_SIGMAS = (0.3, 0.3, math.radians(10.0))
SIGHTING_WINDOW = 500
NOISE_SCALE = 0.05
VICTORIA_NOISE = [0.632455532033676, 0.05]
PROBABILITY = 0.99
EVERY = 1000
SEED = 20
PEERS = ("ours-tls", "ours", "ours-cauchy", "isam2-cauchy", "lm-cauchy", "gnc-tls")

Key = tuple[int, int] | tuple[int, str]  # a loop closure (j, k); a sighting (k, landmark id)
Optimizer = Callable[[object, object], tuple[object, set[Key]]]  # (graph, initial) -> (values, rejected)


# -- the generator ---------------------------------------------------------------


@dataclass(frozen=True)
class Corrupted:
    """Steps with wrong factors in them, the keys of the wrong ones, and the steps a perfect
    rejection would leave (the clean steps less what was replaced)."""

    steps: list[dict[str, Any]]
    wrong: frozenset[Key]
    kept: list[dict[str, Any]]


def _copy(steps: list[dict[str, Any]]) -> list[dict[str, Any]]:
    return [dict(s, loop_closures=[list(c) for c in s.get("loop_closures", [])],
                 measurements=[list(m) for m in s.get("measurements", [])]) for s in steps]


def _seeded(*labels: object) -> np.random.Generator:
    return np.random.default_rng(int.from_bytes(hashlib.sha256(repr((SEED, *labels)).encode()).digest()[:8], "little"))


def false_closures(steps: list[dict[str, Any]], policy: str, rate: float, optimum: np.ndarray) -> Corrupted:
    """``rate`` × (real closures) wrong closures added by ``policy``; ``optimum`` (n+1, 3) places ``near``."""
    rng = _seeded("closures", policy, rate)
    real = [c[1:4] for s in steps for c in s.get("loop_closures", [])]
    taken = {(int(c[0]), k) for k, s in enumerate(steps) for c in s.get("loop_closures", [])}
    count = round(rate * len(real))
    out = _copy(steps)
    n = len(steps)  # closures ride on steps 0..n-1, at poses 0..n-1
    wrong: set[Key] = set()

    def near_identity() -> list[float]:
        return [float(v) for v in rng.normal(0.0, IDENTITY_SIGMAS)]

    while len(wrong) < count:
        if policy == "grouped":
            size = min(GROUP, count - len(wrong))
            k = int(rng.integers(2, n - size + 1))
            j = int(rng.integers(0, k - 1))
            pairs = [(j + i, k + i) for i in range(size)]
            measured = near_identity()
        else:
            k = int(rng.integers(2, n))
            if policy == "random":
                j = int(rng.integers(0, k - 1))
            elif policy == "local":
                j = int(rng.integers(max(0, k - LOCAL), k - 1))
            elif policy == "near":
                d = np.hypot(*(optimum[: max(0, k - LOCAL + 1), :2] - optimum[k, :2]).T)
                candidates = np.flatnonzero((d >= NEAR[0]) & (d <= NEAR[1]))
                if not len(candidates):
                    continue
                j = int(rng.choice(candidates))
            else:
                raise ValueError(f"unknown policy {policy!r}")
            pairs = [(j, k)]
            measured = list(real[int(rng.integers(len(real)))]) if policy == "near" else near_identity()
        if any(p in taken for p in pairs):
            continue
        for a, b in pairs:
            out[b]["loop_closures"].append([a, *measured])
            taken.add((a, b))
            wrong.add((a, b))
    return Corrupted(out, frozenset(wrong), steps)


def wrong_sightings(steps: list[dict[str, Any]], share: float) -> Corrupted:
    """``share`` of the sightings given another landmark's id, one seen in the last 500 steps."""
    rng = _seeded("sightings", share)
    where = [(k, i) for k, s in enumerate(steps) for i in range(len(s.get("measurements", [])))]
    out, kept = _copy(steps), _copy(steps)
    wrong: set[Key] = set()
    dropped: set[tuple[int, int]] = set()
    for n in rng.permutation(len(where)):
        if len(wrong) == round(share * len(where)):
            break
        k, i = where[n]
        here = {m[0] for m in out[k]["measurements"]}
        seen = sorted({m[0] for s in out[max(0, k - SIGHTING_WINDOW):k] for m in s["measurements"]} - here)
        if not seen:
            continue
        other = seen[int(rng.integers(len(seen)))]
        out[k]["measurements"][i][0] = other
        wrong.add((k, str(other)))
        dropped.add((k, i))
    for k, i in sorted(dropped, reverse=True):
        del kept[k]["measurements"][i]
    return Corrupted(out, frozenset(wrong), kept)


def with_noise(settings: dict[str, Any], noise: str, name: str) -> dict[str, Any]:
    if name == "victoria_park":
        return {**settings, "measurement_noise": VICTORIA_NOISE}
    if noise == "declared":
        return settings
    return {**settings, **{k: [NOISE_SCALE * v for v in settings[k]]
                           for k in ("motion_noise", "loop_closure_noise") if k in settings}}


def factor_keys(steps: list[dict[str, Any]]) -> Iterator[Key | None]:
    """The key of every factor in the order ``Gtsam`` adds them (None: the prior and the odometry)."""
    yield None
    for k, s in enumerate(steps):
        for m in s.get("measurements", []):
            yield (k, str(m[0]))
        for c in s.get("loop_closures", []):
            yield (int(c[0]), k)
        yield None


# -- references ------------------------------------------------------------------


@dataclass
class Reference:
    poses: np.ndarray  # (n+1, 3)
    landmarks: dict[str, np.ndarray]
    prefixes: dict[int, np.ndarray]  # step count c -> the clean prefix's optimal poses (c+1, 3)


def reference(settings: dict[str, Any], steps: list[dict[str, Any]], label: str, every: int | None = EVERY,
              starts: Callable[[Gtsam], list[object]] | None = None) -> Reference:
    """The optimum of ``steps`` (LM; the lowest error over the extra ``starts``), cached by content."""
    digest = hashlib.sha256(json.dumps([settings, steps, every]).encode()).hexdigest()[:16]
    path = RESULTS / f"optimum-{label}-{digest}.npz"
    n = len(steps)
    if path.exists():
        z = np.load(path)
        return Reference(z["poses"], {str(k): v for k, v in zip(z["landmark_ids"], z["landmarks"], strict=True)},
                         {int(key[7:]): z[key] for key in z.files if key.startswith("prefix_")})
    g = Gtsam(settings, steps)
    graph, dead_reckoning = g.prefix(n)
    candidates = [g.lm(graph, v) for v in [dead_reckoning, *(starts(g) if starts else [])]]
    best = min(candidates, key=graph.error)
    ids = sorted(g.ids, key=g.ids.__getitem__)
    points = np.array([best.atPoint2(g.L(g.ids[i])) for i in ids]).reshape(-1, 2)
    prefixes = {c: g.poses(g.lm(*g.prefix(c)), c + 1) for c in range(every, n, every)} if every else {}
    prefixes[n] = g.poses(best, n + 1)
    RESULTS.mkdir(exist_ok=True)
    np.savez(path, poses=prefixes[n], landmark_ids=np.array(ids, dtype=str), landmarks=points,
             **{f"prefix_{c}": p for c, p in prefixes.items()})
    return Reference(prefixes[n], dict(zip(ids, points, strict=True)), prefixes)


# -- peers -----------------------------------------------------------------------


@dataclass
class Row:
    peer: str
    steps: int  # how many steps it did
    total: float
    p99: float | None = None
    rms: float | None = None  # final trajectory to the reference; None when it did not finish
    landmark_rms: float | None = None
    worst_prefix: float | None = None  # worst RMS at the 1,000th steps it reached
    rejected: set[Key] | None = None


def gate(g: Gtsam, steps: list[dict[str, Any]], values: object) -> set[Key]:
    """The loop closures and sightings whose whitened squared residual exceeds χ²_dim(PROBABILITY)."""
    graph, _ = g.prefix(len(steps))
    bounds = {3: chi2.ppf(PROBABILITY, 3), 2: chi2.ppf(PROBABILITY, 2)}
    return {key for i, key in enumerate(factor_keys(steps))
            if key is not None and 2.0 * graph.at(i).error(values) > bounds[3 if isinstance(key[1], int) else 2]}


def landmark_rms(g: Gtsam, values: object, ref: Reference) -> float | None:
    common = [i for i in ref.landmarks if i in g.ids]
    if not common:
        return None
    ours = np.array([values.atPoint2(g.L(g.ids[i])) for i in common])  # type: ignore[attr-defined]
    return float(np.sqrt(np.mean(np.sum((ours - np.array([ref.landmarks[i] for i in common])) ** 2, axis=1))))


def online_row(run: Run, g: Gtsam, steps: list[dict[str, Any]], ref: Reference) -> Row:
    done = len(run.times)
    row = Row(run.peer, done, run.total, run.ms(99))
    reached = [c for c in ref.prefixes if c in run.kept]
    if reached:
        row.worst_prefix = max(rms(g.poses(run.kept[c], c + 1), ref.prefixes[c]) for c in reached)
    if done == len(steps):
        final = run.kept[done]
        row.rms = rms(g.poses(final, done + 1), ref.poses)
        row.landmark_rms = landmark_rms(g, final, ref)
        row.rejected = gate(g, steps, final)
        if run.decisions is not None:
            row.rejected = {(j, k) for j, k in run.decisions["loop_closures"]} | \
                           {(k, str(i)) for k, i in run.decisions["measurements"]}
    return row


def batch_row(peer: str, g: Gtsam, steps: list[dict[str, Any]], ref: Reference, optimize: Optimizer) -> Row:
    """``optimize(graph, dead reckoning)`` -> (values, rejected) timed; the plain graph of ``g``."""
    graph, dead_reckoning = g.prefix(len(steps))
    t = se2.time.perf_counter()
    values, rejected = optimize(graph, dead_reckoning)
    row = Row(peer, len(steps), se2.time.perf_counter() - t)
    row.rms = rms(g.poses(values, len(steps) + 1), ref.poses)
    row.landmark_rms = landmark_rms(g, values, ref)
    row.rejected = rejected
    return row


def lm_cauchy(cauchy: Gtsam, plain: Gtsam, steps: list[dict[str, Any]]) -> Optimizer:
    """GTSAM's LM on the Cauchy graph from dead reckoning, judged by the gate on the plain one."""
    def optimize(_: object, initial: object) -> tuple[object, set[Key]]:
        values = cauchy.lm(cauchy.prefix(len(steps))[0], initial)
        return values, gate(plain, steps, values)
    return optimize


def gnc_tls(g: Gtsam, steps: list[dict[str, Any]]) -> Optimizer:
    """GTSAM's GNC-TLS from dead reckoning, the prior and the odometry known inliers."""
    gtsam = g.g
    keys = list(factor_keys(steps))

    def optimize(graph: object, initial: object) -> tuple[object, set[Key]]:
        params = gtsam.GncLMParams(gtsam.LevenbergMarquardtParams())
        params.setLossType(gtsam.GncLossType.TLS)
        params.setKnownInliers([i for i, key in enumerate(keys) if key is None])
        gnc = gtsam.GncLMOptimizer(graph, initial, params)
        gnc.setInlierCostThresholdsAtProbability(PROBABILITY)
        values = gnc.optimize()
        weights = gnc.getWeights()
        return values, {key for key, w in zip(keys, weights, strict=True) if key is not None and w < 0.5}

    return optimize


def tls() -> dict[str, Any]:
    """This engine's truncated least squares at the run's probability."""
    return {"kernel": "tls", "probability": PROBABILITY}


def peers_rows(
    settings: dict[str, Any], steps: list[dict[str, Any]], ref: Reference, peers: tuple[str, ...], budget: float
) -> list[Row]:
    plain = Gtsam(settings, steps)
    cauchy = Gtsam(settings, steps, CAUCHY) if {"isam2-cauchy", "lm-cauchy"} & set(peers) else None
    marks = set(ref.prefixes) | {len(steps)}
    rows = []
    for peer in peers:
        if peer in ("ours", "ours-cauchy"):
            run = run_ours(settings, steps, plain, None if peer == "ours" else CAUCHY, marks, budget)
            run.decisions = None  # no decisions of its own without tls: judged by the gate
            rows.append(online_row(run, plain, steps, ref))
        elif peer == "ours-tls":
            rows.append(online_row(run_ours(settings, steps, plain, tls(), marks, budget), plain, steps, ref))
        elif peer == "isam2-cauchy":
            assert cauchy is not None
            run = run_isam2(cauchy, len(steps), "iSAM2 default, cauchy", marks, budget)
            rows.append(online_row(run, plain, steps, ref))
        elif peer == "lm-cauchy":
            assert cauchy is not None
            rows.append(batch_row("GTSAM LM, cauchy (batch)", plain, steps, ref, lm_cauchy(cauchy, plain, steps)))
        elif peer == "gnc-tls":
            rows.append(batch_row("GTSAM GNC-TLS (batch)", plain, steps, ref, gnc_tls(plain, steps)))
        else:
            raise ValueError(f"unknown peer {peer!r}")
        print_row(rows[-1])
    return rows


# -- where the time goes ----------------------------------------------------------

# (phase, the function whose cumulative time it is); sub-phases are indented: they are part of the one above
PHASES = (
    ("step (SE2SLAM.apply)", "slam.py", "apply"),
    ("settle: the step's factors in, a solve", "solver.py", "settle"),
    ("decide (Decisions.decide)", "outliers.py", "decide"),
    ("  gate checks: u of the candidates", "outliers.py", "_squared"),
    ("  joint decision (_jointly)", "outliers.py", "_jointly"),
    ("    S = J H⁻¹ Jᵀ (Solver.innovation)", "solver.py", "innovation"),
    ("    GNC rounds (reduced_gnc)", "outliers.py", "reduced_gnc"),
    ("    single flips (tls_descent)", "outliers.py", "tls_descent"),
    ("    apply: weights into the factor (_apply)", "outliers.py", "_apply"),
    ("      of which Solver.amend (up/downdates, a solve)", "solver.py", "amend"),
    ("    re-check at the true residuals (_consistent)", "outliers.py", "_consistent"),
    ("  both minima (_basins)", "outliers.py", "_basins"),
    ("verify: the error check", "solver.py", "verify"),
    ("relinearize (every caller)", "solver.py", "relinearize"),
)


def profile_phases(settings: dict[str, Any], steps: list[dict[str, Any]], label: str) -> None:
    """This engine's tls on ``steps`` under cProfile on the process clock: a table of the phases' CPU time
    (cProfile's own overhead inflates every figure alike; compare the rows, not with the timed tables)."""
    import cProfile
    import pstats

    from slam_service.engine.se2 import SE2SLAM, SE2Settings

    s = SE2Settings.parse({**settings, "robust": tls()})
    parsed = [s.parse_step(raw) for raw in steps]
    slam = SE2SLAM(s)
    profiler = cProfile.Profile(time.process_time)
    profiler.enable()
    for step in parsed:
        slam.apply(step)
    profiler.disable()
    stats: dict[tuple[str, int, str], Any] = pstats.Stats(profiler).stats  # type: ignore[attr-defined]
    total = {(Path(f).name, name): (calls, cumulative) for (f, _, name), (calls, _, _, cumulative, _)
             in stats.items()}
    whole = total[("slam.py", "apply")][1]
    print(f"\n{label}: {slam.solver.solves} relinearizations, {slam.tls.rounds if slam.tls else 0} GNC rounds")
    print("| phase | calls | CPU s | share of the steps |")
    print("|---|---|---|---|")
    for phase, file, name in PHASES:
        calls, seconds = total.get((file, name), (0, 0.0))
        print(f"| {phase} | {calls} | {seconds:.2f} | {seconds / whole:.0%} |")
    sys.stdout.flush()


def trace_decisions(settings: dict[str, Any], bad: Corrupted, ref: Reference, label: str) -> None:
    """This engine's tls step by step: each stretch of steps a wrong closure stayed accepted, with the
    trajectory's RMS to the clean optimum (its prefix) when it was accepted and when rejected; then
    whether the final estimate is a worse local minimum of its own inlier set (LM on that set from the
    clean optimum against LM from ours)."""
    from slam_service.engine.se2 import SE2SLAM, SE2Settings

    s = SE2Settings.parse({**settings, "robust": tls()})
    slam = SE2SLAM(s)
    wrong = {(int(j), int(i)) for j, i in bad.wrong}
    since: dict[tuple[int, int], tuple[int, float]] = {}  # a wrong closure accepted now -> (step, RMS then)
    spans: list[tuple[tuple[int, int], int, float, int | None, float]] = []
    worst = 0.0
    for k, raw in enumerate(bad.steps):
        slam.apply(s.parse_step(raw))
        error = rms(slam.poses(), ref.poses[: k + 2])
        worst = max(worst, error)
        rejected = {(int(j), int(i)) for j, i in slam.outliers()["loop_closures"]}
        accepted = {w for w in wrong if w[1] <= k and w not in rejected}
        for w in accepted - since.keys():
            since[w] = (k, error)
        for w in since.keys() - accepted:
            spans.append((w, *since.pop(w), k, error))
    spans += [(w, a, e, None, math.nan) for w, (a, e) in since.items()]
    print(f"\n{label}: {len(spans)} stretches of a wrong closure accepted; worst RMS at any step {worst:.3f} m")
    print("| wrong closure (j, k) | k − j | accepted at step | RMS then m | rejected at step | RMS then m |")
    print("|---|---|---|---|---|---|")
    for w, a, e, z, f in sorted(spans, key=lambda x: x[1]):
        print(f"| {w} | {w[1] - w[0]} | {a} | {e:.2f} | {'never' if z is None else z} | {f:.2f} |")
    g = Gtsam(settings, bad.steps)
    graph, _ = g.prefix(len(bad.steps))
    rejected = {(int(j), int(i)) for j, i in slam.outliers()["loop_closures"]}
    inliers = g.g.NonlinearFactorGraph()
    for i, key in enumerate(factor_keys(bad.steps)):
        if key not in rejected:
            inliers.add(graph.at(i))
    n = len(bad.steps) + 1
    ours = g.values(slam.poses(), {})
    for name, start in (("ours", ours), ("LM on our inliers from ours", g.lm(inliers, ours)),
                        ("LM on our inliers from the clean optimum", g.lm(inliers, g.values(ref.poses, {})))):
        print(f"{name}: RMS {rms(g.poses(start, n), ref.poses):.3f} m, "
              f"error over our inliers {inliers.error(start):.1f}")
    print(f"wrong closures accepted at the end: {len(wrong - rejected)}; real ones rejected: {len(rejected - wrong)}; "
          f"acceptances checked by both minima: {slam.tls.basins if slam.tls else 0}; closures refused or taken "
          f"back for their run-mates: {slam.tls.contradicted if slam.tls else 0}")
    sys.stdout.flush()


# -- the table -------------------------------------------------------------------

_context: dict[str, object] = {}


def _f(value: float | None, digits: int) -> str:
    return "–" if value is None else f"{value:.{digits}f}"


def precision_recall(rejected: set[Key] | None, wrong: frozenset[Key]) -> tuple[float | None, float | None]:
    if rejected is None:
        return None, None
    right = len(rejected & wrong)
    return (right / len(rejected) if rejected else (1.0 if not wrong else None)), \
        (right / len(wrong) if wrong else 1.0)


def misses(row: Row, wrong: frozenset[Key], rate: float, clean_time: float, n: int) -> list[str]:
    """The issue's targets this row does not meet (at 50%: riSAM's class, 1 m and 95%)."""
    bound, share = (1.0, 0.95) if rate > 0.2 else (0.1, 0.99)
    precision, recall = precision_recall(row.rejected, wrong)
    out = []
    if row.steps < n:
        out.append(f"stopped at {row.steps}")
    if row.rms is None or row.rms > bound:
        out.append(f"RMS>{bound:g}")
    if row.landmark_rms is not None and row.landmark_rms > bound:
        out.append(f"landmarks>{bound:g}")
    if row.worst_prefix is not None and row.worst_prefix > 0.5:
        out.append("prefix>0.5")
    if precision is None or precision < share:
        out.append(f"P<{share:g}")
    if recall is None or recall < share:
        out.append(f"R<{share:g}")
    if row.total > 1.5 * clean_time:
        out.append("time>1.5×")
    if row.p99 is not None and row.p99 > 50.0:
        out.append("p99>50")
    return out


def print_header(title: str, clean: Row, beyond: int, real: int) -> None:
    """``beyond`` of the ``real`` factors lie beyond their gate at the reference optimum: the TLS
    optimum rejects about as many, so precision is about wrong / (wrong + beyond) at best."""
    print(f"\n## {title}")
    print(f"at the reference optimum {beyond} of the {real} real candidates lie beyond their χ² gate "
          f"(p = {PROBABILITY}); a TLS estimate near it rejects them too")
    print(f"clean graph, ours: {clean.total:.1f} s, p99 {clean.p99:.1f} ms, RMS {_f(clean.rms, 4)} m; "
          "targets (rates ≤ 20%): RMS ≤ 0.1 m at the end, ≤ 0.5 m at every 1,000th step, precision and recall "
          "≥ 0.99, total ≤ 1.5 × ours clean, p99 ≤ 50 ms; at 50%: RMS ≤ 1 m, precision and recall ≥ 0.95")
    print("| policy | rate | wrong | peer | steps | total s | × ours clean | p99 ms | RMS m | landmarks RMS m "
          "| worst RMS at 1,000s m | precision | recall | rejected | targets missed |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    sys.stdout.flush()


def print_row(row: Row) -> None:
    c = _context
    wrong: frozenset[Key] = c["wrong"]  # type: ignore[assignment]
    clean_time: float = c["clean_time"]  # type: ignore[assignment]
    precision, recall = precision_recall(row.rejected, wrong)
    missed = misses(row, wrong, c["rate"], clean_time, c["n"])  # type: ignore[arg-type]
    print(f"| {c['policy']} | {c['rate']:.0%} | {len(wrong)} | {row.peer} | {row.steps} | {row.total:.1f} | "
          f"{row.total / clean_time:.2f} | {_f(row.p99, 1)} | {_f(row.rms, 3)} | {_f(row.landmark_rms, 3)} | "
          f"{_f(row.worst_prefix, 3)} | {_f(precision, 3)} | {_f(recall, 3)} | "
          f"{'–' if row.rejected is None else len(row.rejected)} | {', '.join(missed) or 'none'} |")
    sys.stdout.flush()


def closures_table(name: str, noise: str, limit: int | None, policies: tuple[str, ...], rates: tuple[float, ...],
                   peers: tuple[str, ...], budget: float) -> None:
    settings, steps = load(name)
    steps = steps[:limit] if limit else steps
    settings = with_noise(settings, noise, name)
    ref = reference(settings, steps, f"{name}-{len(steps)}")
    g = Gtsam(settings, steps)
    clean = online_row(run_ours(settings, steps, g, None, set(ref.prefixes), math.inf), g, steps, ref)
    noun = "declared" if noise == "declared" else f"σ × {NOISE_SCALE}"
    beyond = len(gate(g, steps, g.values(ref.poses, {})))
    real = sum(len(s.get("loop_closures", [])) for s in steps)
    print_header(f"outliers: {name}, {len(steps)} steps, noise {noun}, wrong loop closures added", clean, beyond, real)
    for policy in policies:
        for rate in rates:
            bad = false_closures(steps, policy, rate, ref.poses)
            _context.update(policy=policy, rate=rate, wrong=bad.wrong, clean_time=clean.total, n=len(steps))
            peers_rows(settings, bad.steps, ref, peers, budget)


def sightings_table(limit: int | None, shares: tuple[float, ...], peers: tuple[str, ...], budget: float) -> None:
    settings, steps = load("victoria_park")
    steps = steps[:limit] if limit else steps
    settings = with_noise(settings, "declared", "victoria_park")
    clean_ref = reference(settings, steps, f"victoria_park-{len(steps)}", None, _starts(settings, steps))
    g = Gtsam(settings, steps)
    clean = online_row(run_ours(settings, steps, g, None, {len(steps)}), g, steps, clean_ref)
    beyond = len(gate(g, steps, g.values(clean_ref.poses, clean_ref.landmarks)))
    real = sum(len(s.get("measurements", [])) for s in steps)
    print_header(f"outliers: victoria_park, {len(steps)} steps, sightings σ {VICTORIA_NOISE[0]:.3f} m "
                 f"{VICTORIA_NOISE[1]} rad, wrong landmark ids (reference: the graph without them)", clean,
                 beyond, real)
    for share in shares:
        bad = wrong_sightings(steps, share)
        ref = reference(settings, bad.kept, f"victoria_park-{len(steps)}-less-{share:g}", None,
                        _starts(settings, bad.kept))
        _context.update(policy="wrong id", rate=share, wrong=bad.wrong, clean_time=clean.total, n=len(steps))
        peers_rows(settings, bad.steps, ref, peers, budget)


def clean_table(names: tuple[str, ...], limit: int | None) -> None:
    """The clean SE(2) benchmark (benchmarks/se2.py's table) with tls on beside off: on clean data tls
    must change nothing measurable; the notes say what it rejected and how far its estimate is."""
    for name in names:
        settings, steps = load(name)
        steps = steps[:limit] if limit else steps
        n = len(steps)
        g = Gtsam(settings, steps)
        off, on = run_ours(settings, steps, g), run_ours(settings, steps, g, tls())
        assert on.decisions is not None
        rejected = len(on.decisions["loop_closures"]) + len(on.decisions["measurements"])
        moved = rms(g.poses(on.kept[n], n + 1), g.poses(off.kept[n], n + 1))
        on.extra += f"; {rejected} rejected, final poses {moved:.2g} m RMS from tls off"
        runs = [off, on, run_isam2(g, n)]
        ratios, best_at, _ = accuracy(g, runs, n)
        table(name, runs, ratios, best_at[n], n, g)


def _starts(settings: dict[str, Any], steps: list[dict[str, Any]]) -> Callable[[Gtsam], list[object]]:
    """Extra LM starts for a reference, since one start can land in another minimum: iSAM2's answer
    and ours on the same steps."""
    def starts(g: Gtsam) -> list[object]:
        n = len(steps)
        return [run_isam2(g, n, marks={n}).kept[n], run_ours(settings, steps, g, None, {n}).kept[n]]
    return starts


def main() -> None:
    global PROBABILITY
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true",
                        help="w10000's first 3,000 steps, 5%% near, σ × 0.05 (unless given otherwise)")
    parser.add_argument("--data", default="w10000")
    parser.add_argument("--steps", type=int, default=None, help="only the first N steps")
    parser.add_argument("--noise", default=None, help="scaled,declared (the default)")
    parser.add_argument("--policies", default=None, help=f"{','.join(POLICIES)} (the default)")
    parser.add_argument("--rates", default=None, help=f"{','.join(f'{r:g}' for r in RATES)} (the default)")
    parser.add_argument("--peers", default=",".join(PEERS))
    parser.add_argument("--budget", type=float, default=900.0, help="seconds of steps per online run")
    parser.add_argument("--clean", default=None, metavar="DATA",
                        help="instead: the clean benchmark (se2.py's table) with tls on and off, e.g. w100,example")
    parser.add_argument("--sightings", action="store_true", help="Victoria Park with wrong landmark ids instead")
    parser.add_argument("--probability", type=float, default=0.99,
                        help="the gate's χ² probability, for GNC-TLS and for judging the others")
    parser.add_argument("--profile", action="store_true",
                        help="instead: where tls's time goes, per phase (cProfile, CPU), clean and per policy and rate")
    parser.add_argument("--trace", action="store_true",
                        help="ours-tls step by step: which wrong closures stayed accepted, when, and the RMS then")
    parser.add_argument("--clock", choices=("wall", "cpu"), default="wall",
                        help="what a step's time is: wall-clock, or the process's CPU time (on a shared machine)")
    args = parser.parse_args()
    PROBABILITY = args.probability
    if args.clock == "cpu":  # every run (se2.py's too) reads its clock as se2's ``time.perf_counter``
        se2.time = types.SimpleNamespace(perf_counter=time.process_time)
        print("times are the process's CPU time")
    quick = args.quick
    args.steps = args.steps or (3000 if quick else None)
    args.noise = args.noise or ("scaled" if quick else "scaled,declared")
    args.policies = args.policies or ("near" if quick else ",".join(POLICIES))
    args.rates = args.rates or ("0.05" if quick else ",".join(f"{r:g}" for r in RATES))
    peers = tuple(p for p in args.peers.split(",") if p)
    with threadpool_limits(1):
        if args.clean:
            clean_table(tuple(args.clean.split(",")), args.steps)
            return
        if args.profile:
            settings, steps = load(args.data)
            steps = steps[: args.steps] if args.steps else steps
            settings = with_noise(settings, args.noise.split(",")[0], args.data)
            ref = reference(settings, steps, f"{args.data}-{len(steps)}")
            profile_phases(settings, steps, f"{args.data}, {len(steps)} steps, clean")
            for policy in args.policies.split(","):
                for rate in (float(r) for r in args.rates.split(",")):
                    bad = false_closures(steps, policy, rate, ref.poses)
                    profile_phases(settings, bad.steps, f"{args.data}, {len(steps)} steps, {rate:.0%} {policy}")
            return
        if args.trace:
            settings, steps = load(args.data)
            steps = steps[: args.steps] if args.steps else steps
            settings = with_noise(settings, args.noise.split(",")[0], args.data)
            ref = reference(settings, steps, f"{args.data}-{len(steps)}")
            for policy in args.policies.split(","):
                for rate in (float(r) for r in args.rates.split(",")):
                    bad = false_closures(steps, policy, rate, ref.poses)
                    trace_decisions(settings, bad, ref, f"{args.data}, {len(steps)} steps, {rate:.0%} {policy}")
            return
        if args.sightings:
            sightings_table(args.steps, SIGHTING_SHARES, peers, args.budget)
            return
        for noise in args.noise.split(","):
            closures_table(args.data, noise, args.steps, tuple(args.policies.split(",")),
                           tuple(float(r) for r in args.rates.split(",")), peers, args.budget)


if __name__ == "__main__":
    main()
