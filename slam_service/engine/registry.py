"""The models, by the name a session's settings give in ``"model"``.

``"point"`` (the default) is the notebook's; ``"se2"`` has poses with a heading.

>>> slam = create({"world_size": 100.0, "motion_noise": 2.0, "measurement_noise": 2.0})
>>> slam.step({"measurements": [[1, 19.46, 23.84]], "motion": [-12.26, -15.80]})
(37.74, 34.2)
>>> sorted(slam.landmarks())
['1']
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from ..errors import InvalidInput
from .interface import SLAM, Model
from .point.model import PointModel
from .se2.model import SE2Model
from .validation import UNBOUNDED, Bounds

SERVICE_FIELDS = ("name",)  # settings of a session that belong to the service, not to the model
MODELS: dict[str, Any] = {"point": PointModel, "se2": SE2Model}


def parse_settings(raw: object, bounds: Bounds = UNBOUNDED) -> Model:
    """The model a session's settings choose, with those settings checked (InvalidInput names the field)."""
    if not isinstance(raw, Mapping):
        raise InvalidInput(f"settings must be an object, got {raw!r}")
    name = raw.get("model", "point")
    if not isinstance(name, str) or name not in MODELS:
        raise InvalidInput(f"model must be one of {', '.join(MODELS)}, got {name!r}")
    fields = {k: v for k, v in raw.items() if k != "model" and k not in SERVICE_FIELDS}
    model: Model = MODELS[name].parse(fields, bounds)
    return model


def create(settings: Mapping[str, Any]) -> SLAM:
    """An engine for the settings that ``POST /sessions`` takes."""
    return parse_settings(settings).new()
