"""Data association (engine/association.py) over today's engines, side by side with the run with ids known.

    python3 benchmarks/association.py                       # every row
    python3 benchmarks/association.py --rows vp-point,synthetic-se2
    python3 benchmarks/association.py --worlds /tmp/worlds  # where the synthetic worlds are written

Both models take sightings without ids themselves: the JCBB rows are the real engine
path, each step sent with every id null (``[null, dx, dy]``, ``[null, range, bearing]``)
and timed whole (resolve, then apply), the ids given read from ``associations()``.
SE(2)'s nearest-neighbour peer is the same engine path with the model's decision made
with ``joint=False`` (``SE2Model.decide``), then the decided step applied. The point
model's nearest-neighbour peer is an offline driver: at each step it strips the ids,
decides them with the association module from the engine's estimate before the step
(the joint covariance read from the engine, ``GraphSLAM.joint_covariance``, timed in),
and hands the engine the step with the ids decided (a new landmark gets ``new k.i``,
step k, sighting i, as the engine's ``~k.i`` is refused from a client; a sighting kept
aside is left out).

Rows: Victoria Park with every id removed (both models; σ 0.632 m, 0.05 rad, in both
runs; ``vp-point``, ``vp-se2`` with the header's motion σ, each printed with ``drift``, the
odometry's k-step errors; ``vp-point-stated``, ``vp-se2-stated`` with the motion σ those
errors have over the spans between revisits, ``VP_MOTION``), and a synthetic world per
model that this script writes (twin landmarks 2 to 3 sighting σ apart, detection
probability 0.95, on average one spurious sighting per step, uniform in the sensor's
field). Peers: the run with ids known, JCBB, and nearest
neighbour with the same gates (no joint compatibility); ``--peers ...,isolated`` adds the
point model's decisions made from the estimate of the run with ids known (the errors of
one step without the cascade). The Victoria Park point row also prints how far the
reference's own landmarks hold together at that estimate (``scatter``). Row ``cost``:
p50 per step through the engine at 500, 2,000 and 10,000 landmarks (benchmarks/engine.py's
W2, W3, W4, the last steps with ids removed). BLAS runs on one thread.

Metrics, each sighting having a reference id (the file's or the truth; a spurious
sighting its own): pairwise precision and recall over pairs of sightings (same landmark
in both, or not; an aside sighting is paired with none); landmarks found; false
associations (a sighting paired with a landmark first made by a sighting of another
reference) as a share of sightings; duplicates (landmarks beyond the first made by the
sightings of one reference) as a share of the reference landmarks; sightings kept
aside; ATE (the final trajectory's RMS position error against the truth, synthetic
only) and the RMS distance to the final trajectory of the run with ids known.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, cast

import numpy as np
from scipy.sparse.csgraph import connected_components
from threadpoolctl import threadpool_limits

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from slam_service.engine import create  # noqa: E402
from slam_service.engine.association import (  # noqa: E402
    CONFIDENCE,
    GATE_PROBABILITY,
    NEW_PROBABILITY,
    Linear,
    Linearized,
    MeasurementModel,
    associate,
    candidates,
)
from slam_service.engine.point import PointSLAM  # noqa: E402
from slam_service.engine.se2 import SE2SLAM  # noqa: E402
from slam_service.engine.se2.model import SE2Model  # noqa: E402

DATA = Path(os.environ.get("SLAM_DATA", ROOT.parent / "shared" / "data"))
if not DATA.exists():
    DATA = Path("/work/shared/data")
VP_SIGMA = [0.632, 0.05]  # m and rad: the file's Cartesian σ, and that at its mean range of 12.4 m
# The motion σ the data's odometry has over the spans between revisits (``drift`` prints the measurement):
# the spread of k-step odometry errors at the optimum with ids known, as a white-noise σ per √step, at the
# revisits' spans (re-sightings after more than 100 steps: quartiles 350, 650, 940 steps). The point
# model: 0.47-0.57 m per axis from 300 to 2,000 steps (whatever σ the optimum is computed with, 0.1-0.7),
# against the header's 0.1 (the 1-step rms, lag-1 autocorrelation 0.97). SE(2): the heading's 0.023 rad at
# 300 steps, 0.037 at 1,000 (0.03 at the median span), against the header's 0.002; x and y stay within
# the header's 0.01 and 0.002.
VP_MOTION = {"point": 0.5, "se2": [0.01, 0.002, 0.03]}


# -- the worlds ------------------------------------------------------------------


@dataclass
class World:
    """Steps as a session takes them (ids in), the reference id of every sighting, and the truth."""

    name: str
    model: str  # "point" or "se2"
    settings: dict[str, Any]
    steps: list[dict[str, Any]]
    truth: np.ndarray | None = None  # true poses, (steps + 1, 2 or 3)

    def reference(self) -> list[str]:
        return [str(m[0]) for s in self.steps for m in s["measurements"]]


def victoria_park(model: str, motion: str = "declared") -> World:
    """The shared file, with its header's motion σ (``declared``) or the one its odometry has over the
    spans between revisits (``stated``: ``VP_MOTION``), the same in the run with ids known and without."""
    world = _victoria_park(model)
    if motion == "stated":
        world.settings["motion_noise"] = VP_MOTION[model]
        world.name = f"Victoria Park ({model}, motion σ {VP_MOTION[model]} stated)"
    return world


def _victoria_park(model: str) -> World:
    if model == "point":
        header, *lines = (DATA / "victoria_park_linear.jsonl").read_text().splitlines()
        h = json.loads(header)
        settings = {"model": "point", "noise_model": "gaussian", "initial_pose": h["initial_pose"],
                    "motion_noise": h["motion_noise"], "measurement_noise": VP_SIGMA[0]}
    else:
        header, *lines = (DATA / "se2" / "victoria_park.jsonl").read_text().splitlines()
        h = json.loads(header)
        settings = {k: h[k] for k in ("model", "initial_pose", "prior_noise", "motion_noise")}
        settings["measurement_noise"] = list(VP_SIGMA)
    return World(f"Victoria Park ({model})", model, settings, [json.loads(line) for line in lines])


SYNTHETIC = {"pairs": 30, "radius": 25.0, "band": 6.0, "laps": 5, "step": 1.0, "field": 8.0,
             "detection": 0.95, "spurious": 1.0, "apart": (2.0, 3.0)}


def synthetic(model: str, seed: int = 3) -> World:
    """Twin landmarks (2 to 3 σ apart) along a circular road, driven around ``laps`` times.

    The point model: σ 0.5 m per axis, motion σ 0.05 m per axis. SE(2): σ 0.3 m and
    0.05 rad (0.3 m across at 6 m), motion σ (0.05 m, 0.05 m, 0.005 rad). The sensor sees
    all around within ``field`` m; a landmark in the field is sighted with probability
    0.95; spurious sightings, Poisson(1) a step, uniform over the field's disc.
    """
    c: dict[str, Any] = SYNTHETIC
    rng = np.random.default_rng(seed)
    sigma = 0.5 if model == "point" else 0.3
    angles = np.sort(rng.uniform(0, 2 * np.pi, c["pairs"]))
    radii = c["radius"] + rng.uniform(-c["band"], c["band"], c["pairs"])
    centres = np.stack([radii * np.cos(angles), radii * np.sin(angles)], axis=1)
    apart = rng.uniform(c["apart"][0], c["apart"][1], c["pairs"]) * sigma
    turn = rng.uniform(0, np.pi, c["pairs"])
    offset = 0.5 * apart[:, None] * np.stack([np.cos(turn), np.sin(turn)], axis=1)
    landmarks = np.concatenate([centres + offset, centres - offset])
    n = round(c["laps"] * 2 * np.pi * c["radius"] / c["step"])
    dtheta = c["step"] / c["radius"]
    theta = np.pi / 2 + dtheta * np.arange(n + 1)
    poses = np.stack([c["radius"] * np.cos(theta - np.pi / 2), c["radius"] * np.sin(theta - np.pi / 2), theta], 1)
    poses[:, 2] = np.remainder(poses[:, 2] + np.pi, 2 * np.pi) - np.pi
    steps = []
    spurious = 0
    motion_sd = np.array([0.05, 0.05]) if model == "point" else np.array([0.05, 0.05, 0.005])
    for k in range(n):
        p = poses[k]
        sightings: list[list[Any]] = []
        d = landmarks - p[:2]
        seen = np.flatnonzero((np.hypot(d[:, 0], d[:, 1]) <= c["field"]) & (rng.uniform(size=len(d)) < c["detection"]))
        points = [(f"t{j}", landmarks[j]) for j in seen]
        for _ in range(rng.poisson(c["spurious"])):
            r, b = c["field"] * math.sqrt(rng.uniform()), rng.uniform(-np.pi, np.pi)
            points.append((f"s{spurious}", p[:2] + r * np.array([math.cos(b), math.sin(b)])))
            spurious += 1
        for i in rng.permutation(len(points)):
            ident, point = points[i]
            if model == "point":
                z = point - p[:2] + rng.normal(0, sigma, 2)
                sightings.append([ident, float(z[0]), float(z[1])])
            else:
                delta = point - p[:2]
                r = float(np.hypot(*delta)) + rng.normal(0, sigma)
                b = math.atan2(delta[1], delta[0]) - p[2] + rng.normal(0, 0.05)
                sightings.append([ident, max(r, 1e-3), math.remainder(b, 2 * math.pi)])
        if model == "point":
            motion = poses[k + 1, :2] - p[:2] + rng.normal(0, motion_sd)
            steps.append({"measurements": sightings, "motion": motion.tolist()})
        else:
            cth, sth = math.cos(p[2]), math.sin(p[2])
            dx, dy = poses[k + 1, :2] - p[:2]
            local = np.array([cth * dx + sth * dy, -sth * dx + cth * dy, dtheta]) + rng.normal(0, motion_sd)
            steps.append({"measurements": sightings, "loop_closures": [], "motion": local.tolist()})
    if model == "point":
        settings: dict[str, Any] = {"model": "point", "noise_model": "gaussian", "initial_pose": poses[0, :2].tolist(),
                                    "motion_noise": 0.05, "measurement_noise": sigma}
        truth = poses[:, :2]
    else:
        settings = {"model": "se2", "initial_pose": poses[0].tolist(), "prior_noise": [1e-3] * 3,
                    "motion_noise": motion_sd.tolist(), "measurement_noise": [sigma, 0.05]}
        truth = poses
    name = f"synthetic ({model})" if seed == 3 else f"synthetic ({model}, seed {seed})"
    return World(name, model, settings, steps, truth)


def write(world: World, folder: Path) -> None:
    """The steps with every id null (``<name>.jsonl``, header first) and the ids kept aside (``.truth.json``)."""
    folder.mkdir(parents=True, exist_ok=True)
    stem = world.name.replace(" ", "_").replace("(", "").replace(")", "")
    lines = [json.dumps({"name": world.name, **world.settings})]
    for s in world.steps:
        lines.append(json.dumps({**s, "measurements": [[None, *m[1:]] for m in s["measurements"]]}))
    (folder / f"{stem}.jsonl").write_text("\n".join(lines) + "\n")
    truth = {"ids": [[m[0] if m[0].startswith("t") else None for m in s["measurements"]] for s in world.steps],
             "poses": None if world.truth is None else world.truth.tolist()}
    (folder / f"{stem}.truth.json").write_text(json.dumps(truth))


# -- the engines, and what the driver reads of them ------------------------------


class PointEngine:
    """The point model (PointSLAM through ``create``); P from Ω of one axis (the axes share it)."""

    model: MeasurementModel = Linear()

    def __init__(self, settings: dict[str, Any]) -> None:
        self.slam: Any = create(settings)
        self.pose = np.array(settings["initial_pose"], dtype=float)
        self.noise = np.eye(2) * settings["measurement_noise"] ** 2

    def parse(self, raw: dict[str, Any]) -> Any:
        return self.slam.model.parse_step(raw)

    def apply_parsed(self, step: Any) -> None:
        self.pose = np.array(self.slam.apply(step))

    def sightings(self, raw: dict[str, Any]) -> tuple[np.ndarray, np.ndarray]:
        z = np.array([m[1:3] for m in raw["measurements"]], dtype=float).reshape(-1, 2)
        return z, np.tile(self.noise, (len(z), 1, 1))

    def ids(self) -> list[str]:
        return list(self.slam.landmark_ids)

    def map(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Landmark means (L, 2), their marginal σ (L,), the pose's covariance."""
        points = self.slam.landmarks()
        ids = self.ids()
        means = np.array([points[i] for i in ids]).reshape(-1, 2)
        cov = self.slam.landmark_covariances()
        sd = np.sqrt(np.array([cov[i][0, 0] for i in ids]))
        return means, sd, self.slam.pose_covariance()

    def joint(self, chosen: np.ndarray) -> np.ndarray:
        """P of (p_k, l_chosen), as the engine's frontier holds it."""
        ids = self.ids()
        return np.asarray(self.slam.graph.joint_covariance([ids[int(c)] for c in chosen]))

    scaffold = False  # what the driver reads of it is the engine's own: timed in

    def poses(self) -> np.ndarray:
        return self.slam.poses()


