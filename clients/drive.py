"""``slam-drive``: drive a running slam-service with the notebook's robot, or a recording.

Creates a session, posts every step with its ``seq`` (retrying the same ``seq``
across a restart of the service), then prints how well the world was
reconstructed. Exit status 0 only when every step was acknowledged, 1 when the
service failed us, 2 for what no retry can fix, found before the first step is
sent where it can be: bad arguments, an unreadable recording, an output file
that cannot be written, a URL that cannot work.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TextIO

from . import plot, recording
from .progress import Progress
from .recording import StepBody
from .report import Point, Result, summary
from .robot import make_data
from .service import BadURL, ServiceClient, ServiceError

PROGRESS_MIN_STEPS = 50  # shorter runs finish before a bar would tell anything


@dataclass(frozen=True)
class Plan:
    """What to send, and the truth to compare with (None for a recording)."""

    name: str
    settings: dict[str, Any]  # the body of POST /sessions
    steps: list[StepBody]
    true_poses: list[Point] | None = None
    true_landmarks: dict[str, Point] | None = None
    world_size: float | None = None  # the square to draw; None: the data's extent


def positive(text: str) -> float:
    value = float(text)
    if not value > 0.0:  # also refuses NaN
        raise argparse.ArgumentTypeError(f"must be positive, got {text}")
    return value


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="slam-drive",
        description="Drive a running slam-service with the notebook's simulated robot "
        "(defaults: the notebook's world), or replay a recorded run.",
    )
    p.add_argument("--url", default=os.environ.get("SLAM_URL", "http://127.0.0.1:8000"),
                   help="the service (env SLAM_URL) (%(default)s)")
    p.add_argument("--api-key", metavar="KEY", default=os.environ.get("SLAM_API_KEY"),
                   help="sent as 'Authorization: Bearer KEY' (env SLAM_API_KEY)")
    p.add_argument("--steps", type=int, default=19, help="steps to post; poses = steps + 1 (%(default)s)")
    p.add_argument("--landmarks", type=int, default=5, help="landmarks in the world (%(default)s)")
    p.add_argument("--world-size", type=positive, default=100.0, help="side of the square world (%(default)s)")
    p.add_argument("--range", type=positive, default=50.0, help="measurement range (a square window) (%(default)s)")
    p.add_argument("--motion-noise", type=positive, default=2.0, help="uniform in [-noise, noise) per axis (%(default)s)")
    p.add_argument("--measurement-noise", type=positive, default=2.0, help="uniform in [-noise, noise) per axis (%(default)s)")
    p.add_argument("--distance", type=float, default=20.0, help="length of each commanded move (%(default)s)")
    p.add_argument("--seed", type=int, default=0, help="the simulated world's random seed (%(default)s)")
    p.add_argument("--replay", metavar="FILE",
                   help="send a recorded run instead: the notebook's data list as JSON (settings "
                   "from the flags above), or JSON lines whose header gives the settings")
    p.add_argument("--report", metavar="FILE", help="write the result as JSON")
    p.add_argument("--plot", metavar="FILE.png", help="draw the world (needs matplotlib)")
    p.add_argument("--timeout", type=positive, default=10.0, metavar="SECONDS", help="per request (%(default)s)")
    p.add_argument("--retry-for", type=positive, default=60.0, metavar="SECONDS",
                   help="how long to keep retrying one request (through a restart of the service) (%(default)s)")
    p.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None,
                   help="progress bar on stderr (default: on a terminal, for long runs, unless --quiet)")
    p.add_argument("--quiet", action="store_true",
                   help="print only the summary (counts, final pose, errors), not every pose and landmark")
    return p


def check_writable(path: str, flag: str) -> None:
    """OSError now, before the run, if ``path`` cannot be written at its end.

    Opening for append is the one test that agrees with the later write (missing
    or unwritable directory, a directory in the file's place, a read-only file
    system, whoever runs it); a file this made is removed again."""
    target = Path(path)
    existed = target.exists()
    try:
        with target.open("a"):
            pass
    except OSError as exc:
        raise OSError(f"{flag} {path}: cannot write there ({exc.strerror})") from None
    if not existed:
        target.unlink()


def simulated(args: argparse.Namespace) -> Plan:
    if args.steps < 0 or args.landmarks < 0:
        raise ValueError("--steps and --landmarks must not be negative")
    world = make_data(args.steps + 1, args.landmarks, args.world_size, args.range,
                      args.motion_noise, args.measurement_noise, args.distance, seed=args.seed)
    return Plan(
        name=f"slam-drive seed {args.seed}",
        settings={"world_size": args.world_size, "motion_noise": args.motion_noise,
                  "measurement_noise": args.measurement_noise, "noise_model": "seed"},
        steps=recording.steps_from_data(world.data),
        true_poses=[(float(x), float(y)) for x, y in world.poses],
        true_landmarks={str(i): (float(x), float(y)) for i, (x, y) in enumerate(world.landmarks)},
        world_size=args.world_size,
    )


def replayed(args: argparse.Namespace) -> Plan:
    rec = recording.load(args.replay)
    if rec.settings:  # JSON lines: the header's settings
        settings = {"world_size": args.world_size, **rec.settings}
        return Plan(rec.name or args.replay, settings, rec.steps)
    settings = {"world_size": args.world_size, "motion_noise": args.motion_noise,
                "measurement_noise": args.measurement_noise, "noise_model": "seed"}
    return Plan(rec.name or args.replay, settings, rec.steps, world_size=args.world_size)


def drive(client: ServiceClient, plan: Plan, bar: Progress | None) -> Result:
    """Create the session, post every step in order, fetch the final estimate."""
    session = client.create_session(name=plan.name, **plan.settings)
    session_id = str(session["id"])
    try:
        for seq, step in enumerate(plan.steps):
            client.post_step(session_id, seq, step)
            if bar is not None:
                bar.advance(f"({client.retries} retried)" if client.retries else "")
    except ServiceError as exc:
        exc.add_note(f"session {session_id}: {seq} of {len(plan.steps)} steps acknowledged")
        raise
    finally:
        if bar is not None:
            bar.finish()
    estimate = client.estimate(session_id)
    return Result(session_id, estimate.poses, estimate.landmarks, plan.true_poses, plan.true_landmarks)


def run(argv: Sequence[str] | None = None, *, out: TextIO = sys.stdout, err: TextIO = sys.stderr) -> int:
    args = parser().parse_args(argv)
    try:
        if args.plot:
            plot.require(args.plot)
            check_writable(args.plot, "--plot")
        if args.report:
            check_writable(args.report, "--report")
        plan = replayed(args) if args.replay else simulated(args)
        client = ServiceClient(args.url, api_key=args.api_key, timeout=args.timeout, retry_for=args.retry_for)
    except (OSError, ValueError, plot.PlotUnavailable, BadURL) as exc:
        print(f"slam-drive: {exc}", file=err)
        return 2
    show = args.progress if args.progress is not None else (
        not args.quiet and err.isatty() and len(plan.steps) >= PROGRESS_MIN_STEPS)
    bar = Progress(len(plan.steps), err) if show else None
    started = time.monotonic()
    try:
        with client:
            result = drive(client, plan, bar)
            retried = client.retries
    except BadURL as exc:  # the host name does not resolve: found by the first request
        print(f"slam-drive: {exc}", file=err)
        return 2
    except ServiceError as exc:
        print(f"slam-drive: {exc}", file=err)
        for note in getattr(exc, "__notes__", []):
            print(f"slam-drive: {note}", file=err)
        return 1
    except KeyboardInterrupt:  # Ctrl-C: a line, not a traceback; the session stays as it is
        print("slam-drive: interrupted", file=err)
        return 130
    elapsed = time.monotonic() - started
    per_step = f" ({elapsed / len(plan.steps) * 1000:.1f} ms a step)" if plan.steps else ""
    print(f"slam-drive: {len(plan.steps)} steps acknowledged in {elapsed:.2f} s{per_step}"
          f"{f', {retried} requests retried' if retried else ''}", file=err)
    print(summary(result, brief=args.quiet), file=out)
    if args.report:
        with open(args.report, "w") as f:
            json.dump(result.to_json(), f, indent=1)
    if args.plot:
        plot.draw(result, args.plot, world_size=plan.world_size)
    return 0


def main() -> None:
    sys.exit(run())


if __name__ == "__main__":
    main()
