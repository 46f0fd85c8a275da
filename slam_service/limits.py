"""The limits that keep one client from exhausting the service, each configurable.

A request over a size limit gets ``413``; one that would pass a quota (poses,
landmarks or sessions) gets ``429``. Both name the limit's variable, and nothing
is stored. Numbers too large to be a world are a ``422`` naming the field.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Hashable, Sequence

from .engine import InvalidInput, Settings
from .steps import StepBody


class LimitExceeded(Exception):
    """A request that would pass ``limit`` (a field of :class:`Limits`)."""

    def __init__(self, limit: str, status: int, message: str) -> None:
        self.limit = limit
        self.variable = f"SLAM_{limit.upper()}"
        self.status = status
        super().__init__(f"{message} ({self.variable})")


@dataclass(frozen=True)
class Limits:
    max_body_bytes: int = 4 * 1024 * 1024  # a request body
    max_measurements: int = 1000  # per step
    max_data_steps: int = 10_000  # per /data request
    max_poses: int = 1_000_000  # per session
    max_landmarks: int = 10_000  # per session
    max_sessions: int = 1000  # per tenant
    max_coordinate: float = 1e9  # |world_size|, |initial_pose|, |dx|, |dy|
    min_noise: float = 1e-6  # so that no weight is large enough to swamp the others
    max_noise: float = 1e6

    def __post_init__(self) -> None:
        for name, value in vars(self).items():
            if not value > 0:
                raise ValueError(f"{name} must be positive, got {value!r}")
        if self.min_noise > self.max_noise:
            raise ValueError(f"min_noise {self.min_noise!r} is above max_noise {self.max_noise!r}")

    def too_large(self, limit: str, what: str, count: int) -> None:
        """413 if ``count`` is over the ``limit`` field."""
        allowed = getattr(self, limit)
        if count > allowed:
            raise LimitExceeded(limit, 413, f"{what}: {count}, above the limit of {allowed}")

    def step(
        self, settings: Settings, measurements: object, motion: object, motion_noise: object = None
    ) -> StepBody:
        """:meth:`StepBody.parse`, within these limits."""
        if isinstance(measurements, list):  # anything else is refused by the parse
            self.too_large("max_measurements", "measurements in a step", len(measurements))
        body = StepBody.parse(settings, measurements, motion, motion_noise)
        for i, (_, dx, dy, *noise) in enumerate(body.measurements):
            self._coordinate(dx, f"measurements[{i}][1] (dx)")
            self._coordinate(dy, f"measurements[{i}][2] (dy)")
            for value in noise:
                self._noise(value, f"measurements[{i}][3] (noise)")
        self._coordinate(body.motion[0], "motion[0]")
        self._coordinate(body.motion[1], "motion[1]")
        if body.motion_noise is not None:
            self._noise(body.motion_noise, "motion_noise")
        return body

    def settings(self, settings: Settings) -> Settings:
        """``settings`` if their numbers are within these limits."""
        self._coordinate(settings.world_size, "world_size")
        for i, value in enumerate(settings.start):
            self._coordinate(value, f"initial_pose[{i}]")
        self._noise(settings.motion_noise, "motion_noise")
        self._noise(settings.measurement_noise, "measurement_noise")
        return settings

    def sessions(self, count: int) -> None:
        """429 if a tenant with ``count`` sessions may not make another."""
        if count >= self.max_sessions:
            raise LimitExceeded("max_sessions", 429, f"the key's tenant has {count} sessions, the limit")

    def growth(self, poses: int, known: Sequence[Hashable], bodies: Sequence[StepBody]) -> None:
        """429 if appending ``bodies`` would take a session of ``poses`` past its poses or landmarks."""
        after = poses + len(bodies)
        if after > self.max_poses:
            raise LimitExceeded(
                "max_poses", 429, f"the session would have {after} poses, above the limit of {self.max_poses}"
            )
        ids = {m[0] for body in bodies for m in body.measurements}
        if len(known) + len(ids) > self.max_landmarks:  # only then is it worth looking at which are new
            after = len(known) + len(ids.difference(known))
            if after > self.max_landmarks:
                raise LimitExceeded(
                    "max_landmarks", 429,
                    f"the session would have {after} landmarks, above the limit of {self.max_landmarks}",
                )

    def _coordinate(self, value: float, field: str) -> None:
        if abs(value) > self.max_coordinate:
            raise InvalidInput(
                f"{field} must be at most {self.max_coordinate:g} in magnitude (SLAM_MAX_COORDINATE), got {value!r}"
            )

    def _noise(self, value: float, field: str) -> None:
        if not self.min_noise <= value <= self.max_noise:
            raise InvalidInput(
                f"{field} must be between {self.min_noise:g} and {self.max_noise:g} "
                f"(SLAM_MIN_NOISE, SLAM_MAX_NOISE), got {value!r}"
            )
