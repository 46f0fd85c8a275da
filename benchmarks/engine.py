"""The engine against its peers, side by side in one process, on the same data.

    python3 benchmarks/engine.py                     # every workload
    python3 benchmarks/engine.py --workloads VP,W2   # some of them

Peers: this engine (GraphSLAM), GTSAM's iSAM2 (``pip install -e '.[bench]'``;
Point2 variables, BetweenFactorPoint2, relinearization off, asked for the newest
pose after every step, as ours is) and the notebook's dense solve repeated after
every step. A peer that exceeds ``--budget`` seconds on a workload is stopped
there and reported with the steps it did. Peak memory is the process's resident
set above what it held when the run began (the kernel's high-water mark).
"""

from __future__ import annotations

import argparse
import gc
import math
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterator

import numpy as np
from threadpoolctl import threadpool_limits

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from clients import recording  # noqa: E402
from clients.robot import make_data  # noqa: E402
from slam_service.engine import GraphSLAM  # noqa: E402

VICTORIA_PARK = ROOT.parent / "shared" / "data" / "victoria_park_linear.jsonl"


@dataclass
class Workload:
    name: str
    data: list  # [[measurements, [dx, dy]], ...]
    world_size: float
    start: tuple[float, float]
    motion_noise: float
    measurement_noise: float
    noise_model: str

    def sigma(self, noise: float) -> float:
        """The standard deviation that gives this model's weight (1/noise or 1/σ²)."""
        return math.sqrt(noise) if self.noise_model == "seed" else noise


def simulated(name: str, steps: int, landmarks: int, world: float, seed: int = 1) -> Workload:
    w = make_data(steps + 1, landmarks, world, 50.0, 2.0, 2.0, 20.0, seed=seed)
    return Workload(name, w.data, world, (world / 2, world / 2), 2.0, 2.0, "seed")


def victoria_park() -> Workload:
    run = recording.load(VICTORIA_PARK)
    s = run.settings
    data = [[step["measurements"], step["motion"]] for step in run.steps]
    return Workload("VP", data, 1.0, tuple(s["initial_pose"]), s["motion_noise"],
                    s["measurement_noise"], s["noise_model"])


WORKLOADS: dict[str, Callable[[], Workload]] = {
    "notebook": lambda: simulated("notebook", 19, 5, 100.0, seed=0),
    "W1": lambda: simulated("W1", 2000, 200, 450.0),
    "W2": lambda: simulated("W2", 5000, 500, 700.0),
    "W3": lambda: simulated("W3", 20000, 2000, 1400.0),
    "VP": victoria_park,
}


# -- peers: each yields the newest pose after every step -----------------------


def ours(w: Workload) -> Iterator[tuple[float, float]]:
    slam = GraphSLAM(w.world_size, w.motion_noise, w.measurement_noise,
                     initial_pose=w.start, noise_model=w.noise_model)
    for measurements, motion in w.data:
        yield slam.step(measurements, motion)
    return slam  # for timing poses() afterwards


def isam2(w: Workload) -> Iterator[tuple[float, float]]:
    import gtsam

    params = gtsam.ISAM2Params()
    params.relinearizeSkip = 1 << 30  # the model is linear: never relinearize
    params.setRelinearizeThreshold(1e9)
    solver = gtsam.ISAM2(params)
    X, L = (lambda k: gtsam.symbol("x", k)), (lambda j: gtsam.symbol("l", j))
    motion_model = gtsam.noiseModel.Isotropic.Sigma(2, w.sigma(w.motion_noise))
    sight_model = gtsam.noiseModel.Isotropic.Sigma(2, w.sigma(w.measurement_noise))
    graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
    graph.add(gtsam.PriorFactorPoint2(X(0), np.array(w.start), gtsam.noiseModel.Isotropic.Sigma(2, 1.0)))
    pose = np.array(w.start, dtype=float)
    values.insert(X(0), pose)
    seen: set = set()
    for k, (measurements, motion) in enumerate(w.data):
        for ident, dx, dy in measurements:
            if ident not in seen:
                seen.add(ident)
                values.insert(L(ident), pose + (dx, dy))
            graph.add(gtsam.BetweenFactorPoint2(X(k), L(ident), np.array([dx, dy]), sight_model))
        graph.add(gtsam.BetweenFactorPoint2(X(k), X(k + 1), np.array(motion, dtype=float), motion_model))
        values.insert(X(k + 1), pose + motion)
        solver.update(graph, values)
        graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
        pose = solver.calculateEstimatePoint2(X(k + 1))
        yield float(pose[0]), float(pose[1])


