"""What the service adds to the engine, through real uvicorn processes on loopback.

    python3 benchmarks/service.py              # Victoria Park, every step; restart with 100 x 2,000
    python3 benchmarks/service.py --steps 2000 --sessions 20

Three servers run side by side, posted to in turn, step by step, with one
keep-alive client each: slam-service (default sync), slam-service with
SLAM_SYNC=full, and a trivial FastAPI endpoint (benchmarks/trivial.py) that
takes the same step bodies and answers with bodies of the same size, served the
same way. Times are per POST as the client sees them. Then the restart: a
database with N sessions of M steps each, the service killed with SIGKILL and
started again, timed from the start of the process to the first answer.
"""

from __future__ import annotations

import argparse
import random
import statistics
import sys
import tempfile
import time
from pathlib import Path

import httpx

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from clients import recording  # noqa: E402
from slam_service.testing import ServerProcess, SlamService  # noqa: E402

VICTORIA_PARK = ROOT.parent / "shared" / "data" / "victoria_park_linear.jsonl"
TARGET_P50, TARGET_P99, TARGET_RESTART = 1.25, 2.0, 5.0


def percentile(times: list[float], q: float) -> float:
    ordered = sorted(times)
    return ordered[min(len(ordered) - 1, int(q * len(ordered)))]


def drive(steps: list[dict], settings: dict, folder: Path) -> dict[str, tuple[list[float], int]]:
    """Post every step to each server in turn; per server the times and bytes answered."""
    servers = {
        "trivial FastAPI endpoint": ServerProcess([sys.executable, str(ROOT / "benchmarks" / "trivial.py")]),
        "slam-service": SlamService(folder / "normal.db"),
        "slam-service SLAM_SYNC=full": SlamService(folder / "full.db", env={"SLAM_SYNC": "full"}),
    }
    clients = {name: httpx.Client(base_url=s.url, timeout=60.0) for name, s in servers.items()}
    try:
        paths = {}
        for name, server in servers.items():
            if isinstance(server, SlamService):
                paths[name] = f"/sessions/{clients[name].post('/sessions', json=settings).json()['id']}/steps"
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
                if name == "slam-service":
                    landmarks = len(answer.json()["landmarks"])
        return results
    finally:
        for name, server in servers.items():
            clients[name].close()
            server.kill()


def restart(steps: list[dict], settings: dict, sessions: int, per_session: int, folder: Path) -> dict:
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
    args = p.parse_args()

    run = recording.load(args.data)
    steps = run.steps[: args.steps]
    with tempfile.TemporaryDirectory(prefix="slam-bench-") as tmp:
        results = drive(steps, run.settings, Path(tmp))
        timing = restart(run.steps, run.settings, args.sessions, args.per_session, Path(tmp))

    print(f"{args.data.name}: {len(steps)} steps, one POST each, loopback, keep-alive httpx client")
    print(f"{'server':<30} {'p50 ms':>8} {'p99 ms':>8} {'mean ms':>8} {'bytes/answer':>13}")
    for name, (times, size) in results.items():
        print(
            f"{name:<30} {ms(statistics.median(times))} {ms(percentile(times, 0.99))} "
            f"{ms(statistics.fmean(times))} {size / len(times):13.0f}"
        )
    base, _ = results["trivial FastAPI endpoint"]
    for name in ("slam-service", "slam-service SLAM_SYNC=full"):
        times, _ = results[name]
        p50 = statistics.median(times) / statistics.median(base)
        p99 = percentile(times, 0.99) / percentile(base, 0.99)
        print(
            f"{name + ' / trivial':<44} p50 {p50:5.2f}x (target <= {TARGET_P50}x)  "
            f"p99 {p99:5.2f}x (target <= {TARGET_P99}x)"
        )
    normal, _ = results["slam-service"]
    full, _ = results["slam-service SLAM_SYNC=full"]
    print(
        f"cost of SLAM_SYNC=full: p50 +{ms(statistics.median(full) - statistics.median(normal)).strip()} ms, "
        f"p99 +{ms(percentile(full, 0.99) - percentile(normal, 0.99)).strip()} ms"
    )
    print(
        f"restart with {args.sessions} sessions x {args.per_session} steps (kill -9, start): healthy after "
        f"{timing['healthy']:.2f} s, first estimate {timing['estimate']:.2f} s, a step to another "
        f"session {timing['step']:.2f} s (target: first answer <= {TARGET_RESTART} s)"
    )


if __name__ == "__main__":
    main()
