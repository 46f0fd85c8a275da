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
import math
import os
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, TextIO, TypedDict

from slam_service import export
from slam_service.client import BadURL, Client, ServiceError, StepAnswer
from slam_service.engine import parse_settings
from slam_service.errors import InvalidInput

from . import plot, recording
from .formats import RecordingError
from .progress import Progress
from .recording import StepBody
from .report import Associations, Point, Pose, Result, summary
from .robot import make_data, make_se2_data

PROGRESS_MIN_STEPS = 50  # shorter runs finish before a bar would tell anything


@dataclass(frozen=True)
class Plan:
    """What to send, and the truth to compare with (None for a recording)."""

    name: str
    settings: dict[str, Any]  # the body of POST /sessions ("model": "se2" for SE(2))
    steps: list[StepBody]
    true_poses: Sequence[Pose] | None = None  # [x, y] or [x, y, θ]
    true_landmarks: dict[str, Point] | None = None
    world_size: float | None = None  # the square to draw; None: the data's extent
    false_loop_closures: list[tuple[int, int]] | None = None  # (j, k) of the simulated false ones
    notes: tuple[str, ...] = ()  # what reading the recording had to decide
    true_ids: list[list[str]] | None = None  # --unknown-ids: per step, each sighting's id before it was dropped


# Each model's simulated world when a flag is not given: the notebook's for the point
# robot; for SE(2), a robot that drives long enough to come back to where it was.
DEFAULTS: dict[str, dict[str, Any]] = {
    "point": {"steps": 19, "landmarks": 5, "range": 50.0, "distance": 20.0,
              "motion_noise": [2.0], "measurement_noise": [2.0]},
    "se2": {"steps": 500, "landmarks": 50, "range": 20.0, "distance": 2.0,
            "motion_noise": [0.05, 0.05, 0.01], "measurement_noise": [0.2, 0.02],
            "loop_closure_noise": [0.1, 0.1, 0.01]},
}
# the flags that make the simulated world (and the session's settings), by model: a session's name shows those not
# at their default, so that runs with different flags are told apart in the list
WORLD_FLAGS = {
    "point": ("steps", "landmarks", "world_size", "range", "distance", "motion_noise", "measurement_noise",
              "unknown_ids"),
    "se2": ("steps", "landmarks", "world_size", "range", "distance", "motion_noise", "measurement_noise",
            "loop_closure_noise", "max_turn", "field_of_view", "loop_closure_radius", "loop_closure_skip",
            "false_loop_closures", "robust", "unknown_ids"),
}
SIGMAS = {"point": {"motion_noise": 1, "measurement_noise": 1},
          "se2": {"motion_noise": 3, "measurement_noise": 2, "loop_closure_noise": 3}}


class Robust(TypedDict, total=False):
    """A robust setting: ``{"kernel": "cauchy", "scale": 1.0}`` (or huber), or ``{"kernel": "tls",
    "probability": 0.99}``: outliers decided and left out."""

    kernel: str
    scale: float
    probability: float


NO_ROBUST = "none"  # --robust none: no kernel, even where a default would set one


def positive(text: str) -> float:
    value = float(text)
    if not value > 0.0:  # also refuses NaN
        raise argparse.ArgumentTypeError(f"must be positive, got {text}")
    return value


def positives(text: str) -> list[float]:
    """``a`` or ``a,b,c``: each positive."""
    return [positive(part) for part in text.split(",")]


def share(text: str) -> float:
    value = float(text)
    if not 0.0 <= value < math.inf:
        raise argparse.ArgumentTypeError(f"must be a finite number >= 0, got {text}")
    return value