class SE2Engine:
    """SE2SLAM, for the run with ids known (the SE(2) runs without ids go through the engine: ``se2_path``)."""

    def __init__(self, settings: dict[str, Any]) -> None:
        self.slam = cast(SE2SLAM, create(settings))

    def parse(self, raw: dict[str, Any]) -> Any:
        return self.slam.settings.parse_step(raw)

    def apply_parsed(self, step: Any) -> None:
        self.slam.apply(step)

    def poses(self) -> np.ndarray:
        return self.slam.poses()


ENGINES: dict[str, Any] = {"point": PointEngine, "se2": SE2Engine}


# -- the runs ----------------------------------------------------------------------


@dataclass
class Run:
    peer: str
    times: list[float] = field(default_factory=list)  # per step: decision + engine apply
    scaffold: float = 0.0  # the driver's own P from the information matrix, not in ``times``
    labels: list[str | None] = field(default_factory=list)  # per sighting: the id given, or None (aside)
    poses: np.ndarray | None = None

    def ms(self, q: float) -> float:
        return float(np.percentile(self.times, q) * 1e3)


def known(world: World) -> Run:
    engine = ENGINES[world.model](world.settings)
    run = Run("ids known")
    for s in world.steps:
        parsed = engine.parse(s)
        t = time.perf_counter()
        engine.apply_parsed(parsed)
        run.times.append(time.perf_counter() - t)
        run.labels.extend(str(m[0]) for m in s["measurements"])
    run.poses = engine.poses()
    return run


