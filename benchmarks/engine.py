"""The engine against its peers, side by side in one process, on the same data.

    python3 benchmarks/engine.py                     # every workload, every row of issue 24
    python3 benchmarks/engine.py --workloads VP,W2   # some of them
    python3 benchmarks/engine.py --workloads W3,W4,W5 --peers ours   # the big maps

W4 and W5 are checked for exactness as they run: every ``CHECK_EVERY`` steps the
engine's ``poses()`` and ``landmarks()`` are compared with an independent sparse
batch solve of the same steps (computed before the run, so that its memory is
not the engine's).

Peers: this engine (GraphSLAM), GTSAM's iSAM2 (``pip install -e '.[bench]'``;
Point2 variables, BetweenFactorPoint2, relinearization off, asked for the newest
pose after every step, as ours is) and the notebook's dense solve repeated after
every step. A peer that exceeds ``--budget`` seconds on a workload is stopped
there and reported with the steps it did. Peak memory is the process's resident
set above what it held when the run began (the kernel's high-water mark).

Time is measured twice: wall clock (what the targets are stated in) and CPU time
(``time.thread_time`` of the stepping thread per step, ``time.process_time`` of
every thread for a total), which on a shared machine says what a step costs
rather than how long it waited for a core. The big maps (``--big``, W4 and W5)
run ours alone unless ``--big-peers`` says otherwise: iSAM2 would take hours.
"""

from __future__ import annotations

import argparse
import gc
import hashlib
import math
import os
import pickle
import random
import sys
import time
from collections.abc import Callable, Generator, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from threadpoolctl import threadpool_limits

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from clients import recording  # noqa: E402
from clients.robot import make_data  # noqa: E402
from slam_service.engine import GraphSLAM  # noqa: E402

VICTORIA_PARK = ROOT / "data" / "victoria_park_linear.jsonl"
CACHE = Path(os.environ.get("SLAM_BENCH_CACHE", "/tmp/slam-bench-cache"))
CHECK_EVERY = 10_000  # steps between exactness checks on W4 and W5


@dataclass
class Workload:
    name: str
    data: list[Any]  # [[measurements, [dx, dy]], ...]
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


def make_data_vectorized(N: int, num_landmarks: int, world_size: float, measurement_range: float,
                         motion_noise: float, measurement_noise: float, distance: float, seed: int,
                         every_landmark_seen: bool = True) -> list[Any]:
    """``clients.robot.make_data(...).data``, the same floats, with numpy doing ``sense()``.

    make_data loops in Python over every landmark at every step (W5: 5·10⁹
    iterations). numpy's RandomState is the same Mersenne Twister as ``random``
    and its ``random_sample`` the same 53-bit double, so the generator's state is
    handed over and drawn in the same order; the arithmetic is done in the same
    order too. :func:`check_vectorized` compares the two on small worlds.

    ``every_landmark_seen=False`` keeps the first world even if some landmark was
    never in range (make_data would start over): W5's path covers its world about
    four times, so some 2 % of its landmarks are never seen and make_data would
    start over and over, 20 minutes a world.
    """
    internal = random.Random(seed).getstate()[1]
    rs = np.random.RandomState()
    rs.set_state(("MT19937", np.array(internal[:624], dtype=np.uint32), internal[624], 0, 0.0))
    draw = rs.random_sample
    for _ in range(1000):
        x = y = world_size / 2.0
        marks = np.array([[round(draw() * world_size), round(draw() * world_size)]
                          for _ in range(num_landmarks)], dtype=float)
        seen = np.zeros(num_landmarks, dtype=bool)
        heading = draw() * 2.0 * math.pi
        dx, dy = math.cos(heading) * distance, math.sin(heading) * distance
        data: list[list[Any]] = []
        for _ in range(N - 1):
            noise = (draw(2 * num_landmarks) * 2.0 - 1.0) * measurement_noise
            mx = marks[:, 0] - x + noise[0::2]
            my = marks[:, 1] - y + noise[1::2]
            inside = np.flatnonzero((np.abs(mx) < measurement_range) & (np.abs(my) < measurement_range))
            seen[inside] = True
            sightings = zip(inside.tolist(), mx[inside].tolist(), my[inside].tolist(), strict=True)
            data.append([[list(m) for m in sightings], None])
            while True:
                nx = x + dx + (draw() * 2.0 - 1.0) * motion_noise
                ny = y + dy + (draw() * 2.0 - 1.0) * motion_noise
                if 0.0 <= nx <= world_size and 0.0 <= ny <= world_size:
                    break
                heading = draw() * 2.0 * math.pi
                dx, dy = math.cos(heading) * distance, math.sin(heading) * distance
            x, y = nx, ny
            data[-1][1] = [dx, dy]
        if seen.all() or not every_landmark_seen:
            return data
    raise ValueError("no world had every landmark seen")