def robust_kernel(text: str) -> Robust | str:
    """``KERNEL`` or ``KERNEL:SCALE`` (scale 1 by default), ``tls`` or ``tls:PROBABILITY``, or ``none``."""
    kernel, _, value = text.partition(":")
    if kernel == NO_ROBUST and not value:
        return NO_ROBUST
    if kernel == "tls":
        return {"kernel": kernel, **({"probability": float(value)} if value else {})}  # the service checks it
    return {"kernel": kernel, "scale": positive(value) if value else 1.0}


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="slam-drive",
        description="Drive a running slam-service with a simulated robot (the notebook's point "
        "robot by default; --model se2 for one with a heading), or replay a recorded run.",
    )
    point, se2 = DEFAULTS["point"], DEFAULTS["se2"]

    def both(key: str) -> str:
        def show(v: Any) -> str:
            return ",".join(f"{x:g}" for x in v) if isinstance(v, list) else f"{v:g}"
        return f"(point {show(point[key])}; se2 {show(se2[key])})"

    p.add_argument("--url", default=os.environ.get("SLAM_URL", "http://127.0.0.1:8000"),
                   help="the service (env SLAM_URL) (%(default)s)")
    p.add_argument("--api-key", metavar="KEY", default=os.environ.get("SLAM_API_KEY"),
                   help="sent as 'Authorization: Bearer KEY' (env SLAM_API_KEY)")
    p.add_argument("--model", choices=("point", "se2"), default="point",
                   help="the notebook's point robot, or a robot with a heading: odometry, "
                   "range-bearing sightings and loop closures (%(default)s)")
    p.add_argument("--steps", type=int, help=f"steps to post; poses = steps + 1 {both('steps')}")
    p.add_argument("--landmarks", type=int, help=f"landmarks in the world {both('landmarks')}")
    p.add_argument("--world-size", type=positive, default=100.0, help="side of the square world (%(default)s)")
    p.add_argument("--range", type=positive,
                   help=f"measurement range: point, a square window; se2, a distance {both('range')}")
    p.add_argument("--motion-noise", type=positives, metavar="SIGMA[,...]",
                   help=f"point: uniform in [-noise, noise) per axis; se2: sx,sy,stheta of the odometry, "
                   f"Gaussian {both('motion_noise')}")
    p.add_argument("--measurement-noise", type=positives, metavar="SIGMA[,...]",
                   help=f"point: uniform in [-noise, noise) per axis; se2: srange,sbearing, Gaussian "
                   f"{both('measurement_noise')}")
    p.add_argument("--distance", type=float,
                   help=f"length of each commanded move (se2: the forward speed a step) {both('distance')}")
    p.add_argument("--seed", type=int, default=0, help="the simulated world's random seed (%(default)s)")
    g = p.add_argument_group("the SE(2) robot (--model se2)")
    g.add_argument("--loop-closure-noise", type=positives, metavar="SX,SY,STHETA",
                   help="Gaussian, on p_j^-1 p_k (" + ",".join(f"{x:g}" for x in se2["loop_closure_noise"]) + ")")
    g.add_argument("--max-turn", type=positive, default=0.3, metavar="RADIANS",
                   help="the sharpest turn a step (%(default)s)")
    g.add_argument("--field-of-view", type=positive, default=180.0, metavar="DEGREES",
                   help="the sensor's full angle, centred on the heading (%(default)s)")
    g.add_argument("--loop-closure-radius", type=positive, default=3.0, metavar="METRES",
                   help="a loop closure to the nearest earlier pose within this (%(default)s)")
    g.add_argument("--loop-closure-skip", type=int, default=20, metavar="STEPS",
                   help="not to one of the last STEPS poses (%(default)s)")
    g.add_argument("--false-loop-closures", type=share, default=0.0, metavar="F",
                   help="add F times as many made-up loop closures as there are true ones (seeded; near identity, "
                   "to an older pose not adjacent), with --robust tls unless --robust is given; the summary gives "
                   "the precision and recall of the service's rejection (%(default)s)")
    g.add_argument("--robust", type=robust_kernel, metavar="KERNEL[:VALUE]",
                   help="a robust setting for loop closures and sightings: cauchy[:SCALE], huber[:SCALE], "
                   "tls[:PROBABILITY] (outliers decided and left out), or none (also for a replay)")
    p.add_argument("--unknown-ids", action="store_true",
                   help="send every sighting without its id (null): the service decides which landmark each is; the "
                   "summary gives the pairwise association precision and recall against the ids dropped, and the "
                   "landmarks found (also for a replay)")
    p.add_argument("--replay", metavar="FILE",
                   help="send a recorded run instead: JSON lines whose header gives the settings "
                   "(data/ in the repository), a g2o or TORO pose graph (EDGE_SE2, EDGE2), GTSAM's "
                   "victoria_park.txt, or the notebook's data list as JSON (settings from the flags above)")
    p.add_argument("--report", metavar="FILE", help="write the result as JSON")
    p.add_argument("--export", metavar="FILE",
                   help="write the map the service made: .tum or .txt a TUM trajectory (evo), .g2o the graph "
                   "(GTSAM's readG2o), .csv poses and landmarks")
    p.add_argument("--plot", metavar="FILE.png", help="draw the world (needs matplotlib)")
    p.add_argument("--timeout", type=positive, default=10.0, metavar="SECONDS", help="per request (%(default)s)")
    p.add_argument("--retry-for", type=positive, default=60.0, metavar="SECONDS",
                   help="how long to keep retrying one request (through a restart of the service) (%(default)s)")
    p.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None,
                   help="progress bar on stderr (default: on a terminal, for long runs, unless --quiet)")
    p.add_argument("--stream", action="store_true",
                   help="send the steps over the session's WebSocket, 32 in flight, resuming on its own "
                   "after a dropped connection, instead of one POST each")
    p.add_argument("--quiet", action="store_true",
                   help="print only the summary (counts, final pose, errors), not every pose and landmark")
    return p