def engine_path(world: World) -> Run:
    """The point model deciding itself: every id sent as null, each step timed whole."""
    slam = cast(PointSLAM, create({**world.settings, **GATES}))
    run = Run("JCBB")
    for s in world.steps:
        raw = {**s, "measurements": [[None, *m[1:]] for m in s["measurements"]]}
        t = time.perf_counter()
        slam.step(raw)
        run.times.append(time.perf_counter() - t)
    run.labels = [i for ids in slam.associations() for i in ids]
    run.poses = slam.poses()
    return run


GATES: dict[str, float] = {}  # the sessions' association settings, if not the defaults (--gates)


def se2_path(world: World, joint: bool) -> Run:
    """SE(2) deciding itself, every id sent null, each step timed whole (resolve, then apply): JCBB is
    ``SE2SLAM.step``; nearest neighbour the model's same decision with ``joint=False``, then apply."""
    slam = cast(SE2SLAM, create({**world.settings, **GATES}))
    model = SE2Model(slam.settings)
    run = Run("JCBB" if joint else "nearest neighbour")
    for s in world.steps:
        raw = {**s, "measurements": [[None, *m[1:]] for m in s["measurements"]]}
        t = time.perf_counter()
        step = model.parse_step(raw)
        if joint or not step.unnamed:
            slam.apply(step)
        else:
            ids = model.decide(slam, step, joint=False)
            slam.apply(model.decode_resolved(step.to_json(), json.dumps({"ids": ids})).step)
        run.times.append(time.perf_counter() - t)
    run.labels = [i for ids in slam.associations() for i in ids]
    run.poses = slam.poses()
    return run


