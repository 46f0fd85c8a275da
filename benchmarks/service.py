"""What the service adds to the engine, through real uvicorn processes on loopback.

    python3 benchmarks/service.py              # Victoria Park, every step; restart with 100 x 2,000
    python3 benchmarks/service.py --steps 2000 --sessions 20 --w4-steps 0 --long-session 0
    python3 benchmarks/service.py --steps 2000 --w4-steps 5000 --sessions 5 --per-session 200 --long-session 0

Servers run side by side, posted to in turn, step by step, with one keep-alive
client each: slam-service on SQLite (default sync, and SLAM_SYNC=full), on a
PostgreSQL of its own (a throwaway cluster on loopback: fsync on, as a
database that keeps what it acknowledges), and a trivial FastAPI endpoint
(benchmarks/trivial.py) that takes the same step bodies and answers with
bodies of the same size, served the same way. Times are per POST as the client
sees them. Then W4 (40,000 steps, 10,000 landmarks: benchmarks/engine.py's) with
``?landmarks=sighted`` beside the trivial endpoint. Then a small map (20 landmarks
in a 100 m world), where a POST is cheap and the stream's own cost per message
shows, POSTed and then streamed with ``?landmarks=sighted`` to one service (not
W1: its 200 landmarks make the engine's step most of either's time). Then the
profile (benchmarks/profiled.py): where a POSTed step's time goes, phase by
phase, on SQLite and on PostgreSQL beside the trivial endpoint, for this code
and for an earlier commit's (``--profile-before``), so that one run shows both;
and this code on a PostgreSQL with fsync off, only to show how much of
PostgreSQL's store is its commit's flush. Then the restart: a database
with N sessions of M steps each, the service killed with SIGKILL and started
again, timed from the start of the process to the first answer; and one session
of 100,000 steps, whose rebuild loads a snapshot and replays its tail. Last,
issue 24's rows for the service, each with its target, met or not.
"""

from __future__ import annotations

import argparse
import json
import random
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import httpx
from websockets.sync.client import connect

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from clients import recording  # noqa: E402
from slam_service.testing import ServerProcess, SlamService  # noqa: E402
from slam_service.testing_pg import PostgresCluster  # noqa: E402

VICTORIA_PARK = ROOT / "data" / "victoria_park_linear.jsonl"
TARGET_P50, TARGET_P99, TARGET_RESTART = 1.25, 2.0, 5.0
TARGET_POSTGRES, TARGET_W4, TARGET_REBUILD, TARGET_STREAM = 1.5, 1.5, 1.0, 5.0
BEFORE = "095236c"  # the commit before issue 24's work on the service's own cost
SIGHTED = "?landmarks=sighted"
TRIVIAL, SQLITE, FULL, POSTGRES = ("trivial FastAPI endpoint", "slam-service", "slam-service SLAM_SYNC=full",
                                   "slam-service on PostgreSQL")
# Profiled only, to show what of PostgreSQL's store is its commit's flush: a server with fsync off, which keeps
# nothing through a power cut (the service is never benchmarked against it, nor meant to run on one).
UNFLUSHED = "PostgreSQL, fsync off (the flush left out)"


def percentile(times: list[float], q: float) -> float:
    ordered = sorted(times)
    return ordered[min(len(ordered) - 1, int(q * len(ordered)))]


def trivial() -> ServerProcess:
    return ServerProcess([sys.executable, str(ROOT / "benchmarks" / "trivial.py")])


def drive(
    steps: list[dict[str, Any]], settings: dict[str, Any], servers: dict[str, ServerProcess], query: str = ""
) -> dict[str, tuple[list[float], int]]:
    """Post every step to each server in turn; per server the times and bytes answered."""
    clients = {name: httpx.Client(base_url=s.url, timeout=60.0) for name, s in servers.items()}
    try:
        paths = {}
        for name in servers:
            if name != TRIVIAL:
                sid = clients[name].post("/sessions", json=settings).json()["id"]
                paths[name] = f"/sessions/{sid}/steps{query}"
        results: dict[str, tuple[list[float], int]] = {name: ([], 0) for name in servers}
        landmarks = 0  # as many as the service's last answer had
        order = list(servers)
        for seq, step in enumerate(steps):
            body = {"seq": seq, **step}
            order = order[1:] + order[:1]  # rotate, so that no server is always first
            for name in order:
                path = paths.get(name, f"/steps?landmarks={landmarks}")
                start = time.perf_counter()
                answer = clients[name].post(path, json=body)
                elapsed = time.perf_counter() - start
                if answer.status_code != 200:
                    raise RuntimeError(f"{name} answered {answer.status_code} at step {seq}: {answer.text}")
                times, size = results[name]
                times.append(elapsed)
                results[name] = (times, size + len(answer.content))
                if name == SQLITE:
                    landmarks = len(answer.json()["landmarks"])
        return results
    finally:
        for client in clients.values():
            client.close()


