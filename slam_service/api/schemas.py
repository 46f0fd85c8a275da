"""The wire format: request and response bodies as the OpenAPI page shows them.

Requests are checked here only for their shape; every value inside a step or a
session's settings is checked by the engine's own rules (one set of rules and
messages for every entry point), so the step fields accept any JSON here.
"""

from __future__ import annotations

import json
import math
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Discriminator, Field, Tag, ValidationError

from ..engine.validation import MAX_LANDMARK_ID
from ..limits import Limits
from ..sessions import Landmarks
from .errors import ALL_CODES

Pair = list[float]
Pose = list[float]  # [x, y] (point) or [x, y, θ] (SE(2))

JsonSchema = dict[str, Any]  # a piece of the OpenAPI document, as pydantic's json_schema_extra takes it
STEP_EXAMPLE: JsonSchema = {
    "seq": 0, "measurements": [[1, 19.46, 23.84], [2, -13.20, 11.71]], "motion": [-12.26, -15.80]
}
SE2_STEP_EXAMPLE: JsonSchema = {
    "seq": 0, "measurements": [[7, 12.1, 0.42]], "loop_closures": [], "motion": [1.0, 0.0, 0.05]
}
DATA_EXAMPLE = [
    [[[1, 19.46, 23.84], [2, -13.20, 11.71]], [-12.26, -15.80]],
    [[[1, 31.50, 39.10]], [-12.26, -15.80]],
]
SESSION_EXAMPLE: JsonSchema = {"world_size": 100.0, "motion_noise": 2.0, "measurement_noise": 2.0}
SE2_SESSION_EXAMPLE: JsonSchema = {"model": "se2", "motion_noise": [0.1, 0.1, 0.02], "measurement_noise": [0.5, 0.05]}


# What the engine and the limits accept, written out for the document (the default
# limits; SLAM_MAX_* may set others). They check it, not pydantic: one set of
# messages for every entry point.
_LIMITS = Limits()
COORDINATE: JsonSchema = {"type": "number", "minimum": -_LIMITS.max_coordinate, "maximum": _LIMITS.max_coordinate}
NOISE: JsonSchema = {"type": "number", "minimum": _LIMITS.min_noise, "maximum": _LIMITS.max_noise}
ANGLE: JsonSchema = {"type": "number", "description": "radians, any finite value (wrapped to (-π, π])"}
INDEX: JsonSchema = {"type": "integer", "minimum": 0}


def _tuple(*items: dict[str, Any]) -> dict[str, Any]:
    return {"type": "array", "prefixItems": list(items), "minItems": len(items), "maxItems": len(items)}


XY: JsonSchema = _tuple(COORDINATE, COORDINATE)
XYT: JsonSchema = _tuple(COORDINATE, COORDINATE, ANGLE)
SIGMAS3: JsonSchema = _tuple(NOISE, NOISE, NOISE)
SIGMAS2: JsonSchema = _tuple(NOISE, NOISE)
LANDMARK_ID: JsonSchema = {
    "anyOf": [{"type": "integer"}, {"type": "string", "minLength": 1, "maxLength": MAX_LANDMARK_ID}]
}
POINT_MEASUREMENT: JsonSchema = {
    "type": "array", "prefixItems": [{"anyOf": [*LANDMARK_ID["anyOf"], {"type": "null"}]}, COORDINATE, COORDINATE,
                                     NOISE],
    "minItems": 3, "maxItems": 4,
    "description": "point model: [landmark_id, dx, dy] or with its own noise [.., noise]; landmark_id null: the "
                   "service decides which landmark it is (a client's string id may not start with ~)",
}
PROBABILITY: JsonSchema = {"type": "number", "exclusiveMinimum": 0, "exclusiveMaximum": 1}
SE2_MEASUREMENT: JsonSchema = {
    "type": "array",
    "prefixItems": [{"anyOf": [*LANDMARK_ID["anyOf"], {"type": "null"}]},
                    {"type": "number", "exclusiveMinimum": 0, "maximum": _LIMITS.max_coordinate}, ANGLE, NOISE, NOISE],
    "minItems": 3, "maxItems": 5,
    "description": "SE(2): [landmark_id, range, bearing] or with its own sigmas [.., σrange, σbearing]; landmark_id "
                   "null: the service decides which landmark it is (a client's string id may not start with ~)",
}
LOOP_CLOSURE: JsonSchema = {
    "type": "array", "prefixItems": [INDEX, COORDINATE, COORDINATE, ANGLE, NOISE, NOISE, NOISE],
    "minItems": 4, "maxItems": 7,
    "description": "[j, dx, dy, dθ]: this pose in the frame of pose j < k; or with its own sigmas [.., σx, σy, σθ]",
}