def check_vectorized() -> None:
    for args, seed in (((20, 5, 100.0, 50.0, 2.0, 2.0, 20.0), 0), ((801, 60, 300.0, 50.0, 2.0, 2.0, 20.0), 3)):
        if make_data_vectorized(*args, seed) != make_data(*args, seed=seed).data:
            raise AssertionError(f"the vectorized make_data differs from clients.robot's on {args}")


def big(name: str, steps: int, landmarks: int, world: float, seed: int = 1, every_landmark_seen: bool = True
        ) -> Workload:
    """A world as ``simulated`` makes it, generated vectorized and cached on disk."""
    args = (steps + 1, landmarks, world, 50.0, 2.0, 2.0, 20.0, seed, every_landmark_seen)
    path = CACHE / f"{name}-{hashlib.sha256(repr(args).encode()).hexdigest()[:16]}.pickle"
    if path.exists():
        data = pickle.loads(path.read_bytes())
    else:
        check_vectorized()
        data = make_data_vectorized(*args)
        CACHE.mkdir(parents=True, exist_ok=True)
        path.write_bytes(pickle.dumps(data, protocol=pickle.HIGHEST_PROTOCOL))
    return Workload(name, data, world, (world / 2, world / 2), 2.0, 2.0, "seed")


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
    "W4": lambda: big("W4", 40_000, 10_000, 3200.0),
    "W5": lambda: big("W5", 100_000, 50_000, 7100.0, every_landmark_seen=False),
}
CHECKED = {"W4", "W5"}  # exactness checked every CHECK_EVERY steps as they run
BIG = {"W4", "W5"}  # run by --big-peers alone


# -- peers: each yields the newest pose after every step -----------------------


def ours(
    w: Workload, check: Callable[[int, GraphSLAM], None] | None = None, **tuning: Any
) -> Generator[tuple[float, float], None, GraphSLAM]:
    """``tuning``: GraphSLAM's speed-and-memory settings (``sparse_active_limit``), never its answer."""
    slam = GraphSLAM(w.world_size, w.motion_noise, w.measurement_noise,
                     initial_pose=w.start, noise_model=w.noise_model, **tuning)
    for k, (measurements, motion) in enumerate(w.data, 1):
        pose = slam.step(measurements, motion)
        if check is not None and (k % CHECK_EVERY == 0 or k == len(w.data)):
            check(k, slam)
        yield pose
    return slam  # for timing poses() afterwards


def sparse_reference(w: Workload, steps: int) -> tuple[np.ndarray, dict[str, Any]]:
    """The batch solution of the first ``steps`` steps: Ω from tests/engine/reference.py's
    triplets (written apart from the engine), solved by CHOLMOD with one refinement."""
    import scipy.sparse as sp
    from sksparse.cholmod import cholesky

    sys.path.insert(0, str(ROOT / "tests" / "engine"))
    from reference import triplets  # type: ignore[import-not-found]  # tests/engine, put on the path above

    rows, cols, vals, xi, ids = triplets(w.data[:steps], w.start, w.motion_noise, w.measurement_noise,
                                         w.noise_model)
    n = len(xi)
    omega = sp.csc_matrix((vals, (rows, cols)), shape=(n, n))
    factor = cholesky(omega)
    mu = factor(xi)
    mu += factor(xi - omega @ mu)
    return mu[: steps + 1], dict(zip(ids, mu[steps + 1 :], strict=False))


class Exactness:
    """Compares the engine with precomputed batch solutions at checkpoints; the time
    spent comparing is kept apart so that it is not counted as the step's."""

    def __init__(self, w: Workload) -> None:
        self.world = w.world_size
        marks = list(range(CHECK_EVERY, len(w.data) + 1, CHECK_EVERY))
        if not marks or marks[-1] != len(w.data):
            marks.append(len(w.data))
        self.references = {k: sparse_reference(w, k) for k in marks}
        self.errors: list[tuple[int, float]] = []  # (step, max |engine - batch| / world size)
        self.spent = 0.0

    def __call__(self, k: int, slam: GraphSLAM) -> None:
        t = time.perf_counter()
        poses, landmarks = self.references[k]
        error = float(np.abs(slam.poses() - poses).max())
        estimate = slam.landmarks()
        if estimate.keys() != landmarks.keys():
            raise AssertionError(f"step {k}: the engine's landmark ids differ from the batch solve's")
        error = max(error, max(float(np.abs(np.subtract(estimate[i], v)).max()) for i, v in landmarks.items()))
        self.errors.append((k, error / self.world))
        self.spent += time.perf_counter() - t

    @property
    def worst(self) -> float:
        return max(e for _, e in self.errors) if self.errors else math.nan