def resolved(args: argparse.Namespace) -> argparse.Namespace:
    """The flags not given filled in from the model's defaults; sigmas counted."""
    values = vars(args).copy()
    for key, default in DEFAULTS[args.model].items():
        if values.get(key) is None:
            values[key] = default
    for key, count in SIGMAS[args.model].items():
        if len(values[key]) != count:
            flag = "--" + key.replace("_", "-")
            raise ValueError(f"{flag} takes {count} value{'s' * (count > 1)} for --model {args.model}, "
                             f"got {','.join(f'{v:g}' for v in values[key])}")
    if values["steps"] < 0 or values["landmarks"] < 0:
        raise ValueError("--steps and --landmarks must not be negative")
    return argparse.Namespace(**values)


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


def session_name(args: argparse.Namespace) -> str:
    """``slam-drive MODEL seed N``, then every flag of the world given another value than its default.

    >>> session_name(resolved(parser().parse_args(["--model", "se2", "--steps", "800", "--robust", "cauchy"])))
    'slam-drive se2 seed 0 --steps 800 --robust cauchy:1'
    """
    defaults = {**vars(parser().parse_args([])), **DEFAULTS[args.model]}

    def shown(value: Any) -> str:
        if isinstance(value, dict):  # a robust setting
            number = value.get("scale", value.get("probability"))
            return value["kernel"] + ("" if number is None else f":{number:g}")
        if isinstance(value, bool | str):
            return "" if isinstance(value, bool) else value
        return ",".join(f"{v:g}" for v in value) if isinstance(value, list) else f"{value:g}"

    given = [f"--{key.replace('_', '-')} {shown(getattr(args, key))}".rstrip() for key in WORLD_FLAGS[args.model]
             if getattr(args, key) != defaults.get(key)]
    return " ".join([f"slam-drive {args.model} seed {args.seed}", *given])[:200]  # the service's longest name


def simulated(args: argparse.Namespace) -> Plan:
    plan = simulated_se2(args) if args.model == "se2" else simulated_point(args)
    if args.unknown_ids:
        plan = without_ids(plan)
        checked(plan, (), "--unknown-ids")
    return plan