def isolated(world: World, base: Run) -> Run:
    """The point model's decisions without the cascade: each step decided from the estimate of the run with
    ids known (``decide``), then applied with the reference ids (spurious sightings left out, as they are
    no landmark). What errs here errs from one step's information alone; the trajectory is that run's."""
    slam = cast(PointSLAM, create({**world.settings, **GATES}))
    run = Run("isolated (ids-known estimate)", poses=base.poses)
    for s in world.steps:
        unnamed = {**s, "measurements": [[None, *m[1:]] for m in s["measurements"]]}
        t = time.perf_counter()
        run.labels.extend(slam.model.decide(slam, slam.model.parse_step(unnamed)) if s["measurements"] else ())
        run.times.append(time.perf_counter() - t)
        slam.step({**s, "measurements": [m for m in s["measurements"] if not str(m[0]).startswith("s")]
                   if world.truth is not None else s["measurements"]})
    return run


def drift(world: World, base: Run, spans: tuple[int, ...] = (1, 10, 100, 300, 650, 1000, 2000)) -> str:
    """What the odometry's errors are over k steps, at the optimum with ids known: e_i = u_i - (p_{i+1} ⊖ p_i)
    (SE(2): in p_i's frame, per component), summed over every window of k steps, as a white-noise σ per √step
    (rms(Σ e) / √k: constant in k for white noise, growing for coloured). The spans between revisits are
    the steps since each re-sighted landmark was last sighted, over those re-sighted after more than 100."""
    assert base.poses is not None
    u, p = np.array([s["motion"] for s in world.steps], dtype=float), base.poses
    if world.model == "point":
        e, names = u - (p[1:] - p[:-1]), ["x", "y"]
    else:
        d, theta = p[1:, :2] - p[:-1, :2], p[:-1, 2]
        c, s_ = np.cos(theta), np.sin(theta)
        rel = np.stack([c * d[:, 0] + s_ * d[:, 1], -s_ * d[:, 0] + c * d[:, 1], p[1:, 2] - p[:-1, 2]], axis=1)
        e, names = u - rel, ["x", "y", "θ"]
        e[:, 2] = np.remainder(e[:, 2] + np.pi, 2 * np.pi) - np.pi
    cumulative = np.concatenate([np.zeros((1, e.shape[1])), np.cumsum(e, axis=0)])
    last: dict[str, int] = {}
    gaps = []
    for k, s in enumerate(world.steps):
        for m in s["measurements"]:
            if str(m[0]) in last:
                gaps.append(k - last[str(m[0])])
            last[str(m[0])] = k
    revisits = np.array([g for g in gaps if g > 100])
    lag1 = [float(np.corrcoef(e[:-1, a], e[1:, a])[0, 1]) for a in range(e.shape[1])]
    quartiles = ", ".join(f"{v:.0f}" for v in np.percentile(revisits, [25, 50, 75]))
    lines = [f"\nthe odometry's errors over k steps at the optimum with ids known (motion σ "
             f"{world.settings['motion_noise']} declared; lag-1 autocorrelation {', '.join(f'{v:.2f}' for v in lag1)});"
             f" {len(revisits)} re-sightings after more than 100 steps, spans p25/p50/p75 {quartiles}",
             "| k steps | " + " | ".join(f"σ {n} per √step" for n in names) + " |", "|---|" + "---|" * len(names)]
    for k in spans:
        windows = cumulative[k:] - cumulative[:-k]
        lines.append(f"| {k} | " + " | ".join(f"{math.sqrt(float(np.mean(windows[:, a] ** 2)) / k):.4f}"
                                               for a in range(e.shape[1])) + " |")
    return "\n".join(lines)