STEP_ROUTE = "/sessions/{session_id}/steps"
PHASE_NAMES = {
    "outside": "HTTP outside the app (uvicorn, sockets, the client)",
    "app": "the app's own (middleware, routing, answer sent)",
    "body": "body read (JSON parsed too, where FastAPI parses it)",
    "validation": "validation and dependencies (the step route's own: JSON parsed and validated at once)",
    "pool": "hop to the thread pool and back",
    "sessions": "sessions (lock, parse, checks, journal)",
    "store": "store",
    "engine": "engine",
    "serialization": "serialization (the answer's JSON)",
}


def profile(
    steps: list[dict[str, Any]], settings: dict[str, Any], services: dict[str, tuple[str | Path, Path | None]],
    folder: Path, query: str = "",
) -> dict[str, dict[str, list[float]]]:
    """Seconds per phase of each POSTed step (benchmarks/profiled.py), the client's round trip less the
    app's time as "outside": of the trivial endpoint and of each of ``services`` (its database, and the
    checkout whose service it runs: None, this one), all posted to in turn, step by step, so that a
    load that comes and goes weighs on each alike."""
    script = [sys.executable, str(ROOT / "benchmarks" / "profiled.py")]
    outs = {name: folder / f"phases-{i}.json" for i, name in enumerate([TRIVIAL, *services])}
    servers = {TRIVIAL: ServerProcess([*script, "--out", str(outs[TRIVIAL]), "--trivial"])}
    try:
        for name, (db, code) in services.items():
            env = {} if code is None else {"SLAM_PROFILED_CODE": str(code), "PYTHONPATH": str(code)}
            argv = [*script, "--out", str(outs[name]), "--host", "127.0.0.1", "--db", str(db)]
            servers[name] = ServerProcess(argv, env=env)
        results = drive(steps, settings, servers, query)
    finally:
        for server in servers.values():
            server.stop()
    profiles = {}
    for name, (times, _) in results.items():
        route = "/steps" if name == TRIVIAL else STEP_ROUTE
        records = [r for r in json.loads(outs[name].read_text()) if r["route"] == route]
        assert len(records) == len(times), (name, len(records), len(times))
        phases: dict[str, list[float]] = {phase: [] for phase in PHASE_NAMES}
        for record, took in zip(records, times, strict=True):
            phases["outside"].append(took - sum(v for k, v in record.items() if k in PHASE_NAMES))
            for phase in list(PHASE_NAMES)[1:]:
                phases[phase].append(record.get(phase, 0.0))
        profiles[name] = phases
    return profiles


def print_profile(title: str, profiles: dict[str, dict[str, list[float]]]) -> None:
    """One row a phase, a column a server: the phase's median and (mean) in µs; last, the whole step's."""
    print(title)
    print(f"| phase, p50 (mean) µs | {' | '.join(profiles)} |")
    print("|---|" + "---|" * len(profiles))
    for phase, label in PHASE_NAMES.items():
        cells = [f"{statistics.median(p[phase]) * 1e6:.0f} ({statistics.fmean(p[phase]) * 1e6:.0f})"
                 for p in profiles.values()]
        print(f"| {label} | {' | '.join(cells)} |")
    cells = []
    for phases in profiles.values():
        steps = [sum(r) for r in zip(*phases.values(), strict=True)]
        cells.append(f"{statistics.median(steps) * 1e6:.0f} ({statistics.fmean(steps) * 1e6:.0f})")
    print(f"| the step, as the client sees it | {' | '.join(cells)} |")


def checkout(rev: str, folder: Path) -> Path:
    """The files of commit ``rev`` of this repository, in ``folder``."""
    archive = subprocess.run(["git", "-C", str(ROOT), "archive", rev], check=True, capture_output=True).stdout
    folder.mkdir(parents=True)
    subprocess.run(["tar", "-x", "-C", str(folder)], input=archive, check=True)
    return folder