def _measurements(item: dict[str, Any]) -> dict[str, Any]:
    return {"type": "array", "items": item, "maxItems": _LIMITS.max_measurements}


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")  # a misspelt field is an error, not a silent default


class Gates(Strict):
    """The gates of sightings without ids, in every model (docs/association.md)."""

    association_probability: Any = Field(
        0.99, description="a sighting without an id is paired with a landmark within χ²₂ of this probability "
        "(jointly for a step's sightings)", json_schema_extra=PROBABILITY,
    )
    new_landmark_probability: Any = Field(
        0.9999, description="a sighting paired with none but within χ²₂ of this probability of a known landmark is "
        "kept aside, not made new (at least association_probability)", json_schema_extra=PROBABILITY,
    )
    association_confidence: Any = Field(
        0.9, description="a pairing is made only when its hypothesis is c/(1-c) times as likely as any other with "
        "as many pairings that pairs the sighting otherwise; else the sighting is kept aside (0.5 or less: off)",
        json_schema_extra=PROBABILITY,
    )


class PointSessionIn(Gates):
    """The notebook's model: points without a heading, motions and sightings as world-frame (dx, dy)."""

    # Any: an unknown model is read as this one's and refused by the engine, which names the models it has
    model: Any = Field("point", description="the default", json_schema_extra={"const": "point"})
    world_size: Any = Field(
        100.0, description="side of the square world; p0 defaults to its centre",
        json_schema_extra={"type": "number", "exclusiveMinimum": 0, "maximum": _LIMITS.max_coordinate},
    )
    motion_noise: Any = Field(
        2.0, description="noise of a motion unless the step gives its own", json_schema_extra=NOISE
    )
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

    model_config = ConfigDict(json_schema_extra={"examples": [SESSION_EXAMPLE]})


class SE2SessionIn(Gates):
    """Poses with a heading: odometry in the robot's frame, range-bearing sightings, loop closures.
    Noises are standard deviations, diagonal."""

    model: Literal["se2"]
    initial_pose: Any = Field(None, description="[x, y, θ] of p0 (default [0, 0, 0])",
                              json_schema_extra={"anyOf": [XYT, {"type": "null"}]})
    prior_noise: Any = Field(None, description="[σx, σy, σθ] of the prior on p0 (default 1e-3 each)",
                             json_schema_extra={"anyOf": [SIGMAS3, {"type": "null"}]})
    motion_noise: Any = Field(None, description="[σx, σy, σθ] of odometry (default [0.1, 0.1, 0.02])",
                              json_schema_extra={"anyOf": [SIGMAS3, {"type": "null"}]})
    measurement_noise: Any = Field(None, description="[σrange, σbearing] of a sighting (default [0.5, 0.05])",
                                   json_schema_extra={"anyOf": [SIGMAS2, {"type": "null"}]})
    loop_closure_noise: Any = Field(None, description="[σx, σy, σθ] of a loop closure (default: motion_noise)",
                                    json_schema_extra={"anyOf": [SIGMAS3, {"type": "null"}]})
    robust: Any = Field(
        None, description="a robust kernel for sightings and loop closures, as GTSAM's noiseModel.Robust; or tls: "
        "a loop closure or sighting whose whitened squared residual exceeds the χ² quantile of its dimension at "
        "probability (default 0.999) is an outlier and pulls nothing (the estimate's outliers, a step's rejected)",
        json_schema_extra={"anyOf": [{"type": "object", "additionalProperties": False, "required": ["kernel", "scale"],
                                      "properties": {"kernel": {"enum": ["huber", "cauchy"]},
                                                     "scale": {"type": "number", "exclusiveMinimum": 0}}},
                                     {"type": "object", "additionalProperties": False, "required": ["kernel"],
                                      "properties": {"kernel": {"const": "tls"}, "probability": PROBABILITY}},
                                     {"type": "null"}]},
    )
    world_size: Any = Field(None, description="optional: the map's first frame; the map fits the data",
                            json_schema_extra={"anyOf": [{"type": "number", "exclusiveMinimum": 0}, {"type": "null"}]})
    name: str | None = Field(None, max_length=200)

    model_config = ConfigDict(json_schema_extra={"examples": [SE2_SESSION_EXAMPLE]})