def scatter(world: World, base: Run, links: tuple[float, ...] = (1.5, 2.7, 4.0, 6.0)) -> str:
    """How far the reference's own landmarks hold together at the estimate with ids known: each reference
    landmark's sightings put in the world from that run's poses, split into groups linked by at most
    ``link`` m (single linkage). A gate at σ 0.632 m cannot join sightings of one id that lie in two groups
    apart by more than its reach, so the recall of these groups against the reference bounds any method's."""
    assert base.poses is not None
    points: dict[str, list[np.ndarray]] = {}
    for k, s in enumerate(world.steps):
        for m in s["measurements"]:
            points.setdefault(str(m[0]), []).append(base.poses[k, :2] + np.array(m[1:3], dtype=float))
    total = sum(pairs(len(v)) for v in points.values())
    lines = ["\nthe reference's own sightings, grouped by single linkage at the estimate with ids known",
             f"| link m | groups (reference landmarks: {len(points)}) | pairwise recall of the groups |",
             "|---|---|---|"]
    for link in links:
        groups = kept = 0
        for v in points.values():
            xy = np.array(v)
            close = np.hypot(*(xy[:, None, :] - xy[None, :, :]).transpose(2, 0, 1)) <= link
            count, label = connected_components(close, directed=False)
            groups += count
            kept += sum(pairs(int(c)) for c in np.bincount(label))
        lines.append(f"| {link} | {groups} | {kept / total:.2%} |")
    return "\n".join(lines)



def unknown(world: World, joint: bool) -> Run:
    if world.model == "se2":
        return se2_path(world, joint)
    if world.model == "point" and joint:
        return engine_path(world)
    engine = ENGINES[world.model](world.settings)
    run = Run("JCBB" if joint else "nearest neighbour")
    model = engine.model
    for k, s in enumerate(world.steps):
        if not s["measurements"]:
            parsed = engine.parse(s)
            t = time.perf_counter()
            engine.apply_parsed(parsed)
            run.times.append(time.perf_counter() - t)
            continue
        z, noise = engine.sightings(s)
        ids = engine.ids()
        t0 = time.perf_counter()
        means, sd, pose_cov = engine.map() if ids else (np.empty((0, 2)), np.empty(0), None)
        t1 = time.perf_counter()
        pose = engine.pose
        near = (candidates(model, pose, cast(np.ndarray, pose_cov), means, sd, z, noise) if ids
                else np.empty(0, dtype=np.intp))
        t2 = time.perf_counter()
        cov = engine.joint(near) if len(near) else np.eye(model.pose_dim)
        t3 = time.perf_counter()
        decision = associate(Linearized.build(model, pose, means[near], cov, z, noise), joint=joint,
                             probability=GATES.get("association_probability", GATE_PROBABILITY),
                             new_probability=GATES.get("new_landmark_probability", NEW_PROBABILITY),
                             confidence=GATES.get("association_confidence", CONFIDENCE))
        given: list[str | None] = []
        for i, (j, aside) in enumerate(zip(decision.pairs, decision.aside, strict=True)):
            if j is not None:
                given.append(ids[int(near[j])])
            elif aside:
                given.append(None)
            else:
                name = f"new {k}.{i}"  # a client's name for it: ~k.i is the engine's own, refused from a client
                given.append(name)
        measurements = [[g, *m[1:]] for g, m in zip(given, s["measurements"], strict=True) if g is not None]
        parsed = engine.parse({**s, "measurements": measurements})
        t4 = time.perf_counter()
        engine.apply_parsed(parsed)
        t5 = time.perf_counter()
        if getattr(engine, "scaffold", True):
            run.times.append((t2 - t1) + (t4 - t3) + (t5 - t4))
            run.scaffold += (t1 - t0) + (t3 - t2)
        else:
            run.times.append(t5 - t0)
        run.labels.extend(given)
    run.poses = engine.poses()
    return run