def without_ids(plan: Plan) -> Plan:
    """``plan`` with every sighting's id sent as null, the ids left out kept as the truth (as text, the
    service's form: 5 and "5" are one landmark)."""
    steps = [{**step, "measurements": [[None, *m[1:]] for m in step["measurements"]]} for step in plan.steps]
    truth = [[str(m[0]) for m in step["measurements"]] for step in plan.steps]
    return replace(plan, steps=steps, true_ids=truth)


def robust_setting(args: argparse.Namespace, default: Robust | None) -> Robust | None:
    """The session's robust setting: ``--robust``'s (``none``: no kernel), else ``default``."""
    if args.robust == NO_ROBUST:
        return None
    return args.robust if args.robust is not None else default


def simulated_point(args: argparse.Namespace) -> Plan:
    world = make_data(args.steps + 1, args.landmarks, args.world_size, args.range,
                      args.motion_noise[0], args.measurement_noise[0], args.distance, seed=args.seed)
    return Plan(
        name=session_name(args),
        settings={"world_size": args.world_size, "motion_noise": args.motion_noise[0],
                  "measurement_noise": args.measurement_noise[0], "noise_model": "seed"},
        steps=recording.steps_from_data(world.data),
        true_poses=[(float(x), float(y)) for x, y in world.poses],
        true_landmarks={str(i): (float(x), float(y)) for i, (x, y) in enumerate(world.landmarks)},
        world_size=args.world_size,
    )


def simulated_se2(args: argparse.Namespace) -> Plan:
    world = make_se2_data(
        args.steps, args.landmarks, args.world_size, speed=args.distance, max_turn=args.max_turn,
        sensor_range=args.range, field_of_view=math.radians(args.field_of_view),
        motion_noise=tuple(args.motion_noise), measurement_noise=tuple(args.measurement_noise),
        loop_closure_noise=tuple(args.loop_closure_noise), loop_closure_radius=args.loop_closure_radius,
        loop_closure_skip=args.loop_closure_skip, false_loop_closures=args.false_loop_closures, seed=args.seed)
    tls: Robust | None = {"kernel": "tls"} if args.false_loop_closures > 0 else None  # to decide them
    return Plan(
        name=session_name(args),
        settings={**world.settings, "robust": robust_setting(args, tls)},
        steps=world.steps,
        true_poses=world.poses,
        true_landmarks={str(i): point for i, point in world.landmarks.items()},
        world_size=args.world_size,
        false_loop_closures=world.false_loop_closures,
    )


def replayed(args: argparse.Namespace) -> Plan:
    """The recording's plan, every step checked by the service's own rules first (see :func:`checked`)."""
    rec = recording.load(args.replay)
    name = rec.name or args.replay
    if rec.settings.get("model") == "se2":  # the map fits the data: no world square unless the file has one
        settings = {**rec.settings, "robust": robust_setting(args, rec.settings.get("robust"))}  # the rest: defaults
        plan = Plan(name, settings, rec.steps, world_size=settings.get("world_size"), notes=rec.notes)
    elif rec.settings:  # JSON lines of the point model: the header's settings
        plan = Plan(name, {"world_size": args.world_size, **rec.settings}, rec.steps, notes=rec.notes)
    else:
        settings = {"world_size": args.world_size, "motion_noise": args.motion_noise[0],
                    "measurement_noise": args.measurement_noise[0], "noise_model": "seed"}
        plan = Plan(name, settings, rec.steps, world_size=args.world_size, notes=rec.notes)
    if args.unknown_ids:
        plan = without_ids(plan)
    checked(plan, rec.where, args.replay)
    return plan