def notebook(w: Workload) -> Iterator[tuple[float, float]]:
    """Rebuild the dense Ω, ξ of side 2(N + L) and invert it, after every step."""
    ids: dict = {}
    weight = (lambda n: 1.0 / n) if w.noise_model == "seed" else (lambda n: 1.0 / n**2)
    for t in range(1, len(w.data) + 1):
        steps = w.data[:t]
        for measurements, _ in steps[-1:]:
            for m in measurements:
                ids.setdefault(m[0], len(ids))
        n = t + 1 + len(ids)
        omega, xi = np.zeros((n, n)), np.zeros((n, 2))
        omega[0, 0], xi[0] = 1.0, w.start
        for k, (measurements, motion) in enumerate(steps):
            for ident, dx, dy in measurements:
                a, b, c = k, t + 1 + ids[ident], weight(w.measurement_noise)
                omega[[a, b], [a, b]] += c
                omega[[a, b], [b, a]] -= c
                xi[a] -= np.multiply(c, (dx, dy))
                xi[b] += np.multiply(c, (dx, dy))
            a, b, c = k, k + 1, weight(w.motion_noise)
            omega[[a, b], [a, b]] += c
            omega[[a, b], [b, a]] -= c
            xi[a] -= np.multiply(c, motion)
            xi[b] += np.multiply(c, motion)
        mu = np.linalg.inv(np.kron(omega, np.eye(2))) @ xi.ravel()
        yield float(mu[2 * t]), float(mu[2 * t + 1])


PEERS = {"ours": ours, "iSAM2": isam2, "notebook": notebook}


# -- measuring -----------------------------------------------------------------


def _status(field: str) -> int:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith(field + ":"):
                return int(line.split()[1]) * 1024
    raise KeyError(field)


class PeakMemory:
    """Highest resident set above the start (C++ peers included), from the kernel's
    own high-water mark, reset at the start: no sampling thread to disturb timings."""

    def __enter__(self):
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")  # reset VmHWM to the current resident set
        self.base = _status("VmRSS")
        return self

    def __exit__(self, *exc):
        self.peak = _status("VmHWM")

    @property
    def megabytes(self) -> float:
        return (self.peak - self.base) / 2**20


@dataclass
class Result:
    workload: str
    peer: str
    steps: int
    of: int
    total: float
    times: np.ndarray
    peak_mb: float
    last: tuple[float, float] | None
    poses_ms: float | None = None

    def pct(self, q: float) -> float:
        return float(np.percentile(self.times, q) * 1e3) if len(self.times) else math.nan


def run(peer: str, w: Workload, budget: float) -> Result:
    times, last, final = [], None, None
    gc.collect()  # no peer pays for the garbage of the one before
    with PeakMemory() as memory:
        start = time.perf_counter()
        steps = PEERS[peer](w)
        while True:
            t = time.perf_counter()
            try:
                last = next(steps)
            except StopIteration as stop:
                final = stop.value
                break
            times.append(time.perf_counter() - t)
            if time.perf_counter() - start > budget:
                break
        total = time.perf_counter() - start
        poses_ms = None
        if isinstance(final, GraphSLAM):
            t = time.perf_counter()
            final.poses()
            poses_ms = (time.perf_counter() - t) * 1e3
    return Result(w.name, peer, len(times), len(w.data), total, np.array(times), memory.megabytes,
                  last, poses_ms)


