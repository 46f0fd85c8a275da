"""Simulated robots, seeded and reproducible: the course notebook's, and one with a heading.

The notebook's: a point robot in the square world [0, world_size]², starting at
its centre. Noise is uniform in [-noise, noise). A measurement is *landmark minus
robot* (the notebook's own ``sense()`` had the sign flipped; this one does not).

The SE(2) robot (:func:`make_se2_data`): a unicycle with a forward speed and a
turn rate in the same square world, with Gaussian noise of the sigmas its session
is told (so the estimator's model is the truth's): odometry p_k⁻¹ ∘ p_{k+1},
range and bearing to the landmarks in its field of view, loop closures
p_j⁻¹ ∘ p_k where it passes near an earlier pose j.
"""

from __future__ import annotations

import math
import random
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .pose2 import Pose, between, compose, wrap

Measurement = list[Any]  # [landmark index, dx, dy]
Step = list[Any]  # [[measurement, ...], [dx, dy]]


@dataclass
class Robot:
    world_size: float = 100.0
    measurement_range: float = 30.0
    motion_noise: float = 1.0
    measurement_noise: float = 1.0
    rng: random.Random = field(default_factory=random.Random)

    def __post_init__(self) -> None:
        self.x = self.world_size / 2.0
        self.y = self.world_size / 2.0
        self.landmarks: list[list[int]] = []

    def rand(self) -> float:
        """Uniform in [-1, 1), as the notebook's ``rand()``."""
        return self.rng.random() * 2.0 - 1.0

    def move(self, dx: float, dy: float) -> bool:
        """Move by (dx, dy) plus noise; refuse (and stay) if that leaves the world."""
        x = self.x + dx + self.rand() * self.motion_noise
        y = self.y + dy + self.rand() * self.motion_noise
        if not (0.0 <= x <= self.world_size and 0.0 <= y <= self.world_size):
            return False
        self.x, self.y = x, y
        return True

    def make_landmarks(self, num_landmarks: int) -> None:
        self.landmarks = [
            [round(self.rng.random() * self.world_size), round(self.rng.random() * self.world_size)]
            for _ in range(num_landmarks)
        ]

    def sense(self) -> list[Measurement]:
        """Every landmark inside the square window, tested after the noise is added."""
        seen = []
        for i, (lx, ly) in enumerate(self.landmarks):
            dx = lx - self.x + self.rand() * self.measurement_noise
            dy = ly - self.y + self.rand() * self.measurement_noise
            if abs(dx) < self.measurement_range and abs(dy) < self.measurement_range:
                seen.append([i, dx, dy])
        return seen


@dataclass
class World:
    """A simulated run: the notebook's ``data`` list and the ground truth behind it."""

    data: list[Step]
    landmarks: list[list[int]]
    poses: list[tuple[float, float]]  # true poses p_0 .. p_N-1, len(data) + 1 of them
    world_size: float


def make_data(
    N: int = 20,
    num_landmarks: int = 5,
    world_size: float = 100.0,
    measurement_range: float = 50.0,
    motion_noise: float = 2.0,
    measurement_noise: float = 2.0,
    distance: float = 20.0,
    seed: int | None = 0,
    max_tries: int = 1000,
) -> World:
    """The notebook's ``make_data``: N - 1 sense-then-move steps describing N poses.

    Starts over (new robot, new landmarks) until every landmark has been seen once;
    the notebook loops forever when that cannot happen (N = 1, a tiny range), so
    this gives up after ``max_tries`` worlds with a ValueError.
    """
    if N < 1:
        raise ValueError(f"N must be at least 1, got {N}")
    # From any point the farthest corner is at least half the diagonal away, so a
    # shorter step always has some heading that stays inside; a longer one may not.
    if not 0.0 <= distance < world_size / math.sqrt(2.0):
        raise ValueError(f"distance must be in [0, world_size/sqrt(2)), got {distance}")
    rng = random.Random(seed)
    for _ in range(max_tries):
        robot = Robot(world_size, measurement_range, motion_noise, measurement_noise, rng)
        robot.make_landmarks(num_landmarks)
        seen = [False] * num_landmarks
        heading = rng.random() * 2.0 * math.pi
        dx, dy = math.cos(heading) * distance, math.sin(heading) * distance
        data: list[Step] = []
        poses = [(robot.x, robot.y)]
        for _ in range(N - 1):
            measurements = robot.sense()
            for i, _, _ in measurements:
                seen[i] = True
            while not robot.move(dx, dy):
                heading = rng.random() * 2.0 * math.pi
                dx, dy = math.cos(heading) * distance, math.sin(heading) * distance
            data.append([measurements, [dx, dy]])
            poses.append((robot.x, robot.y))
        if all(seen):
            return World(data, robot.landmarks, poses, world_size)
    raise ValueError(
        f"no world in {max_tries} tries had every landmark seen: take more steps or a longer range"
    )