def checked(plan: Plan, where: Sequence[str], path: str) -> None:
    """RecordingError naming the file and line of the first setting or step the service would refuse.

    The service's own rules, read here before anything is sent, so that a bad line
    fails the run without a session left half filled."""
    try:
        model = parse_settings(plan.settings)
    except InvalidInput as error:
        raise RecordingError(f"{path}: the session's settings: {error}") from None
    for k, step in enumerate(plan.steps):
        try:
            model.check(model.parse_step(step), k)
        except InvalidInput as error:
            raise RecordingError(f"{where[k] if k < len(where) else path}: {error}") from None


def drive(client: Client, plan: Plan, bar: Progress | None, stream: bool = False) -> Result:
    """Create the session, post every step in order (or stream them), fetch the final estimate."""
    session_id = str(client.create_session(plan.settings, name=plan.name)["id"])
    seq = 0
    answers: dict[int, StepAnswer] = {}

    def advanced() -> None:
        if bar is not None:
            bar.advance(f"({client.retries} retried)" if client.retries else "")

    def answered(answer: StepAnswer) -> None:
        answers[answer["seq"]] = answer

    try:
        if stream:
            client.stream_steps(session_id, plan.steps, advanced=advanced, answered=answered)
        else:
            for seq, step in enumerate(plan.steps):
                answered(client.post_step(session_id, seq, step, landmarks="none"))  # the estimate: once, at the end
                advanced()
        if plan.true_ids is not None:  # answers lost with a dropped stream: a retry of the same step answers again
            for seq in (k for k in range(len(plan.steps)) if k not in answers):
                answered(client.post_step(session_id, seq, plan.steps[seq], landmarks="none"))
    except ServiceError as exc:
        held = client.session(session_id)["counts"]["steps"] if stream else seq
        exc.add_note(f"session {session_id}: {held} of {len(plan.steps)} steps acknowledged")
        raise
    finally:
        if bar is not None:
            bar.finish()
    estimate = client.estimate(session_id)
    outliers = estimate.outliers
    associations = None if plan.true_ids is None else Associations(
        plan.true_ids, [answers[k].get("associations", []) for k in range(len(plan.steps))])
    return Result(session_id, estimate.poses, estimate.landmarks, plan.true_poses, plan.true_landmarks,
                  loop_closures=estimate.loop_closures, false_loop_closures=plan.false_loop_closures,
                  rejected_loop_closures=None if outliers is None else outliers.loop_closures,
                  rejected_measurements=None if outliers is None else outliers.measurements,
                  associations=associations)


def run(argv: Sequence[str] | None = None, *, out: TextIO = sys.stdout, err: TextIO = sys.stderr) -> int:
    args = parser().parse_args(argv)
    try:
        args = resolved(args)
        if args.plot:
            plot.require(args.plot)
            check_writable(args.plot, "--plot")
        if args.report:
            check_writable(args.report, "--report")
        if args.export:
            export.format_of(args.export)
            check_writable(args.export, "--export")
        plan = replayed(args) if args.replay else simulated(args)
        client = Client(args.url, api_key=args.api_key, timeout=args.timeout, retry_for=args.retry_for)
    except (OSError, ValueError, plot.PlotUnavailable, BadURL) as exc:
        print(f"slam-drive: {exc}", file=err)
        return 2
    for note in plan.notes:
        print(f"slam-drive: {args.replay}: {note}", file=err)
    show = args.progress if args.progress is not None else (
        not args.quiet and err.isatty() and len(plan.steps) >= PROGRESS_MIN_STEPS)
    bar = Progress(len(plan.steps), err) if show else None
    started = time.monotonic()
    try:
        with client:
            result = drive(client, plan, bar, args.stream)
            if args.export:
                exported = client.export(result.session, export.format_of(args.export))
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
    if args.export:
        Path(args.export).write_text(exported)
    if args.plot:
        plot.draw(result, args.plot, world_size=plan.world_size)
    return 0


def main() -> None:
    sys.exit(run())


if __name__ == "__main__":
    main()