# -- the metrics -----------------------------------------------------------------


def pairs(n: int) -> int:
    return n * (n - 1) // 2


def metrics(run: Run, reference: list[str], spurious: set[str], base: Run, truth: np.ndarray | None) -> dict[str, Any]:
    table = Counter((e, r) for e, r in zip(run.labels, reference, strict=True) if e is not None)
    same_both = sum(pairs(c) for c in table.values())
    same_est = sum(pairs(c) for c in Counter(e for e in run.labels if e is not None).values())
    same_ref = sum(pairs(c) for c in Counter(reference).values())
    # each landmark is the reference most of its sightings have (ties: the first seen); a sighting of
    # another reference is a false association, and a reference that is most of several is duplicated
    votes: dict[str, Counter[str]] = {}
    for e, r in zip(run.labels, reference, strict=True):
        if e is not None:
            votes.setdefault(e, Counter())[r] += 1
    maker = {e: c.most_common(1)[0][0] for e, c in votes.items()}
    false = sum(sum(c.values()) - c[maker[e]] for e, c in votes.items())
    false_spurious = sum(n for e, c in votes.items() for r, n in c.items() if r != maker[e] and r in spurious)
    made_by = Counter(maker.values())
    true_refs = {r for r in reference if r not in spurious}
    duplicates = sum(max(0, made_by[r] - 1) for r in true_refs)
    assert run.poses is not None and base.poses is not None
    rms = float(np.sqrt(np.mean(np.sum((run.poses[:, :2] - base.poses[:, :2]) ** 2, axis=1))))
    ate = None if truth is None else float(np.sqrt(np.mean(np.sum((run.poses[:, :2] - truth[:, :2]) ** 2, axis=1))))
    return {
        "precision": same_both / same_est if same_est else 1.0,
        "recall": same_both / same_ref if same_ref else 1.0,
        "found": len(maker),
        "spurious made": sum(made_by[r] for r in spurious),
        "false": false / len(reference),
        "false spurious": false_spurious / len(reference),
        "duplicates": duplicates / len(true_refs),
        "aside": sum(e is None for e in run.labels) / len(reference),
        "rms to known": rms,
        "ate": ate,
        "total": float(np.sum(run.times)),
        "p50": run.ms(50),
        "p99": run.ms(99),
        "scaffold": run.scaffold,
    }


def row(world: World, peers: list[str]) -> list[tuple[str, dict[str, Any]]]:
    reference = world.reference()
    spurious = {r for r in reference if r.startswith("s")} if world.truth is not None else set()
    base = known(world)
    out = [("ids known", metrics(base, reference, spurious, base, world.truth))]
    for peer in peers:
        if peer == "isolated":
            out.append(("isolated (ids-known estimate)", metrics(isolated(world, base), reference, spurious, base,
                                                                  world.truth)))
            continue
        run = unknown(world, joint=peer == "jcbb")
        out.append((run.peer, metrics(run, reference, spurious, base, world.truth)))
    return out