def streamed(
    svc: SlamService, settings: dict[str, Any], steps: list[dict[str, Any]], window: int, query: str = ""
) -> list[float]:
    """Seconds from each step's send to its answer, over one WebSocket with ``window`` steps in flight."""
    sid = httpx.post(f"{svc.url}/sessions", json=settings).json()["id"]
    sent: list[float] = []
    took: list[float] = []
    with connect(f"{svc.url.replace('http', 'ws', 1)}/sessions/{sid}/stream{query}") as ws:
        for seq, step in enumerate(steps):
            while seq - len(took) >= window:
                ws.recv()
                took.append(time.perf_counter() - sent[len(took)])
            sent.append(time.perf_counter())
            ws.send(json.dumps({"seq": seq, **step}))
        while len(took) < len(steps):
            ws.recv()
            took.append(time.perf_counter() - sent[len(took)])
    return took


def small_map(folder: Path, steps: int) -> tuple[float, float]:
    """Steps/s on a small map (20 landmarks in a 100 m world) with ``?landmarks=sighted``, where a POST is
    cheapest and the stream's own cost per message shows: POSTed one at a time, then streamed with 32 in
    flight, to one service. Not W1: its 200 landmarks make the engine's step (about 1.3 ms) the most of
    either way's cost."""
    from benchmarks.engine import simulated

    work = simulated("small", steps, 20, 100.0)
    data = [{"measurements": m, "motion": d} for m, d in work.data[:steps]]
    settings = {"world_size": work.world_size, "motion_noise": 2.0, "measurement_noise": 2.0}
    svc = SlamService(folder / "small.db")
    try:
        posted, _ = drive(data, settings, {SQLITE: svc}, SIGHTED)[SQLITE]
        began = time.perf_counter()
        streamed(svc, settings, data, 32, SIGHTED)
        return len(data) / sum(posted), len(data) / (time.perf_counter() - began)
    finally:
        svc.kill()


def rebuild(steps: int, folder: Path) -> tuple[float, float]:
    """Seconds to the first answer of one session of ``steps`` steps after kill -9: with its snapshot, without."""
    data = [[[[k % 50, 3.0, -2.0]], [1.0 if k % 200 < 100 else -1.0, 0.5 if k % 400 < 200 else -0.5]]
            for k in range(steps)]
    seconds = []
    for every in (1000, steps + 1):  # the default interval; one that never comes: a replay of every step
        svc = SlamService(folder / f"long-{every}.db", env={"SLAM_SNAPSHOT_EVERY": str(every)})
        with httpx.Client(base_url=svc.url, timeout=600.0) as http:
            sid = http.post("/sessions", json={"world_size": 1000.0}).json()["id"]
            for start in range(0, steps, 10_000):
                assert http.post(f"/sessions/{sid}/data?landmarks=none", json=data[start:start + 10_000]).is_success
            expected = http.get(f"/sessions/{sid}/estimate").json()
        svc.kill()
        svc.start()
        with httpx.Client(base_url=svc.url, timeout=600.0) as http:
            began = time.perf_counter()
            first = http.get(f"/sessions/{sid}").json()
            seconds.append(time.perf_counter() - began)
            assert first["counts"]["steps"] == steps and http.get(f"/sessions/{sid}/estimate").json() == expected
        svc.kill()
    return seconds[0], seconds[1]


def restart(
    steps: list[dict[str, Any]], settings: dict[str, Any], sessions: int, per_session: int, folder: Path
) -> dict[str, Any]:
    """Seconds from starting the process to the first answers, with a database of sessions."""
    svc = SlamService(folder / "restart.db")
    chunk = [[s["measurements"], s["motion"]] for s in steps[:per_session]]
    with httpx.Client(base_url=svc.url, timeout=600.0) as http:
        ids = []
        for _ in range(sessions):
            sid = http.post("/sessions", json=settings).json()["id"]
            assert http.post(f"/sessions/{sid}/data", json=chunk).status_code == 200
            ids.append(sid)
        expected = http.get(f"/sessions/{ids[-1]}/estimate").json()
    svc.kill()
    start = time.perf_counter()
    svc.start()
    healthy = time.perf_counter() - start
    with httpx.Client(base_url=svc.url, timeout=600.0) as http:
        first = http.get(f"/sessions/{ids[-1]}/estimate").json()
        estimate_at = time.perf_counter() - start
        step = {"seq": per_session, **steps[per_session]}
        assert http.post(f"/sessions/{random.choice(ids[:-1])}/steps", json=step).status_code == 200
        step_at = time.perf_counter() - start
    svc.kill()
    if first != expected:
        raise RuntimeError("the estimate after the restart differs from the one before")
    return {"healthy": healthy, "estimate": estimate_at, "step": step_at}