def table(results: list[Result]) -> str:
    head = ("workload", "peer", "steps", "total s", "p50 ms", "p99 ms", "max ms", "peak MB",
            "time / ours", "poses() ms", "|newest - ours|")
    rows = [head]
    mine = {r.workload: r for r in results if r.peer == "ours"}
    for r in results:
        ref = mine.get(r.workload)
        done = r.steps == r.of
        # a peer stopped by the budget: per step time over ours on the same steps
        ratio = "—"
        if ref is not None and r.peer != "ours" and r.steps:
            ours_same = ref.times[: r.steps].sum()
            ratio = f"{r.total / ours_same:,.1f}×" + ("" if done else " (partial)")
        diff = "—"
        if ref is not None and r.peer != "ours" and done and r.last is not None:
            diff = f"{np.abs(np.subtract(r.last, ref.last)).max():.1e}"
        rows.append((
            r.workload, r.peer, f"{r.steps}" + ("" if done else f"/{r.of}"), f"{r.total:.3f}",
            f"{r.pct(50):.3f}", f"{r.pct(99):.3f}", f"{r.times.max() * 1e3:.1f}" if r.steps else "—",
            f"{r.peak_mb:.1f}", ratio, f"{r.poses_ms:.1f}" if r.poses_ms is not None else "—", diff,
        ))
    widths = [max(len(str(row[i])) for row in rows) for i in range(len(head))]
    line = lambda row: "| " + " | ".join(str(c).ljust(wd) for c, wd in zip(row, widths)) + " |"  # noqa: E731
    return "\n".join([line(rows[0]), "|" + "|".join("-" * (wd + 2) for wd in widths) + "|",
                      *map(line, rows[1:])])


def targets(results: list[Result]) -> list[str]:
    by = {(r.workload, r.peer): r for r in results}
    out = []

    def vs_isam(name: str, factor: float):
        o, i = by.get((name, "ours")), by.get((name, "iSAM2"))
        if o and i and i.steps:
            speedup = i.total / o.times[: i.steps].sum()
            partial = "" if i.steps == i.of else f" (iSAM2 stopped by the budget at {i.steps} steps)"
            ok = "met" if speedup >= factor else "NOT met"
            out.append(f"{name}: total at most 1/{factor:g} of iSAM2's: ours is 1/{speedup:.1f} -> {ok}{partial}")

    vs_isam("W2", 50)
    vs_isam("VP", 20)
    o = by.get(("W3", "ours"))
    if o:
        out.append(f"W3: per-step p99 at most 5 ms: {o.pct(99):.2f} ms -> {'met' if o.pct(99) <= 5 else 'NOT met'}"
                   f" (p99.9 {o.pct(99.9):.1f} ms, max {o.times.max() * 1e3:.1f} ms)")
        out.append(f"W3: memory under 100 MB: peak {o.peak_mb:.1f} MB above the start -> "
                   f"{'met' if o.peak_mb < 100 else 'NOT met'}")
        if o.poses_ms is not None:
            out.append(f"W3: poses() for the whole trajectory: {o.poses_ms:.1f} ms")
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--workloads", default="notebook,W1,W2,W3,VP")
    parser.add_argument("--peers", default="ours,iSAM2,notebook")
    parser.add_argument("--budget", type=float, default=300.0, help="seconds per peer and workload")
    args = parser.parse_args(argv)
    if "MALLOC_MMAP_THRESHOLD_" not in os.environ:
        # glibc raises its mmap threshold as big blocks are freed, after which large
        # arrays come from a heap a previous peer left resident and are not seen in
        # the resident set; a fixed threshold keeps each peer's large blocks visible.
        os.environ["MALLOC_MMAP_THRESHOLD_"] = str(128 * 1024)
        os.execv(sys.executable, [sys.executable, __file__, *(argv if argv is not None else sys.argv[1:])])
    threadpool_limits(1, "blas")  # as the service runs the engine (see slam_service/cli.py)
    peers = args.peers.split(",")
    if "iSAM2" in peers:
        try:
            import gtsam  # noqa: F401
        except ImportError:
            print("gtsam is not installed (pip install -e '.[bench]'): iSAM2 left out", file=sys.stderr)
            peers.remove("iSAM2")
    results = []
    for name in args.workloads.split(","):
        w = WORKLOADS[name]()
        for peer in peers:
            budget = args.budget if peer != "notebook" else min(args.budget, 30.0)
            results.append(run(peer, w, budget))
            r = results[-1]
            print(f"  {name:8s} {peer:8s} {r.steps}/{r.of} steps in {r.total:.2f} s", file=sys.stderr)
    print(table(results))
    print()
    print("\n".join(targets(results)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
