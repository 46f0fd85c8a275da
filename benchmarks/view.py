"""The map page at 20,000 poses, in Debian's chromium, against a real slam-service.

    python3 benchmarks/view.py                  # 20,000 poses, 50 landmarks
    python3 benchmarks/view.py --poses 2000

Posts one simulated run (clients.robot.make_data) through /data, opens the map
and prints: the time to the first full drawing, what one refresh costs (the
service's answer, as curl would time it, and the page's fetch and draw), how
long the page takes to follow a new step, the longest main-thread task while
it follows, and the robot's step latency with and without the page watching.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

import httpx

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from clients.robot import make_data  # noqa: E402
from slam_service.testing import SlamService  # noqa: E402
from tests.browser import chromium  # noqa: E402

# Long tasks (over 50 ms of main thread) as the browser reports them, collected from the start.
LONG_TASKS = """
window.longTasks = [];
new PerformanceObserver((list) => window.longTasks.push(...list.getEntries().map((e) => [e.startTime, e.duration])))
  .observe({ type: "longtask", buffered: true });
"""


def timed(action) -> float:
    start = time.perf_counter()
    action()
    return (time.perf_counter() - start) * 1000


def step_latencies(http: httpx.Client, sid: str, steps: list, first_seq: int) -> list[float]:
    return [
        timed(lambda: http.post(f"/sessions/{sid}/steps", json={"seq": seq, "measurements": m, "motion": d}))
        for seq, (m, d) in enumerate(steps, start=first_seq)
    ]


def summary(times: list[float]) -> str:
    ordered = sorted(times)
    return f"p50 {statistics.median(ordered):7.1f} ms   p99 {ordered[int(0.99 * (len(ordered) - 1))]:7.1f} ms"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--poses", type=int, default=20_000)
    parser.add_argument("--landmarks", type=int, default=50)
    parser.add_argument("--follow", type=int, default=20, help="single steps posted while the page follows")
    args = parser.parse_args()

    extra = 2 * args.follow + 200
    world = make_data(N=args.poses + extra, num_landmarks=args.landmarks, measurement_range=30.0, seed=7)
    base, more = world.data[: args.poses - 1], world.data[args.poses - 1 :]
    with tempfile.TemporaryDirectory() as tmp:
        svc = SlamService(Path(tmp) / "view.db")
        try:
            with httpx.Client(base_url=svc.url, timeout=300.0) as http:
                sid = http.post("/sessions", json={"world_size": 100.0, "name": f"{args.poses} poses"}).json()["id"]
                print(f"/data with {len(base)} steps: {timed(lambda: http.post(f'/sessions/{sid}/data', json=base)):.0f} ms")
                estimate = f"/sessions/{sid}/estimate?covariance=true"
                serve = [timed(lambda: http.get(estimate)) for _ in range(5)]
                size = len(http.get(estimate).content)
                print(f"GET estimate?covariance=true: {size / 1e6:.2f} MB, {summary(serve)}")
                alone = step_latencies(http, sid, more[:100], args.poses - 1)
                seq = args.poses - 1 + 100

                with chromium(Path(tmp) / "profile", timeout_ms=120_000) as browser:
                    page = browser.new_page()
                    page.add_init_script(LONG_TASKS)
                    poses = args.poses + 100
                    first = timed(lambda: (page.goto(f"{svc.url}/sessions/{sid}/view"),
                                           page.wait_for_selector(f'#trajectory[data-poses="{poses}"]')))
                    print(f"page opened to {poses} poses drawn: {first:.0f} ms")
                    print(f"the page's own refresh: {page.text_content('#stats dd:last-of-type')}")
                    follow = []
                    for m, d in more[100 : 100 + args.follow]:
                        http.post(f"/sessions/{sid}/steps", json={"seq": seq, "measurements": m, "motion": d})
                        seq, poses = seq + 1, poses + 1
                        follow.append(timed(lambda: page.wait_for_selector(f'#trajectory[data-poses="{poses}"]')))
                    print(f"a step posted -> drawn:   {summary(follow)}   (polls every >= 500 ms)")
                    watched = step_latencies(http, sid, more[100 + args.follow :][:100], seq)
                    print(f"the page's own refresh: {page.text_content('#stats dd:last-of-type')}")
                    tasks = page.evaluate("window.longTasks")
                    listed = ", ".join(f"{duration:.0f} ms at {start / 1000:.1f} s" for start, duration in tasks)
                    print(f"main-thread tasks over 50 ms: {len(tasks)} ({listed or 'none'})")
                    page.screenshot(path="/tmp/view-20k.png")
                print(f"robot's POST /steps, no page:       {summary(alone)}")
                print(f"robot's POST /steps, page watching: {summary(watched)}")
        finally:
            svc.kill()


if __name__ == "__main__":
    main()