def _model_of(value: Any) -> str:
    """The session's model: its ``"model"``, "point" when absent (as before there were models)."""
    if isinstance(value, dict):
        return "se2" if value.get("model") == "se2" else "point"
    return getattr(value, "model", "point")


SessionIn = Annotated[
    Annotated[PointSessionIn, Tag("point")] | Annotated[SE2SessionIn, Tag("se2")], Discriminator(_model_of)
]


class StepIn(Strict):
    """One step of either model: the session's model says which shapes it takes."""

    # strict: "1" or true as a seq is a client's mistake, not step 1
    seq: int | None = Field(None, ge=0, strict=True, description="the step's index from 0; omit to append")
    measurements: Any = Field(
        None,
        description="sensed at the current pose. Point model (required): [[landmark_id, dx, dy], ...], landmark "
        "minus robot; SE(2): [[landmark_id, range, bearing], ...], bearing from the heading, counter-clockwise",
        json_schema_extra={"anyOf": [_measurements(POINT_MEASUREMENT), _measurements(SE2_MEASUREMENT)]},
    )
    loop_closures: Any = Field(
        None, description="SE(2) only: [[j, dx, dy, dθ], ...], this pose in the frame of an earlier pose j",
        json_schema_extra={"type": "array", "items": LOOP_CLOSURE},
    )
    motion: Any = Field(
        description="the move to the next pose. Point: [dx, dy] in the world's frame; SE(2): [dx, dy, dθ] in the "
        "robot's (x forward, y left)",
        json_schema_extra={"anyOf": [XY, XYT]},
    )
    motion_noise: Any = Field(
        None, description="this motion's own noise: a number (point) or [σx, σy, σθ] (SE(2))",
        json_schema_extra={"anyOf": [NOISE, SIGMAS3, {"type": "null"}]},
    )

    model_config = ConfigDict(json_schema_extra={"examples": [STEP_EXAMPLE, SE2_STEP_EXAMPLE]})


def step_of_json(raw: str | bytes) -> StepIn:
    """A step from JSON text, parsed and validated in one pass by pydantic-core.

    Its parser refuses one thing JSON allows, a lone surrogate escape ("\\ud800"), as not JSON at all;
    Python's json reads it, so the text is read again by json and validated, for the error that names
    the field. Only on that path: what json reads beyond JSON (NaN, Infinity, 1e400) stays refused as
    pydantic-core refused it."""
    try:
        return StepIn.model_validate_json(raw)
    except ValidationError as error:
        if not any(e["type"] == "json_invalid" for e in error.errors()):
            raise
        try:
            value = json.loads(raw, parse_constant=_not_json, parse_float=_finite)
        except (ValueError, RecursionError):  # not JSON to json either (or nested past its depth)
            raise error from None
        return StepIn.model_validate(value)


def _not_json(constant: str) -> float:
    raise ValueError(f"{constant} is not JSON")


def _finite(text: str) -> float:
    value = float(text)
    if not math.isfinite(value):
        raise ValueError(f"{text} overflows a float")
    return value


LANDMARKS_CHOICE = "which landmarks the answer carries: all, those sighted in the new steps, none"


class StepOptions(BaseModel):
    """POST /steps's query parameters, read as one model: one validation a request."""

    include: Literal["poses"] | None = Field(None, description="poses: add the whole trajectory")
    landmarks: Landmarks = Field("all", description=LANDMARKS_CHOICE)


class Counts(BaseModel):
    steps: int
    poses: int
    landmarks: int


class Listed(BaseModel):
    id: str
    name: str | None
    created_at: float


class PointSessionOut(Listed):
    model: Literal["point"]
    world_size: float
    motion_noise: float
    measurement_noise: float
    noise_model: str
    initial_pose: Pair
    association_probability: float
    new_landmark_probability: float
    association_confidence: float


