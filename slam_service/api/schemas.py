"""The wire format: request and response bodies as the OpenAPI page shows them.

Requests are checked here only for their shape; every value inside a step or a
session's settings is checked by the engine's own rules (one set of rules and
messages for every entry point), so the step fields accept any JSON here.
"""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field

from ..engine.model import MAX_LANDMARK_ID
from ..limits import Limits
from .errors import ALL_CODES

Pair = list[float]

STEP_EXAMPLE = {"seq": 0, "measurements": [[1, 19.46, 23.84], [2, -13.20, 11.71]], "motion": [-12.26, -15.80]}
DATA_EXAMPLE = [
    [[[1, 19.46, 23.84], [2, -13.20, 11.71]], [-12.26, -15.80]],
    [[[1, 31.50, 39.10]], [-12.26, -15.80]],
]


# What the engine and the limits accept, written out for the document (the default
# limits; SLAM_MAX_* may set others). They check it, not pydantic: one set of
# messages for every entry point.
_LIMITS = Limits()
COORDINATE = {"type": "number", "minimum": -_LIMITS.max_coordinate, "maximum": _LIMITS.max_coordinate}
NOISE = {"type": "number", "minimum": _LIMITS.min_noise, "maximum": _LIMITS.max_noise}
XY = {"type": "array", "prefixItems": [COORDINATE, COORDINATE], "minItems": 2, "maxItems": 2}
LANDMARK_ID = {"anyOf": [{"type": "integer"}, {"type": "string", "minLength": 1, "maxLength": MAX_LANDMARK_ID}]}
MEASUREMENT = {
    "type": "array", "prefixItems": [LANDMARK_ID, COORDINATE, COORDINATE, NOISE], "minItems": 3, "maxItems": 4
}
MEASUREMENTS = {"type": "array", "items": MEASUREMENT, "maxItems": _LIMITS.max_measurements}


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")  # a misspelt field is an error, not a silent default


class SessionIn(Strict):
    model: Literal["point"] = Field("point", description="the notebook's model: points, world-frame (dx, dy)")
    world_size: Any = Field(
        100.0, description="side of the square world; p0 defaults to its centre",
        json_schema_extra={"type": "number", "exclusiveMinimum": 0, "maximum": _LIMITS.max_coordinate},
    )
    motion_noise: Any = Field(2.0, description="noise of a motion unless the step gives its own", json_schema_extra=NOISE)
    measurement_noise: Any = Field(
        2.0, description="noise of a sighting unless it gives its own", json_schema_extra=NOISE
    )
    noise_model: Any = Field(
        "seed", description='"seed": weight 1/noise (the notebook); "gaussian": 1/σ²',
        json_schema_extra={"enum": ["seed", "gaussian"]},
    )
    initial_pose: Any = Field(
        None, description="[x, y] of p0, pinned with weight 1", json_schema_extra={"anyOf": [XY, {"type": "null"}]}
    )
    name: str | None = Field(None, max_length=200)

    model_config = ConfigDict(
        json_schema_extra={"examples": [{"world_size": 100.0, "motion_noise": 2.0, "measurement_noise": 2.0}]}
    )


class StepIn(Strict):
    # strict: "1" or true as a seq is a client's mistake, not step 1
    seq: int | None = Field(None, ge=0, strict=True, description="the step's index from 0; omit to append")
    measurements: Any = Field(
        description="[[landmark_id, dx, dy], ...] sensed at the current pose, landmark minus robot; "
        "an optional fourth element is that sighting's own noise",
        json_schema_extra=MEASUREMENTS,
    )
    motion: Any = Field(description="[dx, dy], the move from the current pose to the next", json_schema_extra=XY)
    motion_noise: Any = Field(
        None, description="this motion's own noise", json_schema_extra={"anyOf": [NOISE, {"type": "null"}]}
    )

    model_config = ConfigDict(json_schema_extra={"examples": [STEP_EXAMPLE]})


class Counts(BaseModel):
    steps: int
    poses: int
    landmarks: int


class SessionOut(BaseModel):
    id: str
    name: str | None
    created_at: float
    model: Literal["point"]
    world_size: float
    motion_noise: float
    measurement_noise: float
    noise_model: str
    initial_pose: Pair


class SessionDetail(SessionOut):
    counts: Counts


class StepOut(BaseModel):
    seq: int
    pose: Pair = Field(description="the newest pose, the one this step's motion created")
    landmarks: dict[str, Pair]
    poses: list[Pair] | None = Field(None, description="the whole trajectory, with ?include=poses")


class CovarianceOut(BaseModel):
    pose: list[Pair] = Field(description="the newest pose's 2x2 marginal covariance")
    landmarks: dict[str, list[Pair]] = Field(description="each landmark's 2x2 marginal covariance")


class EstimateOut(BaseModel):
    steps: int
    poses: list[Pair]
    landmarks: dict[str, Pair]
    covariance: CovarianceOut | None = Field(None, description="with ?covariance=true")


class InformationOut(BaseModel):
    omega: list[list[float]] = Field(description="Ω, dense, x0, y0, x1, y1, ..., then landmarks")
    xi: list[float]
    landmark_ids: list[str] = Field(description="the landmarks' order in Ω and ξ")


class Problem(BaseModel):
    detail: str = Field(description="what went wrong, for people: it names the field or the limit")
    code: str = Field(description="what went wrong, for programs: stable across releases", json_schema_extra={"enum": ALL_CODES})


class Limited(Problem):
    limit: str = Field(description="the variable that sets the limit, e.g. SLAM_MAX_MEASUREMENTS")


class Conflict(Problem):
    seq: int
    expected_seq: int


class Health(BaseModel):
    status: str
    version: str