def isam2(w: Workload) -> Iterator[tuple[float, float]]:
    import gtsam

    params = gtsam.ISAM2Params()
    params.relinearizeSkip = 1 << 30  # the model is linear: never relinearize
    params.setRelinearizeThreshold(1e9)
    solver = gtsam.ISAM2(params)
    X: Callable[[int], int]
    L: Callable[[int], int]
    X, L = (lambda k: gtsam.symbol("x", k)), (lambda j: gtsam.symbol("l", j))
    motion_model = gtsam.noiseModel.Isotropic.Sigma(2, w.sigma(w.motion_noise))
    sight_model = gtsam.noiseModel.Isotropic.Sigma(2, w.sigma(w.measurement_noise))
    graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
    graph.add(gtsam.PriorFactorPoint2(X(0), np.array(w.start), gtsam.noiseModel.Isotropic.Sigma(2, 1.0)))
    pose = np.array(w.start, dtype=float)
    values.insert(X(0), pose)
    seen: set[Any] = set()
    for k, (measurements, motion) in enumerate(w.data):
        for ident, dx, dy in measurements:
            if ident not in seen:
                seen.add(ident)
                values.insert(L(ident), pose + np.array((dx, dy)))  # a Point2: the pose moved by the sighting
            graph.add(gtsam.BetweenFactorPoint2(X(k), L(ident), np.array([dx, dy]), sight_model))
        graph.add(gtsam.BetweenFactorPoint2(X(k), X(k + 1), np.array(motion, dtype=float), motion_model))
        values.insert(X(k + 1), pose + motion)
        solver.update(graph, values)
        graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
        pose = solver.calculateEstimatePoint2(X(k + 1))
        yield float(pose[0]), float(pose[1])


def notebook(w: Workload) -> Iterator[tuple[float, float]]:
    """Rebuild the dense Ω, ξ of side 2(N + L) and invert it, after every step."""
    ids: dict[str, Any] = {}
    weight: Callable[[float], float] = (lambda n: 1.0 / n) if w.noise_model == "seed" else (lambda n: 1.0 / n**2)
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

    def __enter__(self) -> PeakMemory:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")  # reset VmHWM to the current resident set
        self.base = _status("VmRSS")
        return self

    def __exit__(self, *exc: object) -> None:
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
    exact: float | None = None  # worst |engine - batch| / world size at the checkpoints
    stopped: str = ""  # "budget" or "memory" when the peer was stopped before the end
    total_cpu: float = math.nan  # CPU seconds of every thread
    cpu: np.ndarray = field(default_factory=lambda: np.empty(0))  # CPU seconds of the stepping thread, per step

    def pct(self, q: float) -> float:
        return float(np.percentile(self.times, q) * 1e3) if len(self.times) else math.nan

    def cpu_pct(self, q: float) -> float:
        return float(np.percentile(self.cpu, q) * 1e3) if len(self.cpu) else math.nan

    @property
    def max_ms(self) -> float:
        return float(self.times.max() * 1e3) if len(self.times) else math.nan

    @property
    def cpu_max_ms(self) -> float:
        return float(self.cpu.max() * 1e3) if len(self.cpu) else math.nan


def run(peer: str, w: Workload, budget: float, memory_limit: float = math.inf, **tuning: Any) -> Result:
    """Step ``peer`` through ``w`` until it ends, or ``budget`` seconds, or ``memory_limit``
    MB above the start (checked every 100 steps: a design that cannot hold the map
    is stopped before it takes the machine). ``tuning`` goes to ours (see :func:`ours`)."""
    times, cpu, last, final = [], [], None, None
    check = Exactness(w) if peer == "ours" and w.name in CHECKED else None
    gc.collect()  # no peer pays for the garbage of the one before
    stopped = ""
    with PeakMemory() as memory:
        start, start_cpu = time.perf_counter(), time.process_time()
        steps = ours(w, check, **tuning) if peer == "ours" else PEERS[peer](w)
        while True:
            t, c = time.perf_counter(), time.thread_time()
            spent = check.spent if check is not None else 0.0
            try:
                last = next(steps)
            except StopIteration as stop:
                final = stop.value
                break
            checked = (check.spent - spent) if check is not None else 0.0
            times.append(time.perf_counter() - t - checked)
            cpu.append(time.thread_time() - c - checked)
            if time.perf_counter() - start > budget:
                stopped = "budget"
                break
            if len(times) % 100 == 0 and (_status("VmRSS") - memory.base) / 2**20 > memory_limit:
                stopped = "memory"
                break
        total = time.perf_counter() - start - (check.spent if check is not None else 0.0)
        total_cpu = time.process_time() - start_cpu - (check.spent if check is not None else 0.0)
        poses_ms = None
        if isinstance(final, GraphSLAM):
            t = time.perf_counter()
            final.poses()
            poses_ms = (time.perf_counter() - t) * 1e3
    return Result(w.name, peer, len(times), len(w.data), total, np.array(times), memory.megabytes,
                  last, poses_ms, check.worst if check is not None else None, stopped, total_cpu, np.array(cpu))


