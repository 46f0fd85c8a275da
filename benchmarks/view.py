"""The map page at 20,000 poses, in Debian's chromium, against a real slam-service.

    python3 benchmarks/view.py                  # 20,000 poses, 50 landmarks
    python3 benchmarks/view.py --poses 2000
    python3 benchmarks/view.py --se2 data/se2/w10000.jsonl

Posts one simulated run (clients.robot.make_data) through /data, opens the map
and prints: the time to the first full drawing, what one refresh costs (the
service's answer, as curl would time it, and the page's fetch and draw), how
long the page takes to follow a new step, the longest main-thread task while
it follows, what a wheel notch costs until the zoomed map is on screen, and
the robot's step latency with and without the page watching.

``--se2 FILE`` draws an SE(2) recording instead (its odometry composed into
poses, its loop closures as pairs), served by the test's stand-in for the
service's SE(2) estimate until the service serves SE(2) sessions itself; it
prints the first drawing, the page's refresh and the wheel notch, with the
loop closures toggled on (left out while the view moves, so this is the
cost of a notch in a continuous zoom) and off, and the repaint with them
once the view settles.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING, Any

import httpx

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from clients.robot import make_data  # noqa: E402
from slam_service.testing import SlamService  # noqa: E402
from tests.api.stand_in import SID, StandIn  # noqa: E402
from tests.browser import chromium  # noqa: E402

if TYPE_CHECKING:
    from playwright.sync_api import Page

DATA_STEPS = 5_000  # steps a /data request: within SLAM_MAX_DATA_STEPS and the body limit (SLAM_MAX_BODY_BYTES)

# Long tasks (over 50 ms of main thread) as the browser reports them, collected from the start.
LONG_TASKS = """
window.longTasks = [];
new PerformanceObserver((list) => window.longTasks.push(...list.getEntries().map((e) => [e.startTime, e.duration])))
  .observe({ type: "longtask", buffered: true });
"""


# One wheel notch (100 px) over the map's centre, then two frames: the handler's layout (its time is the
# first of each pair) and the browser's painting of the zoomed map (the second: the whole, to the screen);
# notches alternate in and out so that the view stays put.
WHEEL_NOTCHES = """async (notches) => {
  const svg = document.getElementById("map");
  const box = svg.getBoundingClientRect();
  const frame = () => new Promise((done) => requestAnimationFrame(done));
  const times = [];
  for (let i = 0; i < notches; i++) {
    await frame();
    const start = performance.now();
    const [clientX, clientY] = [box.left + box.width / 2, box.top + box.height / 2];
    const deltaY = i % 2 ? 100 : -100;
    svg.dispatchEvent(new WheelEvent("wheel", { deltaY, clientX, clientY, cancelable: true, bubbles: true }));
    const handled = performance.now();
    await frame();
    await frame();
    times.push([handled - start, performance.now() - start]);
  }
  return times;
}"""


# One repaint of the whole map, forced by toggling the "moving" class off as the camera does.
REPAINT = """async () => {
  const svg = document.getElementById("map");
  const frame = () => new Promise((done) => requestAnimationFrame(done));
  svg.classList.add("moving");
  await frame();
  await frame();
  const start = performance.now();
  svg.classList.remove("moving");
  await frame();
  await frame();
  return performance.now() - start;
}"""


def timed(action: Callable[[], object]) -> float:
    start = time.perf_counter()
    action()
    return (time.perf_counter() - start) * 1000


def post_data(http: httpx.Client, sid: str, steps: list[Any]) -> None:
    """The steps through /data, in requests within the service's limit on steps a request (SLAM_MAX_DATA_STEPS)."""
    for start in range(0, len(steps), DATA_STEPS):
        http.post(f"/sessions/{sid}/data", json=steps[start : start + DATA_STEPS]).raise_for_status()


def step_latencies(http: httpx.Client, sid: str, steps: list[Any], first_seq: int) -> list[float]:
    bodies = [{"seq": seq, "measurements": m, "motion": d} for seq, (m, d) in enumerate(steps, start=first_seq)]
    return [timed(partial(http.post, f"/sessions/{sid}/steps", json=body)) for body in bodies]


def wheel_notches(page: Page, notches: int = 40) -> str:
    times = page.evaluate(WHEEL_NOTCHES, notches)
    return f"{summary([total for _, total in times])}   (layout {summary([layout for layout, _ in times])})"


def summary(times: list[float]) -> str:
    ordered = sorted(times)
    return f"p50 {statistics.median(ordered):7.1f} ms   p99 {ordered[int(0.99 * (len(ordered) - 1))]:7.1f} ms"