Point = tuple[float, float]
SE2_PRIOR_NOISE = (1e-3, 1e-3, 1e-3)  # pose 0 held at the true start: fixes the gauge, and ATE needs no alignment


def arc(forward: float, turn: float) -> Pose:
    """The unicycle's motion in its own frame over one step: ``forward`` along a circular
    arc that turns by ``turn`` radians (a straight line when ``turn`` is 0)."""
    if abs(turn) < 1e-9:  # the limit of the formulas below
        return (forward, forward * turn / 2.0, turn)
    return (forward * math.sin(turn) / turn, forward * (1.0 - math.cos(turn)) / turn, turn)


def gaussian(rng: random.Random, sigmas: Sequence[float]) -> list[float]:
    return [rng.gauss(0.0, s) for s in sigmas]


def noisy_pose(rng: random.Random, pose: Pose, sigmas: Sequence[float]) -> list[float]:
    """A relative pose as a sensor reports it: each component plus its own Gaussian noise."""
    nx, ny, nt = gaussian(rng, sigmas)
    return [pose[0] + nx, pose[1] + ny, wrap(pose[2] + nt)]


@dataclass
class SE2Robot:
    """A robot with a heading in [0, world_size]², driven one step at a time.

    It steers by itself: a random turn rate while the way ahead is clear, the
    sharpest turn towards the centre of the world when a point ``lookahead``
    ahead would be outside it."""

    pose: Pose
    world_size: float
    speed: float  # metres a step
    max_turn: float  # radians a step
    rng: random.Random

    @property
    def lookahead(self) -> float:
        """Two turning circles and a step: room to turn around before a wall."""
        return 2.0 * self.speed / self.max_turn + self.speed

    def steer(self) -> float:
        """This step's turn (radians)."""
        x, y, heading = self.pose
        ax, ay = x + self.lookahead * math.cos(heading), y + self.lookahead * math.sin(heading)
        if 0.0 <= ax <= self.world_size and 0.0 <= ay <= self.world_size:
            return max(-self.max_turn, min(self.max_turn, self.rng.gauss(0.0, self.max_turn / 4.0)))
        centre = self.world_size / 2.0
        towards = wrap(math.atan2(centre - y, centre - x) - heading)
        return max(-self.max_turn, min(self.max_turn, towards))

    def move(self) -> Pose:
        """Drive one step (the true motion); the new true pose."""
        self.pose = compose(self.pose, arc(self.speed, self.steer()))
        return self.pose


@dataclass(frozen=True)
class RangeBearingSensor:
    """Sees the landmarks within ``max_range`` and ``field_of_view`` (the full angle,
    centred on the heading); reports [id, range, bearing] with Gaussian noise, the
    bearing counter-clockwise from the heading, wrapped to (-π, π]."""

    max_range: float
    field_of_view: float
    noise: tuple[float, float]  # σrange, σbearing

    def sense(self, pose: Pose, landmarks: dict[int, Point], rng: random.Random) -> list[list[float]]:
        readings: list[list[float]] = []
        for ident, (lx, ly) in landmarks.items():
            x, y, _ = between(pose, (lx, ly, 0.0))  # the landmark in the robot's frame
            distance, bearing = math.hypot(x, y), math.atan2(y, x)
            if distance > self.max_range or abs(bearing) > self.field_of_view / 2.0:
                continue
            sr, sb = self.noise
            measured = distance + rng.gauss(0.0, sr)
            noisy_bearing = wrap(bearing + rng.gauss(0.0, sb))
            if measured > 0.0:  # a return from behind the sensor is no return (some 1e-7 of them)
                readings.append([ident, measured, noisy_bearing])
        return readings


@dataclass(frozen=True)
class SE2World:
    """A simulated SE(2) run: step bodies as the service takes them, and the truth."""

    steps: list[dict[str, Any]]  # {"measurements", "loop_closures", "motion"}, without seq
    poses: list[Pose]  # true poses p_0 .. p_N, len(steps) + 1 of them
    landmarks: dict[int, Point]
    false_loop_closures: list[tuple[int, int]]  # (j, k) of the loop closures that are not true
    settings: dict[str, Any]  # the body of POST /sessions, with the true sigmas


def nearest_earlier(positions: np.ndarray, k: int, radius: float, skip: int) -> int | None:
    """The earlier pose j ≤ k - skip nearest to pose k (the lowest j of a tie), if one is
    within ``radius``; ``positions`` holds the true (x, y) of poses 0..k at least."""
    if k < skip:
        return None
    distances = np.hypot(*(positions[: k - skip + 1] - positions[k]).T)
    j = int(np.argmin(distances))
    return j if distances[j] <= radius else None