def table(results: list[Result]) -> str:
    head = ("workload", "peer", "steps", "total s", "CPU s", "p50 ms", "p99 ms", "max ms", "CPU p99 ms",
            "CPU max ms", "peak MB", "time / ours", "CPU / ours", "poses() ms", "|newest - ours|",
            "max err / world")
    rows = [head]
    mine = {r.workload: r for r in results if r.peer == "ours"}
    for r in results:
        ref = mine.get(r.workload)
        done = r.steps == r.of
        # a peer stopped by the budget: per step time over ours on the same steps
        ratio = cpu_ratio = "—"
        if ref is not None and r.peer != "ours" and r.steps:
            partial = "" if done else " (partial)"
            ratio = f"{r.total / ref.times[: r.steps].sum():,.1f}×" + partial
            cpu_ratio = f"{r.total_cpu / ref.cpu[: r.steps].sum():,.1f}×" + partial
        diff = "—"
        if ref is not None and r.peer != "ours" and done and r.last is not None and ref.last is not None:
            diff = f"{np.abs(np.subtract(r.last, ref.last)).max():.1e}"
        rows.append((
            r.workload, r.peer, f"{r.steps}" + ("" if done else f"/{r.of} ({r.stopped or 'budget'})"),
            f"{r.total:.3f}", f"{r.total_cpu:.3f}",
            f"{r.pct(50):.3f}", f"{r.pct(99):.3f}", f"{r.max_ms:.1f}", f"{r.cpu_pct(99):.3f}", f"{r.cpu_max_ms:.1f}",
            f"{r.peak_mb:.1f}", ratio, cpu_ratio, f"{r.poses_ms:.1f}" if r.poses_ms is not None else "—", diff,
            f"{r.exact:.1e}" if r.exact is not None else "—",
        ))
    widths = [max(len(str(row[i])) for row in rows) for i in range(len(head))]
    line: Callable[[Sequence[object]], str]
    line = lambda row: "| " + " | ".join(str(c).ljust(wd) for c, wd in zip(row, widths, strict=False)) + " |"  # noqa: E731
    return "\n".join([line(rows[0]), "|" + "|".join("-" * (wd + 2) for wd in widths) + "|",
                      *map(line, rows[1:])])


def targets(results: list[Result]) -> list[str]:
    """Issue 24's engine rows (and the earlier ones), each with its target; wall clock, CPU time beside it."""
    by = {(r.workload, r.peer): r for r in results}
    out = []

    def vs_isam(name: str, factor: float) -> None:
        o, i = by.get((name, "ours")), by.get((name, "iSAM2"))
        if o and i and i.steps:
            speedup = i.total / o.times[: i.steps].sum()
            cpu = i.total_cpu / o.cpu[: i.steps].sum()
            partial = "" if i.steps == i.of else f" (iSAM2 stopped by the budget at {i.steps} steps)"
            out.append(f"{name}: total at most 1/{factor:g} of iSAM2's: ours is 1/{speedup:.1f} "
                       f"(CPU 1/{cpu:.1f}) -> {_met(speedup >= factor)}{partial}")

    for name in ("W1", "W2", "W3"):
        vs_isam(name, 50)
    vs_isam("VP", 20)
    o = by.get(("W3", "ours"))
    if o:
        out.append(f"W3: per-step p99 at most 5 ms: {o.pct(99):.2f} ms (CPU {o.cpu_pct(99):.2f} ms) -> "
                   f"{_met(o.pct(99) <= 5)} (p99.9 {o.pct(99.9):.1f} ms, max {o.max_ms:.1f} ms)")
        out.append(f"W3: memory under 100 MB: peak {o.peak_mb:.1f} MB above the start -> {_met(o.peak_mb < 100)}")
        if o.poses_ms is not None:
            out.append(f"W3: poses() for the whole trajectory: {o.poses_ms:.1f} ms")
    o = by.get(("W4", "ours"))
    if o and o.steps:
        out.append(f"W4: per-step p99 at most 10 ms: {o.pct(99):.2f} ms (CPU {o.cpu_pct(99):.2f} ms) -> "
                   f"{_met(o.pct(99) <= 10)}")
        out.append(f"W4: no step over 250 ms: max {o.max_ms:.1f} ms (CPU {o.cpu_max_ms:.1f} ms) -> "
                   f"{_met(o.max_ms <= 250)}")
        out.append(f"W4: memory at most 300 MB above the start: {o.peak_mb:.1f} MB -> {_met(o.peak_mb <= 300)}")
    o = by.get(("W5", "ours"))
    if o and o.steps:
        done = o.steps == o.of
        out.append(f"W5: runs to the end in at most 30 minutes: {o.steps}/{o.of} steps in {o.total:.0f} s -> "
                   f"{_met(done and o.total <= 1800)}" + ("" if done else f" (stopped by the {o.stopped})"))
        out.append(f"W5: memory at most 1.5 GB above the start: {o.peak_mb:.1f} MB -> {_met(o.peak_mb <= 1536)}")
        out.append(f"W5: no step over 500 ms: max {o.max_ms:.1f} ms (CPU {o.cpu_max_ms:.1f} ms) -> "
                   f"{_met(o.max_ms <= 500)}")
    for name in sorted(CHECKED):
        o = by.get((name, "ours"))
        if o and o.exact is not None and math.isnan(o.exact):
            out.append(f"{name}: stopped before its first exactness check at {CHECK_EVERY:,} steps")
        elif o and o.exact is not None:
            out.append(f"{name}: poses() and landmarks() equal a sparse batch solve to 1e-9 of the world's size "
                       f"every {CHECK_EVERY:,} steps: worst {o.exact:.1e} -> {_met(o.exact <= 1e-9)}")
    out.extend(growth(results))
    return out