def show(world: World, results: list[tuple[str, dict[str, Any]]]) -> str:
    true_landmarks = len({r for r in world.reference() if not r.startswith("s")}) if world.truth is not None \
        else len(set(world.reference()))
    sightings = len(world.reference())
    head = (f"\n{world.name}: {len(world.steps)} steps, {sightings} sightings, {true_landmarks} reference landmarks\n"
            "| peer | precision | recall | landmarks found | false assoc. / sightings (of spurious ones) |"
            " duplicates / landmarks |"
            " aside / sightings | ATE m | RMS to ids known m | total s | p50 ms | p99 ms | scaffold s |\n"
            "|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    lines = [head]
    for peer, m in results:
        ate = "-" if m["ate"] is None else f"{m['ate']:.3f}"
        found = f"{m['found']}" + (f" ({m['spurious made']} spurious)" if world.truth is not None else "")
        lines.append(f"| {peer} | {m['precision']:.2%} | {m['recall']:.2%} | {found} | {m['false']:.2%}"
                     f" ({m['false spurious']:.2%}) | {m['duplicates']:.2%} | {m['aside']:.2%} | {ate} |"
                     f" {m['rms to known']:.3f} |"
                     f" {m['total']:.2f} | {m['p50']:.3f} | {m['p99']:.3f} | {m['scaffold']:.1f} |")
    return "\n".join(lines)


def targets(world: World, results: list[tuple[str, dict[str, Any]]]) -> str:
    by = dict(results)
    base, ours = by["ids known"], by.get("JCBB")
    if ours is None:
        return ""

    def met(ok: bool) -> str:
        return "met" if ok else "NOT met"

    out = []
    if world.truth is None:  # Victoria Park
        out += [f"precision >= 99.5%: {ours['precision']:.2%} -> {met(ours['precision'] >= 0.995)}",
                f"recall >= 98%: {ours['recall']:.2%} -> {met(ours['recall'] >= 0.98)}",
                f"landmarks found 151 ± 5: {ours['found']} -> {met(abs(ours['found'] - 151) <= 5)}",
                f"trajectory within 0.5 m RMS of ids known: {ours['rms to known']:.3f} m -> "
                f"{met(ours['rms to known'] <= 0.5)}",
                f"total <= 2 x ids known: {ours['total']:.2f} s vs {base['total']:.2f} s -> "
                f"{met(ours['total'] <= 2 * base['total'])}",
                f"p99 per step <= 30 ms: {ours['p99']:.2f} ms -> {met(ours['p99'] <= 30)}"]
    else:
        out += [f"false associations <= 1% of sightings: {ours['false']:.2%} -> {met(ours['false'] <= 0.01)}",
                f"duplicates <= 1% of landmarks: {ours['duplicates']:.2%} -> {met(ours['duplicates'] <= 0.01)}",
                f"ATE <= 1.1 x ids known: {ours['ate']:.3f} m vs {base['ate']:.3f} m -> "
                f"{met(ours['ate'] <= 1.1 * base['ate'])}"]
    return "\n".join(f"  {world.name}: {line}" for line in out)


def decision_cost(names: tuple[str, ...] = ("W2", "W3", "W4"), window: int = 200) -> str:
    """p50 per step through the engine at 500, 2,000 and 10,000 landmarks: benchmarks/engine.py's
    W2, W3, W4 sent with ids until ``window`` steps before the end, the last ``window`` steps with every
    id removed (``slam.step``: resolve, then apply), beside the ``window`` steps before them with ids."""
    sys.path.insert(0, str(ROOT / "benchmarks"))
    from engine import WORKLOADS  # type: ignore[import-not-found]  # beside this file, put on the path above

    lines = ["\ndecision cost through the engine against the map's size (the last steps of each workload with "
             f"ids removed, the {window} before them with ids; CPU time per step)",
             "| workload | landmarks | ids known p50 ms | ids removed p50 ms | p99 ms | decided as the ids say |",
             "|---|---|---|---|---|---|"]
    for name in names:
        w = WORKLOADS[name]()
        slam = cast(PointSLAM, create({"model": "point", "world_size": w.world_size, "initial_pose": list(w.start),
                                       "motion_noise": w.motion_noise, "measurement_noise": w.measurement_noise,
                                       "noise_model": w.noise_model}))
        n = len(w.data)
        with_ids: list[float] = []
        without: list[float] = []
        right = seen = 0
        for k, (measurements, motion) in enumerate(w.data):
            raw = {"measurements": measurements, "motion": motion}
            if k < n - 2 * window:
                slam.step(raw)
                continue
            if k >= n - window:
                raw = {"measurements": [[None, *m[1:]] for m in measurements], "motion": motion}
            t = time.process_time()  # CPU time: on a shared machine wall time mostly measures the others
            slam.step(raw)
            (without if k >= n - window else with_ids).append(time.process_time() - t)
        for given, (measurements, _) in zip(slam.associations()[-window:], w.data[-window:], strict=True):
            right += sum(g == str(m[0]) for g, m in zip(given, measurements, strict=True))
            seen += len(measurements)
        lines.append(f"| {name} | {len(slam.landmark_ids):,} | {np.percentile(with_ids, 50) * 1e3:.3f} |"
                     f" {np.percentile(without, 50) * 1e3:.3f} | {np.percentile(without, 99) * 1e3:.3f} |"
                     f" {right / seen:.2%} of {seen} |")
        print(lines[-1], flush=True)
    return "\n".join(lines)


def se2_decision_cost(sizes: tuple[int, ...] = (500, 2_000, 10_000), steps: int = 200, seed: int = 7) -> str:
    """p50 of a step without ids through the SE(2) engine against the map's size, its density (1 landmark
    per 100 m²) and the sensor (8 m all around) fixed: step 0 names every landmark from afar with tiny σ (a
    survey: the map is known well, so its σ bounds are small), then the robot drives 1 m a step through the
    middle of the map, every id null. Timed apart: the decision (``resolve``) and the step's apply."""
    rng = np.random.default_rng(seed)
    lines = ["\nSE(2) decision cost against the map's size (density 1 per 100 m², field 8 m, through the engine)",
             "| landmarks | resolve p50 ms | resolve p99 ms | apply p50 ms | sightings per step (mean) |",
             "|---|---|---|---|---|"]
    for size in sizes:
        side = math.sqrt(size * 100.0)
        points = rng.uniform(-side / 2, side / 2, (size, 2))
        slam = cast(SE2SLAM, create({"model": "se2", "measurement_noise": [0.1, 0.01]}))
        model = SE2Model(slam.settings)
        survey = [[f"m{j}", float(np.hypot(*p)), math.atan2(p[1], p[0]), 1e-3, 1e-6] for j, p in enumerate(points)]
        start = -min(side / 2 - 10.0, steps / 2)
        slam.step({"measurements": survey, "motion": [start, 0.0, 0.0]})
        pose = np.array([start, 0.0])
        resolve, apply, seen_count = [], [], []
        for _ in range(steps):
            d = points - pose
            seen = np.flatnonzero(np.hypot(d[:, 0], d[:, 1]) <= 8.0)
            z = [[None, float(np.hypot(*d[j]) + rng.normal(0, 0.1)), math.atan2(d[j, 1], d[j, 0]) + rng.normal(0, 0.01)]
                 for j in seen]
            motion = [1.0 + rng.normal(0, 0.01), rng.normal(0, 0.01), rng.normal(0, 0.002)]
            step = model.parse_step({"measurements": z, "motion": motion})
            t0 = time.perf_counter()
            [decided] = model.resolve(slam, [step])
            t1 = time.perf_counter()
            slam.apply(decided.step)
            t2 = time.perf_counter()
            resolve.append(t1 - t0)
            apply.append(t2 - t1)
            seen_count.append(len(seen))
            pose = pose + np.array([1.0, 0.0])
        lines.append(f"| {size:,} | {np.percentile(resolve, 50) * 1e3:.2f} | {np.percentile(resolve, 99) * 1e3:.2f} |"
                     f" {np.percentile(apply, 50) * 1e3:.2f} | {np.mean(seen_count):.1f} |")
    return "\n".join(lines)


SEED: list[int] = [3]  # the synthetic worlds' (--seed)
ROWS = {"vp-point": lambda: victoria_park("point"), "vp-se2": lambda: victoria_park("se2"),
        "vp-point-stated": lambda: victoria_park("point", "stated"),
        "vp-se2-stated": lambda: victoria_park("se2", "stated"),
        "synthetic-point": lambda: synthetic("point", SEED[0]), "synthetic-se2": lambda: synthetic("se2", SEED[0])}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--rows", default=",".join([*ROWS, "cost", "cost-se2"]))
    parser.add_argument("--peers", default="jcbb,nn",
                        help="jcbb, nn, and isolated (the point model's decisions from the estimate with ids known, "
                             "each step then applied with the reference ids: the errors without the cascade)")
    parser.add_argument("--worlds", type=Path, default=Path("/tmp/association-worlds"))
    parser.add_argument("--vp-sigma", default=",".join(map(str, VP_SIGMA)),
                        help="Victoria Park's σ (m, rad) in both runs; the issue's is the default")
    parser.add_argument("--gates", default="",
                        help="association_probability,new_landmark_probability (default: the sessions' defaults)")
    parser.add_argument("--seed", type=int, default=SEED[0], help="the synthetic worlds' seed")
    parser.add_argument("--confidence", type=float, default=None,
                        help="association_confidence (default: the sessions' 0.9; 0.5: rivals never contest)")
    args = parser.parse_args()
    VP_SIGMA[:] = [float(v) for v in args.vp_sigma.split(",")]
    if args.gates:
        GATES.update(zip(("association_probability", "new_landmark_probability"),
                         map(float, args.gates.split(",")), strict=True))
    SEED[0] = args.seed
    if args.confidence is not None:
        GATES["association_confidence"] = args.confidence
    peers = args.peers.split(",")
    summary = []
    with threadpool_limits(1):
        for name in args.rows.split(","):
            if name == "cost":
                print(decision_cost(), flush=True)
                continue
            if name == "cost-se2":
                print(se2_decision_cost(), flush=True)
                continue
            world = ROWS[name]()
            if world.truth is not None:
                write(world, args.worlds)
            results = row(world, peers)
            print(show(world, results), flush=True)
            if name in ("vp-point", "vp-se2"):
                base = known(world)
                print(drift(world, base), flush=True)
                if name == "vp-point":
                    print(scatter(world, base), flush=True)
            summary.append(targets(world, results))
    print("\nTargets of issue 21 (JCBB):")
    print("\n".join(s for s in summary if s))


if __name__ == "__main__":
    main()
