"""The service's settings: defaults, then the environment (SLAM_*), then flags.

Each field, and each field of :class:`Limits`, is read from ``SLAM_<FIELD>``.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass, field, fields

from .access import BadKeys, Keys
from .limits import Limits
from .store import SYNC_MODES


class ConfigError(ValueError):
    """A setting that cannot be used; the message names the variable."""


@dataclass(frozen=True)
class Config:
    host: str = "127.0.0.1"
    port: int = 8000
    db: str = "slam.db"  # a SQLite file, or a postgresql:// URL
    sync: str = "normal"  # "full": fsync every step before answering
    information_limit: int = 200  # poses + landmarks above which /information answers 413
    access_log: bool = True  # one JSON line per request on stderr; off saves one write and about 5 µs a request
    # "tenant:secret,...", never shown; unset or empty: open; blanks alone are refused (a typo must not open it)
    api_keys: str = field(default="", repr=False)
    allow_open: bool = False  # without keys, listen beyond loopback all the same
    lock_timeout: float = 10.0  # seconds a request waits for a busy session before a 503
    body_timeout: float = 30.0  # seconds a request's body may take to arrive before a 408
    max_connections: int = 1000  # open at once; uvicorn answers 503 beyond (within a 1024-descriptor ulimit)
    max_streams: int = 100  # WebSockets a tenant may have open at once
    max_in_flight: int = 64  # steps of a stream read ahead of their answers; past it, reading waits
    snapshot_every: int = 1000  # steps between snapshots of a session's engine, so that a rebuild replays a tail
    engine_memory: int = 8 * 1024**3  # bytes of engines held in memory; past it the least recently used are dropped
    limits: Limits = field(default_factory=Limits)

    def __post_init__(self) -> None:
        if self.sync not in SYNC_MODES:
            raise ConfigError(f"sync (SLAM_SYNC) must be one of {', '.join(SYNC_MODES)}, got {self.sync!r}")
        if not 0 <= self.port <= 65535:
            raise ConfigError(f"port (SLAM_PORT) must be in 0..65535, got {self.port}")
        if self.information_limit < 1:
            raise ConfigError(
                f"information_limit (SLAM_INFORMATION_LIMIT) must be positive, got {self.information_limit}"
            )
        for name in ("lock_timeout", "body_timeout", "max_connections", "snapshot_every", "engine_memory",
                     "max_streams", "max_in_flight"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"{name} (SLAM_{name.upper()}) must be positive, got {getattr(self, name)}")
        _ = self.keys  # refuse unreadable keys at start, not at the first request

    @property
    def keys(self) -> Keys:
        if not self.api_keys:
            return Keys()
        try:
            return Keys.parse(self.api_keys)
        except BadKeys as error:
            raise ConfigError(f"SLAM_API_KEYS: {error}") from None

    @classmethod
    def from_env(cls, environ: Mapping[str, str] = os.environ, **overrides: object) -> Config:
        """Settings from ``SLAM_<NAME>`` variables; ``overrides`` that are not None win."""
        values = _read(cls, environ)
        values.pop("limits", None)
        limits = _read(Limits, environ)
        try:
            values["limits"] = Limits(**limits)  # type: ignore[arg-type]
        except ValueError as error:
            name = str(error).split()[0]
            raise ConfigError(f"SLAM_{name.upper()}: {error}") from None
        values.update({k: v for k, v in overrides.items() if v is not None})
        return cls(**values)  # type: ignore[arg-type]


def _read(kind: type, environ: Mapping[str, str]) -> dict[str, object]:
    """The fields of ``kind`` that ``SLAM_<FIELD>`` variables set."""
    values: dict[str, object] = {}
    for each in fields(kind):
        raw = environ.get(f"SLAM_{each.name.upper()}")
        if raw is not None:
            values[each.name] = _convert(each.name, each.type, raw)
    return values


def _convert(name: str, kind: object, raw: str) -> object:
    env = f"SLAM_{name.upper()}"
    if kind in (int, "int"):
        try:
            return int(raw)
        except ValueError:
            raise ConfigError(f"{env} must be an integer, got {raw!r}") from None
    if kind in (float, "float"):
        try:
            return float(raw)
        except ValueError:
            raise ConfigError(f"{env} must be a number, got {raw!r}") from None
    if kind in (bool, "bool"):
        if raw.lower() in ("1", "true", "yes", "on"):
            return True
        if raw.lower() in ("0", "false", "no", "off", ""):
            return False
        raise ConfigError(f"{env} must be true or false, got {raw!r}")
    return raw