def _met(ok: bool) -> str:
    return "met" if ok else "NOT met"


def growth(results: list[Result]) -> list[str]:
    """p50 per step of W3, W4, W5 side by side, against the square root of the map's size."""
    sizes = {"W3": 2_000, "W4": 10_000, "W5": 50_000}
    mine = [r for r in results if r.peer == "ours" and r.workload in sizes and r.steps]
    if len(mine) < 2:
        return []
    base = mine[0]
    cells = []
    for r in mine:
        root = math.sqrt(sizes[r.workload] / sizes[base.workload])
        ratio = r.pct(50) / base.pct(50)
        cells.append(f"{r.workload} {r.pct(50):.3f} ms ({ratio:.1f}x {base.workload}; sqrt of the size: {root:.1f}x"
                     + ("" if r.steps == r.of else f"; {r.steps}/{r.of} steps") + ")")
    worst = max(r.pct(50) / base.pct(50) / math.sqrt(sizes[r.workload] / sizes[base.workload]) for r in mine)
    return ["p50 per step: " + ", ".join(cells) + f" -> grows at most like the square root: {_met(worst <= 1.0)}"]


# -- a fold prepared ahead: what it would face ------------------------------------


def replay(frontier: Any, problem: Any, first: int, last: int) -> None:
    """Steps ``first``..``last - 1`` applied to ``frontier`` from the stored constraints, as GraphSLAM.apply
    applies a step (first sightings and activations in the step's order, then the re-sightings, the motion)."""
    pose, landmark = np.array(problem.sight_pose), problem.sight_landmark
    at = np.searchsorted(pose, np.arange(first, last + 1)).tolist()
    dx, dy, w = problem.sight_dx, problem.sight_dy, problem.sight_w
    for k in range(first, last):
        seen, z, variance = [], [], []
        for i in range(at[k - first], at[k - first + 1]):
            if landmark[i] == frontier.landmarks:
                frontier.new_landmark(dx[i], dy[i], 1.0 / w[i])
            else:
                seen.append(frontier.position(landmark[i]))
                z.append((dx[i], dy[i]))
                variance.append(1.0 / w[i])
        if seen:
            frontier.observe(seen, z, variance)
        frontier.move(problem.motion_dx[k], problem.motion_dy[k], 1.0 / problem.motion_w[k])
        frontier.maintain()


def gil_held(call: Callable[[], Any]) -> tuple[float, float]:
    """(CPU seconds of ``call``, the longest a thread sleeping 1 ms at a time waited meanwhile): how long
    ``call`` keeps the GIL from the others."""
    import threading

    gaps, done = [0.0], threading.Event()

    def sleeper() -> None:
        t = time.perf_counter()
        while not done.is_set():
            time.sleep(0.001)
            now = time.perf_counter()
            gaps.append(now - t)
            t = now

    thread = threading.Thread(target=sleeper)
    thread.start()
    time.sleep(0.01)
    c = time.thread_time()
    call()
    cpu = time.thread_time() - c
    done.set()
    thread.join()
    return cpu, max(gaps)


def stepped(w: Workload, at: int) -> GraphSLAM:
    """Ours after the first ``at`` steps of ``w``."""
    slam = GraphSLAM(w.world_size, w.motion_noise, w.measurement_noise, initial_pose=w.start,
                     noise_model=w.noise_model)
    for measurements, motion in w.data[:at]:
        slam.step(measurements, motion)
    return slam


def next_fold(slam: GraphSLAM, w: Workload) -> tuple[int, float]:
    """``slam`` stepped on through its next sparse fold: (its steps then, the folding step's CPU seconds)."""
    while True:
        before = slam._frontier
        c = time.thread_time()
        slam.step(*w.data[slam.steps])
        if slam._frontier is not before and slam.sparse:
            return slam.steps, time.thread_time() - c