def make_se2_data(
    steps: int = 500,
    num_landmarks: int = 30,
    world_size: float = 100.0,
    *,
    speed: float = 2.0,
    max_turn: float = 0.3,
    sensor_range: float = 20.0,
    field_of_view: float = math.pi,
    motion_noise: tuple[float, float, float] = (0.05, 0.05, 0.01),
    measurement_noise: tuple[float, float] = (0.2, 0.02),
    loop_closure_noise: tuple[float, float, float] = (0.1, 0.1, 0.01),
    loop_closure_radius: float = 3.0,
    loop_closure_skip: int = 20,
    false_loop_closures: float = 0.0,
    seed: int | None = 0,
) -> SE2World:
    """A run of ``steps`` sense-then-move steps, a pure function of its arguments.

    Step k senses at pose k (landmarks; a loop closure to the nearest earlier pose
    j ≤ k - ``loop_closure_skip`` within ``loop_closure_radius``, if any), then
    moves: ``motion`` is p_k⁻¹ ∘ p_{k+1} plus noise. With ``false_loop_closures``
    = f, round(f n) false ones are added for the n true ones (see
    :func:`_false_loop_closures`), each sent with the step of its later pose, drawn
    after the run so that the true data is the same whatever f.
    """
    if steps < 0 or num_landmarks < 0:
        raise ValueError("steps and landmarks must not be negative")
    if loop_closure_skip < 1:
        raise ValueError(
            f"loop closures skip at least the pose itself: loop_closure_skip >= 1, got {loop_closure_skip}"
        )
    if not 0.0 <= false_loop_closures < math.inf:
        raise ValueError(f"the share of false loop closures must be finite and not negative, got {false_loop_closures}")
    rng = random.Random(seed)
    landmarks = {i: (rng.uniform(0.0, world_size), rng.uniform(0.0, world_size)) for i in range(num_landmarks)}
    centre = world_size / 2.0
    robot = SE2Robot((centre, centre, rng.uniform(-math.pi, math.pi)), world_size, speed, max_turn, rng)
    if robot.lookahead > world_size / 2.0:
        raise ValueError(f"the world must be wider than 2 x {robot.lookahead:g} "
                         "(two turning circles and a step) for the robot to turn in it")
    sensor = RangeBearingSensor(sensor_range, field_of_view, measurement_noise)
    poses: list[Pose] = [robot.pose]
    bodies: list[dict[str, Any]] = []
    positions = np.empty((steps + 1, 2))
    positions[0] = robot.pose[:2]
    for k in range(steps):
        j = nearest_earlier(positions, k, loop_closure_radius, loop_closure_skip)
        closures = [] if j is None else [[j, *noisy_pose(rng, between(poses[j], poses[k]), loop_closure_noise)]]
        measurements = sensor.sense(poses[k], landmarks, rng)
        poses.append(robot.move())
        positions[k + 1] = poses[-1][:2]
        bodies.append({"measurements": measurements, "loop_closures": closures,
                       "motion": noisy_pose(rng, between(poses[k], poses[k + 1]), motion_noise)})
    taken = {(c[0], k) for k, b in enumerate(bodies) for c in b["loop_closures"]}
    false = _false_loop_closures(round(false_loop_closures * len(taken)), poses, taken, rng)
    for j, k, relative in false:
        bodies[k]["loop_closures"].append([j, *relative])
    settings = {"model": "se2", "initial_pose": list(poses[0]), "motion_noise": list(motion_noise),
                "measurement_noise": list(measurement_noise), "loop_closure_noise": list(loop_closure_noise),
                "prior_noise": list(SE2_PRIOR_NOISE), "world_size": world_size}
    return SE2World(bodies, poses, landmarks, sorted((j, k) for j, k, _ in false), settings)


FALSE_CLOSURE_SIGMAS = (0.3, 0.3, math.radians(10.0))  # a made-up closure's measurement: near identity


def _false_loop_closures(
    count: int, poses: Sequence[Pose], taken: set[tuple[int, int]], rng: random.Random
) -> list[tuple[int, int, list[float]]]:
    """``count`` made-up loop closures (j, k, relative pose), as vertigo's ``random`` policy makes them: k
    uniform over the steps, j uniform over the older poses not adjacent to k (0..k-2), the relative pose near
    identity (x, y ~ N(0, 0.3 m), θ ~ N(0, 10°)): a place recognizer saying "here again" of the wrong place.
    No (j, k) twice, nor one a true closure has."""
    steps = len(poses) - 1
    made: list[tuple[int, int, list[float]]] = []
    seen = {(j, k) for j, k in taken if j <= k - 2}
    room = max(0, steps - 2) * max(0, steps - 1) // 2 - len(seen)  # pairs 0 <= j <= k - 2, 2 <= k < steps
    if count > room:
        raise ValueError(f"{count} false loop closures asked, but the run has room for {room}")
    while len(made) < count:
        k = rng.randrange(2, steps)
        j = rng.randrange(0, k - 1)
        if (j, k) in seen:
            continue
        seen.add((j, k))
        made.append((j, k, [rng.gauss(0.0, s) for s in FALSE_CLOSURE_SIGMAS]))
    return made