class Robust(BaseModel):
    kernel: Literal["huber", "cauchy"]
    scale: float


class TruncatedLeastSquares(BaseModel):
    kernel: Literal["tls"]
    probability: float


class SE2SessionOut(Listed):
    model: Literal["se2"]
    initial_pose: Pose
    prior_noise: list[float]
    motion_noise: list[float]
    measurement_noise: list[float]
    loop_closure_noise: list[float]
    robust: Annotated[Robust | TruncatedLeastSquares, Field(discriminator="kernel")] | None
    world_size: float | None
    association_probability: float
    new_landmark_probability: float
    association_confidence: float


SessionOut = Annotated[PointSessionOut | SE2SessionOut, Field(discriminator="model")]


class PointSessionDetail(PointSessionOut):
    counts: Counts


class SE2SessionDetail(SE2SessionOut):
    counts: Counts


SessionDetail = Annotated[PointSessionDetail | SE2SessionDetail, Field(discriminator="model")]


LoopClosureKey = list[int]  # [j, k]: the loop closure of step k to pose j
SightingKey = list[int | str]  # [k, landmark id]: a sighting of step k


class Outliers(BaseModel):
    """Factors judged outliers, each named as it arrived (the same lists as ``slam.outliers()``)."""

    loop_closures: list[LoopClosureKey] = Field(description="[j, k]: the loop closure of step k to pose j")
    measurements: list[SightingKey] = Field(description="[k, landmark id]: step k's sighting of that landmark")


class StepOut(BaseModel):
    seq: int
    pose: Pose = Field(description="the newest pose, the one this step's motion created: [x, y] or [x, y, θ]")
    landmarks: dict[str, Pair] | None = Field(
        None, description="every landmark (the default), those sighted in the step, or none: ?landmarks="
    )
    poses: list[Pose] | None = Field(None, description="the whole trajectory, with ?include=poses")
    associations: list[str | None] | None = Field(
        None, description="when a sighting came without an id ([null, dx, dy]): per sighting in order, the landmark "
        "it was given (the client's own where it named one; ~k.i a new one the service named, step k sighting i; "
        "null: kept aside, too near a known landmark to be new, and not used)",
    )
    rejected: Outliers | None = Field(
        None, description="in a session that decides outliers (SE(2) with robust tls), on every step: which of this "
        "step's own loop closures and sightings were judged outliers once it was applied (empty lists: none). A later "
        "step may revise it: the estimate's outliers are today's decisions",
    )


class CovarianceOut(BaseModel):
    pose: list[list[float]] = Field(description="the newest pose's marginal covariance: 2x2 (point) or 3x3 (SE(2))")
    landmarks: dict[str, list[Pair]] = Field(description="each landmark's 2x2 marginal covariance")


class EstimateOut(BaseModel):
    steps: int
    poses: list[Pose]
    landmarks: dict[str, Pair] | None = Field(None, description="every landmark; absent with ?landmarks=none")
    loop_closures: list[list[int]] | None = Field(None, description="SE(2): [j, k] for each loop closure")
    covariance: CovarianceOut | None = Field(None, description="with ?covariance=true")
    outliers: Outliers | None = Field(
        None, description="in a session that decides outliers (SE(2) with robust tls): the loop closures and sightings "
        "judged outliers now; absent in every other session (no kernel, huber or cauchy: every factor pulls)",
    )


class InformationOut(BaseModel):
    omega: list[list[float]] = Field(description="Ω, dense, x0, y0, x1, y1, ..., then landmarks")
    xi: list[float]
    landmark_ids: list[str] = Field(description="the landmarks' order in Ω and ξ")


class Problem(BaseModel):
    detail: str = Field(description="what went wrong, for people: it names the field or the limit")
    code: str = Field(
        description="what went wrong, for programs: stable across releases",
        json_schema_extra={"enum": list[Any](ALL_CODES)},
    )


class Limited(Problem):
    limit: str = Field(description="the variable that sets the limit, e.g. SLAM_MAX_MEASUREMENTS")


class Conflict(Problem):
    seq: int
    expected_seq: int


class Health(BaseModel):
    status: str
    version: str