def fold_ahead(w: Workload, at: int, after: int) -> list[str]:
    """A fold prepared ahead on a second core, at its best: at the first sparse fold after step ``at`` (k0),
    its CPU time W; the steps after k0 go on over the old prior, unfolded, for ``after`` steps; a fold started
    at k0 on a free core would be ready after the steps whose CPU adds up to W (no GIL shared: the best case).
    Printed: W, those steps and the active set they reach, the steps' CPU by active-set size, the replay of
    the steps since k0 on a frontier over the prior of k0, and how long each factorization holds the GIL."""
    import scipy.sparse.linalg as spla
    from sksparse.cholmod import cholesky

    from slam_service.engine.point.frontier import Frontier
    from slam_service.engine.point.sparse_prior import SparsePrior

    slam = stepped(w, at)
    k, fold = next_fold(slam, w)
    k0, prior = k, slam._frontier.prior
    assert isinstance(prior, SparsePrior)
    omega, _ = slam._constraints.axis_information(len(slam.landmark_ids))
    planned = prior._next.extended(slam.steps + 1, len(slam.landmark_ids)) if prior._next is not None else None
    slam._frontier.active_limit = 1 << 30  # no fold from here on: the old prior serves while the new is made
    cpu, size = [], []
    for measurements, motion in w.data[k0 : k0 + after]:
        c = time.thread_time()
        slam.step(measurements, motion)
        cpu.append(time.thread_time() - c)
        size.append(slam._frontier.active.size)
    spent = np.cumsum(cpu)
    ready = int(np.searchsorted(spent, fold)) + 1  # steps done when a fold started at k0 is
    out = [f"{w.name}: a sparse fold at step {k0} ({omega.shape[0]} variables): {fold * 1e3:.0f} ms of CPU on the "
           "step's path; on a free core it would be ready "
           + (f"after {ready} steps (their CPU: {spent[ready - 1] * 1e3:.0f} ms), the active set then "
              f"{size[ready - 1]} variables" if ready <= len(cpu) else f"after more than {len(cpu)} steps")
           + f" (the bound: {prior.active_limit})"]
    out.append("| steps after k0 | active variables | CPU p50 ms | CPU p99 ms | CPU max ms |")
    out.append("|----------------|------------------|------------|------------|------------|")
    for a in range(0, len(cpu), 100):
        band = np.array(cpu[a : a + 100]) * 1e3
        out.append(f"| {a + 1}-{a + len(band)} | {size[a]}-{size[a + len(band) - 1]} | {np.median(band):.2f} | "
                   f"{np.percentile(band, 99):.2f} | {band.max():.1f} |")
    fresh = Frontier(prior)  # the prior of k0 again (its anchors cleared): the steps since k0 replayed on it
    c, done = time.thread_time(), k0
    for m in (50, 100, 200, 300, 400):
        if m > after:
            break
        replay(fresh, slam._constraints, done, k0 + m)
        done = k0 + m
        out.append(f"replay of {m} steps since k0: {(time.thread_time() - c) * 1e3:.0f} ms of CPU, "
                   f"active {fresh.active.size}")
    if planned is not None:  # the fold's own factorization, as the engine does it and by SuperLU
        permuted = omega.tocsr()[planned][:, planned].tocsc()
        del slam, fresh, prior
        for name, factor in (
            ("CHOLMOD (scikit-sparse) with L()", lambda: cholesky(permuted, ordering_method="natural").L()),
            ("SuperLU (splu) alone", lambda: spla.splu(permuted, permc_spec="NATURAL", diag_pivot_thresh=0.0,
                                                       options={"SymmetricMode": True})),
        ):
            held, gap = gil_held(factor)
            out.append(f"{name}: {held * 1e3:.0f} ms of CPU, the GIL held up to {gap * 1e3:.0f} ms at a time")
        lu = spla.splu(permuted, permc_spec="NATURAL", diag_pivot_thresh=0.0, options={"SymmetricMode": True})
        held, gap = gil_held(lambda: (lu.L, lu.U))
        out.append(f"SuperLU's factor read out (L, U as CSC): {held * 1e3:.0f} ms of CPU, the GIL held up to "
                   f"{gap * 1e3:.0f} ms at a time")
    return out


# -- the factor updated between folds instead of made anew: what it would cost ------------------------------


