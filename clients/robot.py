"""The course notebook's simulated robot, seeded and reproducible.

A point robot in the square world [0, world_size]², starting at its centre.
Noise is uniform in [-noise, noise). A measurement is *landmark minus robot*
(the notebook's own ``sense()`` had the sign flipped; this one does not).
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass, field

Measurement = list  # [landmark index, dx, dy]
Step = list  # [[measurement, ...], [dx, dy]]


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