def composed(path: Path) -> dict[str, Any]:
    """An SE(2) recording's estimate by dead reckoning: pose k+1 = pose k ⊕ motion k; loop closures as [j, k]."""
    lines = path.read_text().splitlines()
    x, y, theta = json.loads(lines[0])["initial_pose"]
    poses, closures = [[x, y, theta]], []
    for k, line in enumerate(lines[1:]):
        step = json.loads(line)
        closures += [[closure[0], k] for closure in step["loop_closures"]]
        dx, dy, dtheta = step["motion"]
        x, y = x + dx * math.cos(theta) - dy * math.sin(theta), y + dx * math.sin(theta) + dy * math.cos(theta)
        theta = math.remainder(theta + dtheta, 2 * math.pi)
        poses.append([x, y, theta])
    identity = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
    return {"steps": len(poses) - 1, "poses": poses, "landmarks": {}, "loop_closures": closures,
            "covariance": {"pose": identity, "landmarks": {}}}


def se2(path: Path) -> None:
    estimate = composed(path)
    poses = len(estimate["poses"])
    closures = len(estimate["loop_closures"])
    print(f"{path.name}: {poses} poses, {closures} loop closures, dead-reckoned, via the stand-in")
    stand_in = StandIn(estimate)
    try:
        with tempfile.TemporaryDirectory() as tmp, chromium(Path(tmp) / "profile", timeout_ms=120_000) as browser:
            page = browser.new_page()
            page.add_init_script(LONG_TASKS)
            first = timed(lambda: (page.goto(f"{stand_in.url}/sessions/{SID}/view"),
                                   page.wait_for_selector(f'#trajectory[data-poses="{poses}"]')))
            print(f"page opened to {poses} poses drawn: {first:.0f} ms")
            print(f"the page's own refresh: {page.text_content('#stats dd:last-of-type')}")
            print(f"a wheel notch -> on screen, loop closures on:  {wheel_notches(page)}")
            page.uncheck("#loops-toggle input")
            print(f"a wheel notch -> on screen, loop closures off: {wheel_notches(page)}")
            page.check("#loops-toggle input")
            page.wait_for_selector("#map:not(.moving)")
            settled = [page.evaluate(REPAINT) for _ in range(10)]
            print(f"the map repainted with its loop closures (as when the view settles): {summary(settled)}")
            page.check("#loops-toggle input")
            page.click("#fit")
            page.wait_for_selector("#map:not(.moving)")
            page.screenshot(path="/tmp/view-se2-w10000.png")
    finally:
        stand_in.stop()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--poses", type=int, default=20_000)
    parser.add_argument("--landmarks", type=int, default=50)
    parser.add_argument("--follow", type=int, default=20, help="single steps posted while the page follows")
    parser.add_argument("--se2", type=Path, metavar="FILE", help="an SE(2) recording (.jsonl) to draw instead")
    args = parser.parse_args()
    if args.se2:
        se2(args.se2)
        return

    extra = 2 * args.follow + 200
    world = make_data(N=args.poses + extra, num_landmarks=args.landmarks, measurement_range=30.0, seed=7)
    base, more = world.data[: args.poses - 1], world.data[args.poses - 1 :]
    with tempfile.TemporaryDirectory() as tmp:
        svc = SlamService(Path(tmp) / "view.db")
        try:
            with httpx.Client(base_url=svc.url, timeout=300.0) as http:
                sid = http.post("/sessions", json={"world_size": 100.0, "name": f"{args.poses} poses"}).json()["id"]
                print(f"/data with {len(base)} steps: {timed(lambda: post_data(http, sid, base)):.0f} ms")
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
                        drawn = f'#trajectory[data-poses="{poses}"]'
                        follow.append(timed(partial(page.wait_for_selector, drawn)))
                    print(f"a step posted -> drawn:   {summary(follow)}   (pushed over /follow; target p50 <= 150 ms)")
                    watched = step_latencies(http, sid, more[100 + args.follow :][:100], seq)
                    print(f"the page's own refresh: {page.text_content('#stats dd:last-of-type')}")
                    tasks = page.evaluate("window.longTasks")
                    listed = ", ".join(f"{duration:.0f} ms at {start / 1000:.1f} s" for start, duration in tasks)
                    print(f"main-thread tasks over 50 ms: {len(tasks)} ({listed or 'none'})")
                    print(f"a wheel notch -> on screen: {wheel_notches(page)}")
                    page.wait_for_selector("#map:not(.moving)")
                    page.screenshot(path="/tmp/view-20k.png")
                print(f"robot's POST /steps, no page:       {summary(alone)}")
                print(f"robot's POST /steps, page watching: {summary(watched)}")
        finally:
            svc.kill()


if __name__ == "__main__":
    main()