def fold_update(w: Workload, at: int, folds: int) -> list[str]:
    """From the first sparse fold after step ``at`` (the base), the next ``folds`` folds measured as the
    alternatives to factoring Ω anew would make them (CPU of this thread, each once).

    Kept order: the base factor's columns, the variables new since (the tail) last. Ω_f over the base's
    variables is Ω_b + D: D's support and rank, and CHOLMOD's rank-r update of the base factor by it
    (``update_inplace``, C Cᵀ = D), on the supernodal factor (converted to simplicial by CHOLMOD) and on a
    simplicial one; W = L⁻¹ Ω_on (the tail's coupling, sparse along the anchors' paths) and the tail's dense
    Schur complement S = Ω_nn - Wᵀ W; the columns of L a change reaches (R, the paths to the root from the
    changed ones: what a partial re-factorization recomputes), their share of the factorization's flops
    (Σ count²) and that of the clean columns' updates onto them; that partial re-factorization, the reached
    columns and the tail in an order of their own (METIS's), from Ω_f[R ∪ tail] less the clean columns'
    updates; and Ω_f factored anew in the kept order against the order the engine's fold used."""
    import scipy.linalg as sla
    import scipy.sparse as sp
    from sksparse.cholmod import cholesky

    from slam_service.engine.point.sparse_prior import SparsePrior

    slam = stepped(w, at)
    caught: list[tuple[int, float, Any, int, np.ndarray]] = []  # per fold: step, its CPU, Ω, poses, L's order
    while len(caught) <= folds:
        k, cpu = next_fold(slam, w)
        prior = slam._frontier.prior
        assert isinstance(prior, SparsePrior)
        omega, _ = slam._constraints.axis_information(len(slam.landmark_ids))
        caught.append((k, cpu, omega.tocsr(), slam.steps + 1, np.argsort(prior._factor.iperm)))
    del slam, prior

    def ms(t: float) -> str:
        return f"{(time.thread_time() - t) * 1e3:.0f}"

    k0, _, omega0, poses0, order = caught[0]
    n0 = len(order)
    base = omega0[order][:, order].tocsc()
    t = time.thread_time()
    supernodal = cholesky(base, ordering_method="natural", mode="supernodal")
    out = [f"{w.name}: the base fold at step {k0} ({n0} variables): CHOLMOD in its order {ms(t)} ms (supernodal)"]
    t = time.thread_time()
    simplicial = cholesky(base, ordering_method="natural", mode="simplicial")
    out[-1] += f", {ms(t)} ms (simplicial); nnz(L) {supernodal.L().nnz}"
    flops0 = float((np.diff(supernodal.L().indptr).astype(float) ** 2).sum())
    out.append("| fold | step | today's fold ms | tail | D support | rank D | update, supernodal ms | update, "
               "simplicial ms | L⁻¹ Ω_on ms | its nnz | S, chol ms | changed columns' paths | their flops | "
               "clean columns' flops onto them | partial re-factorization ms | kept order: nnz(L) | its factor ms | "
               "today's order: its factor ms |")
    out.append("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for f, (step, cpu, omega, poses, planned) in enumerate(caught[1:], 1):
        n = omega.shape[0]
        variable = np.arange(n0)
        old = np.where(variable < poses0, variable, variable + (poses - poses0))[order]  # Ω_f index of each column
        new = np.setdiff1d(np.arange(n), old)
        d = (omega[old][:, old] - base).tocsc()
        d.eliminate_zeros()
        support = np.unique(d.nonzero()[0])
        value, vector = np.linalg.eigh(d[support][:, support].toarray())
        positive = value > 1e-12 * value.max()
        update = np.zeros((n0, int(positive.sum())))
        update[support] = vector[:, positive] * np.sqrt(value[positive])
        update = sp.csc_matrix(update)
        times = []
        for factor in (supernodal.copy(), simplicial.copy()):
            t = time.thread_time()
            factor.update_inplace(update)
            times.append(ms(t))
        lower = factor.L()
        lower.sort_indices()
        coupling = omega[old][:, new].tocsc()
        t = time.thread_time()
        tail = factor.solve_L(coupling, use_LDLt_decomposition=False)
        times.append(ms(t))
        t = time.thread_time()
        sla.cholesky(omega[new][:, new].toarray() - (tail.T @ tail).toarray(), lower=True)
        times.append(ms(t))
        counts = np.diff(lower.indptr)
        parent = np.full(n0, -1)
        below = counts > 1
        parent[below] = lower.indices[lower.indptr[:-1][below] + 1]
        reached = np.zeros(n0, dtype=bool)
        for column in np.union1d(support, np.unique(coupling.nonzero()[0])).tolist():
            while column != -1 and not reached[column]:
                reached[column] = True
                column = parent[column]
        flops = counts.astype(float) ** 2
        # a partial re-factorization (its own order for what is reached and the tail): the clean columns'
        # updates of the reached ones, U = L[R, clean] L[R, clean]ᵀ, then Ω_f[R ∪ tail] - U factored anew
        column = np.repeat(np.arange(n0), counts)
        cross = reached[lower.indices] & ~reached[column]
        onto = np.bincount(column[cross], minlength=n0).astype(float)
        t = time.thread_time()
        clean = sp.csr_matrix((lower.data[cross], (lower.indices[cross], column[cross])), shape=(n0, n0))[reached]
        schur = (clean @ clean.T).tocsc()
        rest = np.concatenate((old[reached], new))
        reduced = (omega[rest][:, rest] - sp.block_diag((schur, sp.csc_matrix((len(new), len(new)))))).tocsc()
        cholesky(reduced, ordering_method="metis")
        times.append(ms(t))
        kept = omega[np.concatenate((old, new))][:, np.concatenate((old, new))].tocsc()
        t = time.thread_time()
        again = cholesky(kept, ordering_method="natural", mode="supernodal")
        times.append(ms(t))
        today = omega[planned][:, planned].tocsc()
        t = time.thread_time()
        cholesky(today, ordering_method="natural", mode="supernodal")
        times.append(ms(t))
        out.append(f"| {f} | {step} | {cpu * 1e3:.0f} | {len(new)} | {len(support)} | {update.shape[1]} | "
                   f"{times[0]} | {times[1]} | {times[2]} | {tail.nnz} | {times[3]} | {int(reached.sum())} "
                   f"({reached.mean():.1%}) | {flops[reached].sum() / flops.sum():.1%} | "
                   f"{(onto ** 2).sum() / flops.sum():.1%} | {times[4]} | {again.L().nnz} | {times[5]} | {times[6]} |")
    out.append(f"(the base factor's flops, Σ count²: {flops0:.3g}; 'today's order': the one the engine's fold used, "
               "planned at the fold before or METIS's; nnz(L) of supernodal factors, their zeros counted)")
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--workloads", default="notebook,W1,W2,W3,VP,W4,W5")
    parser.add_argument("--peers", default="ours,iSAM2,notebook")
    parser.add_argument("--big-peers", default="ours", help=f"peers on {', '.join(sorted(BIG))}")
    parser.add_argument("--big-budget", type=float, default=3600.0,
                        help=f"seconds per peer on {', '.join(sorted(BIG))}")
    parser.add_argument("--budget", type=float, default=300.0, help="seconds per peer and workload")
    parser.add_argument("--memory-limit", type=float, default=4096.0,
                        help="MB above the start at which a peer is stopped (the machine is shared)")
    parser.add_argument("--sparse-active-limit", type=int, default=None,
                        help="ours: active variables before a sparse fold (default: the engine's, 384 at 50,000 "
                             "variables): fewer, costlier folds against dearer steps")
    parser.add_argument("--fold-ahead", type=int, default=None, metavar="STEP",
                        help="instead of the table: at the first sparse fold after STEP of the first workload, what "
                             "a fold prepared ahead on a second core would face (see fold_ahead)")
    parser.add_argument("--fold-ahead-steps", type=int, default=400, help="steps after that fold, unfolded")
    parser.add_argument("--fold-update", type=int, default=None, metavar="STEP",
                        help="instead of the table: from the first sparse fold after STEP of the first workload, "
                             "the next folds as a factor updated in a kept order would make them (see fold_update)")
    parser.add_argument("--fold-update-folds", type=int, default=5, help="folds measured after the base")
    args = parser.parse_args(argv)
    if "MALLOC_MMAP_THRESHOLD_" not in os.environ:
        # glibc raises its mmap threshold as big blocks are freed, after which large
        # arrays come from a heap a previous peer left resident and are not seen in
        # the resident set; a fixed threshold keeps each peer's large blocks visible.
        # 4 MiB, and the heap trimmed only past 8 MiB: a fixed threshold leaves the trim
        # threshold at 128 KiB, and every temporary of a few hundred KB (W1's covariance)
        # then grew and trimmed the heap, page faults and all (W1: 0.22 s of CPU became
        # 0.39 s with both at 128 KiB). What a peer reuses of an earlier one's heap is
        # at most those 8 MiB.
        os.environ["MALLOC_MMAP_THRESHOLD_"] = str(4 << 20)
        os.environ.setdefault("MALLOC_TRIM_THRESHOLD_", str(8 << 20))
        os.execv(sys.executable, [sys.executable, __file__, *(argv if argv is not None else sys.argv[1:])])
    threadpool_limits(1, "blas")  # as the service runs the engine (see slam_service/cli.py)
    peers = args.peers.split(",")
    if "iSAM2" in peers:
        try:
            import gtsam  # noqa: F401
        except ImportError:
            print("gtsam is not installed (pip install -e '.[bench]'): iSAM2 left out", file=sys.stderr)
            peers.remove("iSAM2")
    if args.fold_ahead is not None:
        print("\n".join(fold_ahead(WORKLOADS[args.workloads.split(",")[0]](), args.fold_ahead, args.fold_ahead_steps)))
        return 0
    if args.fold_update is not None:
        w = WORKLOADS[args.workloads.split(",")[0]]()
        print("\n".join(fold_update(w, args.fold_update, args.fold_update_folds)))
        return 0
    results = []
    for name in args.workloads.split(","):
        w = WORKLOADS[name]()
        for peer in peers if name not in BIG else [p for p in args.big_peers.split(",") if p in peers]:
            budget = args.big_budget if name in BIG else args.budget if peer != "notebook" else min(args.budget, 30.0)
            tuning = {} if args.sparse_active_limit is None else {"sparse_active_limit": args.sparse_active_limit}
            results.append(run(peer, w, budget, args.memory_limit, **tuning))
            r = results[-1]
            print(f"  {name:8s} {peer:8s} {r.steps}/{r.of} steps in {r.total:.2f} s", file=sys.stderr)
    print(table(results))
    print()
    print("\n".join(targets(results)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