def ms(seconds: float) -> str:
    return f"{seconds * 1e3:8.3f}"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", type=Path, default=VICTORIA_PARK)
    p.add_argument("--steps", type=int, default=None, help="only the first N steps (default: all)")
    p.add_argument("--sessions", type=int, default=100, help="sessions in the restart test")
    p.add_argument("--per-session", type=int, default=2000, help="steps per session in the restart test")
    p.add_argument("--w4-steps", type=int, default=40_000, help="steps of W4 with landmarks=sighted (0: none)")
    p.add_argument("--small-steps", type=int, default=2000, help="steps of the small map (0: none)")
    p.add_argument("--long-session", type=int, default=100_000, help="steps of the session rebuilt (0: none)")
    p.add_argument("--profile-steps", type=int, default=2000, help="steps of the profile, where a step's time goes "
                   "(0: none)")
    p.add_argument("--profile-before", default=BEFORE, help="the commit whose service is profiled too, as the "
                   "code before (empty: none)")
    args = p.parse_args()

    run = recording.load(args.data)
    steps = run.steps[: args.steps]
    with (tempfile.TemporaryDirectory(prefix="slam-bench-") as tmp, PostgresCluster(fsync=True) as postgres,
          PostgresCluster(fsync=False) as unflushed):
        folder = Path(tmp)
        servers = {
            TRIVIAL: trivial(),
            SQLITE: SlamService(folder / "normal.db"),
            FULL: SlamService(folder / "full.db", env={"SLAM_SYNC": "full"}),
            POSTGRES: SlamService(postgres.create_database()),
        }
        try:
            results = drive(steps, run.settings, servers)
            began = time.perf_counter()
            streamed(servers[SQLITE], run.settings, steps, 32)  # type: ignore[arg-type]
            window_s = time.perf_counter() - began
            one_by_one = streamed(servers[SQLITE], run.settings, steps, 1)  # type: ignore[arg-type]
            began = time.perf_counter()
            streamed(servers[FULL], run.settings, steps, 32)  # type: ignore[arg-type]
            full_window_s = time.perf_counter() - began
        finally:
            for server in servers.values():
                server.kill()
        w4 = None
        if args.w4_steps:
            from benchmarks.engine import WORKLOADS

            work = WORKLOADS["W4"]()
            w4_steps = [{"measurements": m, "motion": d} for m, d in work.data[: args.w4_steps]]
            pair = {TRIVIAL: trivial(), SQLITE: SlamService(folder / "w4.db")}  # the default limits: W4 fits them
            try:
                w4 = drive(w4_steps, {"world_size": work.world_size, "motion_noise": 2.0, "measurement_noise": 2.0},
                           pair, SIGHTED)
            finally:
                for server in pair.values():
                    server.kill()
        small = small_map(folder, args.small_steps) if args.small_steps else None
        phases = None
        if args.profile_steps:
            services: dict[str, tuple[str | Path, Path | None]] = {}
            before = checkout(args.profile_before, folder / "before") if args.profile_before else None
            sqlite_db = lambda: folder / f"profile-{len(services)}.db"  # noqa: E731
            for name, db_of, code in ((SQLITE, sqlite_db, None), (POSTGRES, postgres.create_database, None),
                                      (UNFLUSHED, unflushed.create_database, None),
                                      (f"{SQLITE}, before", sqlite_db, before),
                                      (f"{POSTGRES}, before", postgres.create_database, before)):
                if "before" not in name or before is not None:
                    services[name] = (db_of(), code)
            out = folder / "profile"
            out.mkdir()
            phases = profile(steps[: args.profile_steps], run.settings, services, out)
        timing = restart(run.steps, run.settings, args.sessions, args.per_session, folder)
        rebuilt = rebuild(args.long_session, folder) if args.long_session else None

    print(f"{args.data.name}: {len(steps)} steps, one POST each, loopback, keep-alive httpx client")
    print(f"{'server':<30} {'p50 ms':>8} {'p99 ms':>8} {'mean ms':>8} {'bytes/answer':>13}")
    for name, (times, size) in results.items():
        print(
            f"{name:<30} {ms(statistics.median(times))} {ms(percentile(times, 0.99))} "
            f"{ms(statistics.fmean(times))} {size / len(times):13.0f}"
        )
    base, _ = results[TRIVIAL]
    for name in (SQLITE, FULL, POSTGRES):
        times, _ = results[name]
        p50 = statistics.median(times) / statistics.median(base)
        p99 = percentile(times, 0.99) / percentile(base, 0.99)
        print(
            f"{name + ' / trivial':<44} p50 {p50:5.2f}x (target <= {TARGET_P50}x)  "
            f"p99 {p99:5.2f}x (target <= {TARGET_P99}x)"
        )
    normal, _ = results[SQLITE]
    full, _ = results[FULL]
    pg, _ = results[POSTGRES]
    for name, other in ((SQLITE, normal), (FULL, full)):
        print(f"{POSTGRES + ' / ' + name:<58} p50 {statistics.median(pg) / statistics.median(other):5.2f}x "
              f"(target <= {TARGET_POSTGRES}x)")
    print(
        f"cost of SLAM_SYNC=full: p50 +{ms(statistics.median(full) - statistics.median(normal)).strip()} ms, "
        f"p99 +{ms(percentile(full, 0.99) - percentile(normal, 0.99)).strip()} ms"
    )
    posted_rate = len(normal) / sum(normal)
    full_rate = len(full) / sum(full)
    print(f"WebSocket, 32 in flight: {len(steps) / window_s:.0f} steps/s against {posted_rate:.0f} POSTed one at a "
          f"time: {len(steps) / window_s / posted_rate:.1f}x (target >= 5x)")
    print(f"WebSocket, one at a time: p50 round trip {ms(statistics.median(one_by_one)).strip()} ms, "
          f"{statistics.median(one_by_one) / statistics.median(base):.2f}x the trivial endpoint's (target <= 0.5x)")
    print(f"SLAM_SYNC=full, WebSocket 32 in flight: {len(steps) / full_window_s:.0f} steps/s against {full_rate:.0f} "
          f"POSTed: {len(steps) / full_window_s / full_rate:.1f}x (target >= 3x)")
    if small is not None:
        print(f"a small map (20 landmarks), {args.small_steps} steps, ?landmarks=sighted: WebSocket 32 in flight "
              f"{small[1]:.0f} steps/s against {small[0]:.0f} POSTed: {small[1] / small[0]:.1f}x (target >= 5x)")
    if w4 is not None:
        (trivial_times, _), (ours, size) = w4[TRIVIAL], w4[SQLITE]
        print(f"W4, {len(ours)} steps, ?landmarks=sighted: p50 {ms(statistics.median(ours)).strip()} ms, "
              f"p99 {ms(percentile(ours, 0.99)).strip()} ms, {size / len(ours):.0f} bytes/answer; trivial p50 "
              f"{ms(statistics.median(trivial_times)).strip()} ms: "
              f"{statistics.median(ours) / statistics.median(trivial_times):.2f}x (target <= {TARGET_W4}x)")
    if phases is not None:
        earlier = f", and of commit {args.profile_before} (before)" if args.profile_before else ""
        print_profile(f"where a POSTed step's time goes: {args.profile_steps} steps of {args.data.name} to each "
                      f"server in turn, this code's service{earlier}; wall clock per phase:", phases)
    rows = [
        ("HTTP step p50 / the trivial endpoint's", statistics.median(normal) / statistics.median(base), TARGET_P50),
        ("PostgreSQL p50 / SQLite's", statistics.median(pg) / statistics.median(normal), TARGET_POSTGRES),
        (f"stream 32 in flight / one POST per step, {args.data.name}", -len(steps) / window_s / posted_rate,
         -TARGET_STREAM),
    ]
    if small is not None:
        rows.append(("stream 32 in flight / one POST per step, a small map", -small[1] / small[0], -TARGET_STREAM))
    if w4 is not None:
        rows.append((f"W4 ({len(w4[SQLITE][0])} steps) ?landmarks=sighted p50 / the trivial endpoint's",
                     statistics.median(w4[SQLITE][0]) / statistics.median(w4[TRIVIAL][0]), TARGET_W4))
    print("issue 24, the service's rows:")
    print("| row | measured | target | |")
    print("|---|---|---|---|")
    for name, value, target in rows:  # a negative value and target: at least, not at most
        bound = f">= {-target:g}x" if target < 0 else f"<= {target:g}x"
        print(f"| {name} | {abs(value):.2f}x | {bound} | {'met' if value <= target else 'NOT met'} |")
    if rebuilt is not None:
        print(f"a session of {args.long_session} steps after kill -9: first answer {rebuilt[0]:.2f} s with its "
              f"snapshot (target <= {TARGET_REBUILD} s), {rebuilt[1]:.2f} s replaying every step")
    print(
        f"restart with {args.sessions} sessions x {args.per_session} steps (kill -9, start): healthy after "
        f"{timing['healthy']:.2f} s, first estimate {timing['estimate']:.2f} s, a step to another "
        f"session {timing['step']:.2f} s (target: first answer <= {TARGET_RESTART} s)"
    )


if __name__ == "__main__":
    main()
