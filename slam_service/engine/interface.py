"""One interface for every model: what the service (and a Python user) talks to.

A model is chosen by the settings' ``"model"`` (``"point"``, the default: the
notebook's; ``"se2"``: poses with a heading). Its :class:`Model` parses the
settings once, then each step once, into typed values; its :class:`SLAM` takes
those typed steps and answers with estimates.

>>> slam = create({"world_size": 100.0, "motion_noise": 2.0, "measurement_noise": 2.0})
>>> slam.step({"measurements": [[1, 19.46, 23.84]], "motion": [-12.26, -15.80]})
(37.74, 34.2)
>>> sorted(slam.landmarks())
['1']
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from typing import Any, Protocol

import numpy as np

from ..errors import InvalidInput
from .model import UNBOUNDED, Bounds

SERVICE_FIELDS = ("name",)  # settings of a session that belong to the service, not to the model


class Step(Protocol):
    """A typed step: validated, normalized, comparable."""

    @property
    def landmarks(self) -> set[str]:
        """The landmark ids it sights."""

    def to_json(self) -> str:
        """Its canonical JSON text; the model's ``decode_step`` gives back an equal step."""


class SLAM(Protocol):
    """A session's engine: typed steps in, estimates out. Deterministic: the same steps give the same floats."""

    @property
    def steps(self) -> int: ...

    @property
    def landmark_ids(self) -> Sequence[str]:
        """In the order of first sighting."""

    def apply(self, step: Any) -> tuple[float, ...]:
        """Apply step k (what was sensed at p_k, then the motion to p_{k+1}); the newest pose p_{k+1}."""

    def step(self, raw: Mapping[str, Any]) -> tuple[float, ...]:
        """``apply`` of the step as ``POST /steps`` takes it (without ``seq``)."""

    def poses(self) -> np.ndarray:
        """Every pose, in step order: shape (steps + 1, 2) for points, (steps + 1, 3) for SE(2)."""

    def landmarks(self, ids: Iterable[str] | None = None) -> dict[str, tuple[float, float]]:
        """Every landmark's estimate, or just those of ``ids`` (ids it has sighted)."""

    def pose_covariance(self) -> np.ndarray:
        """The newest pose's marginal covariance."""

    def landmark_covariances(self) -> dict[str, np.ndarray]:
        """Each landmark's 2x2 marginal covariance."""

    def loop_closures(self) -> list[tuple[int, int]]:
        """(j, k) for every loop closure, pose j to pose k."""

    def nbytes(self, steps: Sequence[Any] = ()) -> int:
        """About how many bytes the engine holds; with parsed ``steps``, at most what it would hold after them."""


class Model(Protocol):
    """A model with its settings fixed: parses steps, makes engines."""

    name: str
    closes_loops: bool  # whether its steps may carry loop closures (pose to pose)

    def to_dict(self) -> dict[str, Any]:
        """The settings, canonical and JSON-able, ``"model"`` included; :func:`parse_settings` takes them back."""

    def parse_step(self, raw: Mapping[str, Any], bounds: Bounds = UNBOUNDED) -> Step:
        """A step as ``POST /steps`` takes it (without ``seq``): InvalidInput names the field."""

    def decode_step(self, text: str) -> Step:
        """A step from its stored ``to_json`` text."""

    def check(self, step: Step, k: int) -> None:
        """InvalidInput unless ``step`` can be step ``k`` of a session (a loop closure to an earlier pose)."""

    def new(self) -> SLAM:
        """An engine with no step yet."""


def models() -> dict[str, type]:
    from .point import PointModel
    from .se2.model import SE2Model

    return {"point": PointModel, "se2": SE2Model}


def parse_settings(raw: object, bounds: Bounds = UNBOUNDED) -> Model:
    """The model a session's settings choose, with those settings checked (InvalidInput names the field)."""
    if not isinstance(raw, Mapping):
        raise InvalidInput(f"settings must be an object, got {raw!r}")
    known = models()
    name = raw.get("model", "point")
    if not isinstance(name, str) or name not in known:
        raise InvalidInput(f"model must be one of {', '.join(known)}, got {name!r}")
    fields = {k: v for k, v in raw.items() if k != "model" and k not in SERVICE_FIELDS}
    return known[name].parse(fields, bounds)  # type: ignore[attr-defined]


def create(settings: Mapping[str, Any]) -> SLAM:
    """An engine for the settings that ``POST /sessions`` takes."""
    return parse_settings(settings).new()


def step_fields(raw: object, allowed: Sequence[str], required: Sequence[str]) -> Mapping[str, Any]:
    """``raw`` as a step object: a mapping with only ``allowed`` keys and every ``required`` one."""
    if not isinstance(raw, Mapping):
        raise InvalidInput(f"a step must be an object, got {raw!r}")
    for key in raw:
        if key not in allowed:
            raise InvalidInput(f"{key} is not a field of a step (it takes {', '.join(allowed)})")
    for key in required:
        if key not in raw:
            raise InvalidInput(f"{key} is required")
    return raw
