"""The service's settings: defaults, then the environment (SLAM_*), then flags."""

from __future__ import annotations

import os
from dataclasses import dataclass, fields
from typing import Mapping

from .store.sqlite import SYNC_MODES


class ConfigError(ValueError):
    """A setting that cannot be used; the message names the variable."""


@dataclass(frozen=True)
class Config:
    host: str = "127.0.0.1"
    port: int = 8000
    db: str = "slam.db"
    sync: str = "normal"  # "full": fsync every step before answering
    information_limit: int = 200  # poses + landmarks above which /information answers 413
    access_log: bool = False  # one log line per request costs more than a step does

    def __post_init__(self) -> None:
        if self.sync not in SYNC_MODES:
            raise ConfigError(f"sync (SLAM_SYNC) must be one of {', '.join(SYNC_MODES)}, got {self.sync!r}")
        if not 0 <= self.port <= 65535:
            raise ConfigError(f"port (SLAM_PORT) must be in 0..65535, got {self.port}")
        if self.information_limit < 1:
            raise ConfigError(
                f"information_limit (SLAM_INFORMATION_LIMIT) must be positive, got {self.information_limit}"
            )

    @classmethod
    def from_env(cls, environ: Mapping[str, str] = os.environ, **overrides: object) -> Config:
        """Settings from ``SLAM_<NAME>`` variables; ``overrides`` that are not None win."""
        values: dict[str, object] = {}
        for field in fields(cls):
            raw = environ.get(f"SLAM_{field.name.upper()}")
            if raw is not None:
                values[field.name] = _convert(field.name, field.type, raw)
        values.update({k: v for k, v in overrides.items() if v is not None})
        return cls(**values)  # type: ignore[arg-type]


def _convert(name: str, kind: object, raw: str) -> object:
    env = f"SLAM_{name.upper()}"
    if kind in (int, "int"):
        try:
            return int(raw)
        except ValueError:
            raise ConfigError(f"{env} must be an integer, got {raw!r}") from None
    if kind in (bool, "bool"):
        if raw.lower() in ("1", "true", "yes", "on"):
            return True
        if raw.lower() in ("0", "false", "no", "off", ""):
            return False
        raise ConfigError(f"{env} must be true or false, got {raw!r}")
    return raw
