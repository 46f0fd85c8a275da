"""The limits that keep one client from exhausting the service, each configurable.

A request over a size limit gets ``413``; one that would pass a quota (poses,
landmarks or sessions) gets ``429``. Both name the limit's variable, and nothing
is stored. Numbers too large to be a world are a ``422`` naming the field: the
model checks them against :attr:`Limits.bounds` as it parses.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from .engine import Bounds, Model
from .engine.interface import Resolved, Step
from .errors import LimitExceeded, QuotaExceeded


@dataclass(frozen=True)
class Limits:
    max_body_bytes: int = 4 * 1024 * 1024  # a request body
    max_measurements: int = 1000  # per step
    max_data_steps: int = 10_000  # per /data request
    max_poses: int = 1_000_000  # per session
    max_landmarks: int = 10_000  # per session
    max_sessions: int = 1000  # per tenant
    max_session_bytes: int = 80 * 1024 * 1024  # a session's engine in memory: 100 sessions in 8 GiB
    max_coordinate: float = 1e9  # |world_size|, |initial_pose|, |dx|, |dy|
    min_noise: float = 1e-6  # so that no weight is large enough to swamp the others
    max_noise: float = 1e6

    def __post_init__(self) -> None:
        for name, value in vars(self).items():
            if not value > 0:
                raise ValueError(f"{name} must be positive, got {value!r}")
        if self.min_noise > self.max_noise:
            raise ValueError(f"min_noise {self.min_noise!r} is above max_noise {self.max_noise!r}")

    @property
    def bounds(self) -> Bounds:
        """What a model may take in a number, with the variables that set it named in messages."""
        return Bounds(self.max_coordinate, self.min_noise, self.max_noise,
                      " (SLAM_MAX_COORDINATE)", " (SLAM_MIN_NOISE, SLAM_MAX_NOISE)")

    def too_large(self, limit: str, what: str, count: int) -> None:
        """413 if ``count`` is over the ``limit`` field."""
        allowed = getattr(self, limit)
        if count > allowed:
            raise LimitExceeded(limit, f"{what}: {count}, above the limit of {allowed}")

    def step(self, model: Model, raw: Mapping[str, Any]) -> Step:
        """The model's parse of ``raw``, within these limits."""
        measurements = raw.get("measurements") if isinstance(raw, Mapping) else None
        if isinstance(measurements, list):  # anything else is refused by the parse
            self.too_large("max_measurements", "measurements in a step", len(measurements))
        return model.parse_step(raw, self.bounds)

    def sessions(self, count: int) -> None:
        """429 if a tenant with ``count`` sessions may not make another."""
        if count >= self.max_sessions:
            raise QuotaExceeded("max_sessions", f"the key's tenant has {count} sessions, the limit")

    def memory(self, bound: int) -> None:
        """429 if a session's engine would hold more than ``max_session_bytes`` after the steps."""
        if bound > self.max_session_bytes:
            raise QuotaExceeded(
                "max_session_bytes",
                f"the session's engine would hold about {bound} bytes, above the limit of {self.max_session_bytes}",
            )

    def growth(self, poses: int, landmarks: int, known: Callable[[str], bool], steps: Sequence[Resolved[Any]]) -> None:
        """429 if appending ``steps`` (resolved: their landmarks as decided) would take a session of ``poses``
        and ``landmarks`` (``known``: whether an id is one of them) past its poses or landmarks."""
        after = poses + len(steps)
        if after > self.max_poses:
            raise QuotaExceeded(
                "max_poses", f"the session would have {after} poses, above the limit of {self.max_poses}"
            )
        ids = set().union(*(step.landmarks for step in steps))
        if landmarks + len(ids) > self.max_landmarks:  # only then is it worth looking at which are new
            after = landmarks + sum(not known(i) for i in ids)
            if after > self.max_landmarks:
                raise QuotaExceeded(
                    "max_landmarks",
                    f"the session would have {after} landmarks, above the limit of {self.max_landmarks}",
                )
