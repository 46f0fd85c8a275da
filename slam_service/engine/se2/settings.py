"""What an SE(2) session is set up with, and what one of its steps says, validated once.

Defaults where the issue gives none: ``motion_noise`` [0.1 m, 0.1 m, 0.02 rad],
``measurement_noise`` [0.5 m, 0.05 rad] (a wheeled robot with a laser), no robust
kernel, no ``world_size``. Angles (bearings, dθ, θ of ``initial_pose``) may be any
finite number and are kept wrapped to (-π, π], so a step's canonical form is unique:
a bearing of 10 rad is one of 10 - 4π. A range must be positive.

A sighting may come without its id (``[null, range, bearing]``): the model's resolve
phase decides which landmark it is (:mod:`..association`), with the session's gates
``association_probability`` (0.99), ``new_landmark_probability`` (0.9999) and
``association_confidence`` (0.9).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from ...errors import InvalidInput
from ..association import CONFIDENCE, GATE_PROBABILITY, NEW_PROBABILITY, as_given
from ..validation import MAX_LANDMARK_ID, association_probabilities, is_list, landmark_id, number, positive, unknown
from .kernels import KERNELS, Kernel

Sigmas = tuple[float, ...]


SETTINGS_KEYS = ("model", "initial_pose", "prior_noise", "motion_noise", "measurement_noise",
                 "loop_closure_noise", "robust", "world_size", "association_probability", "new_landmark_probability",
                 "association_confidence")
STEP_KEYS = ("measurements", "loop_closures", "motion", "motion_noise")


def _angle(value: object, field: str) -> float:
    """The angle wrapped to (-π, π] (math.remainder gives [-π, π])."""
    wrapped = math.remainder(number(value, field), 2.0 * math.pi)
    return math.pi if wrapped == -math.pi else wrapped


def _numbers(value: object, field: str, names: tuple[str, ...]) -> tuple[object, ...]:
    """The elements of a list of exactly len(names) items, or InvalidInput naming the field."""
    spelled = "[" + ", ".join(names) + "]"
    if not is_list(value):
        raise InvalidInput(f"{field} must be a list {spelled}, got {value!r}")
    if len(value) != len(names):
        raise InvalidInput(f"{field} must have {len(names)} elements {spelled}, got {len(value)}")
    return tuple(value)


def _sigmas(value: object, field: str, names: tuple[str, ...]) -> Sigmas:
    items = _numbers(value, field, names)
    return tuple(positive(v, f"{field}[{i}] (σ{n})") for i, (v, n) in enumerate(zip(items, names, strict=False)))


POSE = ("x", "y", "θ")
RANGE_BEARING = ("range", "bearing")


def _pose(value: object, field: str) -> tuple[float, float, float]:
    x, y, t = _numbers(value, field, POSE)
    return number(x, f"{field}[0] (x)"), number(y, f"{field}[1] (y)"), _angle(t, f"{field}[2] (θ)")


def _delta(items: tuple[object, ...], field: str, first: int) -> tuple[float, float, float]:
    """(dx, dy, dθ) from items[first:first + 3], named by their place in ``field``."""
    dx, dy, dt = items[first:first + 3]
    return (number(dx, f"{field}[{first}] (dx)"), number(dy, f"{field}[{first + 1}] (dy)"),
            _angle(dt, f"{field}[{first + 2}] (dθ)"))


@dataclass(frozen=True)
class Measurement:
    """A range-bearing sighting of ``landmark`` from p_k; ``sigmas`` (σrange, σbearing) or None."""

    landmark: str | None  # None: not named, for the resolve phase to decide
    range: float
    bearing: float
    sigmas: Sigmas | None = None

    def to_list(self) -> list[Any]:
        return [self.landmark, self.range, self.bearing, *(self.sigmas or ())]


@dataclass(frozen=True)
class LoopClosure:
    """p_k in the frame of p_j (p_j⁻¹ ∘ p_k); ``sigmas`` (σx, σy, σθ) or None."""

    pose: int
    dx: float
    dy: float
    dtheta: float
    sigmas: Sigmas | None = None

    def to_list(self) -> list[Any]:
        return [self.pose, self.dx, self.dy, self.dtheta, *(self.sigmas or ())]


@dataclass(frozen=True)
class SE2Step:
    """Step k: what was sensed at p_k, and the motion p_k⁻¹ ∘ p_{k+1}."""

    measurements: tuple[Measurement, ...]
    loop_closures: tuple[LoopClosure, ...]
    motion: tuple[float, float, float]
    motion_noise: Sigmas | None = None
    aside: tuple[int, ...] = ()  # decided: the sightings (indices in what was sent) kept aside, not used
    decided: bool = False  # whether its sightings' ids were decided (the resolve phase's, or stored)

    @property
    def unnamed(self) -> bool:
        """Whether a sighting has no id yet (the resolve phase decides it)."""
        return any(m.landmark is None for m in self.measurements)

    def associations(self) -> list[str | None]:
        """Per sighting as sent, in order, the landmark it was given; None: kept aside."""
        return as_given([m.landmark for m in self.measurements], self.aside)

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "measurements": [m.to_list() for m in self.measurements],
            "loop_closures": [c.to_list() for c in self.loop_closures],
            "motion": list(self.motion),
        }
        if self.motion_noise is not None:
            out["motion_noise"] = list(self.motion_noise)
        return out

    @property
    def landmarks(self) -> set[str | None]:
        return {m.landmark for m in self.measurements}

    def to_json(self) -> str:
        """The canonical text the service stores; ``parse_step(json.loads(text))`` gives this step back."""
        return json.dumps(self.to_dict(), separators=(",", ":"))


@dataclass(frozen=True)
class RobustKernel:
    kernel: str
    scale: float

    def to_dict(self) -> dict[str, Any]:
        return {"kernel": self.kernel, "scale": self.scale}

    @property
    def function(self) -> Kernel:
        return Kernel(self.kernel, self.scale)


TLS = "tls"  # truncated least squares (issue 20): outliers decided and left out (outliers.py)
# The gate's default: at 0.99 about 1% of real factors lie beyond it by definition, which caps the
# precision of the rejection (w10000: 142 real closures at the clean optimum, 9 at 0.999; docs/outliers.md)
TLS_PROBABILITY = 0.999


@dataclass(frozen=True)
class TruncatedLeastSquares:
    """``{"kernel": "tls", "probability": p}``: a loop closure or sighting whose whitened squared
    residual exceeds χ²_d(p) at the estimate is an outlier and pulls nothing."""

    probability: float = TLS_PROBABILITY

    def to_dict(self) -> dict[str, Any]:
        return {"kernel": TLS, "probability": self.probability}


def _robust(value: object) -> RobustKernel | TruncatedLeastSquares | None:
    if value is None:
        return None
    if not isinstance(value, Mapping):
        raise InvalidInput(f"robust must be null or {{\"kernel\": ..., \"scale\": ...}}, got {value!r}")
    kernel = value.get("kernel")
    if kernel == TLS:
        return TruncatedLeastSquares(_tls_probability(value))
    unknown(value, ("kernel", "scale"), "robust")
    if kernel not in KERNELS:
        raise InvalidInput(f"robust.kernel must be one of {', '.join((*KERNELS, TLS))}, got {kernel!r}")
    if "scale" not in value:
        raise InvalidInput("robust.scale is required (the kernel's c > 0, in whitened units)")
    return RobustKernel(kernel, positive(value["scale"], "robust.scale"))


def _tls_probability(value: Mapping[str, Any]) -> float:
    """p of ``{"kernel": "tls", "probability": p}``, 0 < p < 1 (default ``TLS_PROBABILITY``): a factor whose whitened
    squared residual exceeds χ²_d(p) is an outlier."""
    unknown(value, ("kernel", "probability"), "robust (with kernel 'tls')")
    p = number(value.get("probability", TLS_PROBABILITY), "robust.probability")
    if not 0.0 < p < 1.0:
        raise InvalidInput(f"robust.probability must be between 0 and 1 (exclusive), got {p!r}")
    return p


@dataclass(frozen=True)
class SE2Settings:
    """A session of robots with a heading: noises are standard deviations, diagonal."""

    initial_pose: tuple[float, float, float] = (0.0, 0.0, 0.0)
    prior_noise: Sigmas = (1e-3, 1e-3, 1e-3)
    motion_noise: Sigmas = (0.1, 0.1, 0.02)
    measurement_noise: Sigmas = (0.5, 0.05)
    loop_closure_noise: Sigmas | None = None  # None: motion_noise
    robust: RobustKernel | TruncatedLeastSquares | None = None
    world_size: float | None = None
    association_probability: float = GATE_PROBABILITY  # the gates of sightings without ids (association.py)
    new_landmark_probability: float = NEW_PROBABILITY
    association_confidence: float = CONFIDENCE

    @classmethod
    def parse(cls, raw: Mapping[str, Any]) -> SE2Settings:
        if not isinstance(raw, Mapping):
            raise InvalidInput(f"settings must be an object, got {raw!r}")
        unknown(raw, SETTINGS_KEYS, "the se2 model's settings")
        if raw.get("model", "se2") != "se2":
            raise InvalidInput(f"model must be 'se2' here, got {raw.get('model')!r}")
        d = cls()
        motion = _sigmas(raw["motion_noise"], "motion_noise", POSE) if "motion_noise" in raw else d.motion_noise
        closure = raw.get("loop_closure_noise")
        size = raw.get("world_size")
        gate, near, confidence = association_probabilities(
            raw.get("association_probability", d.association_probability),
            raw.get("new_landmark_probability", d.new_landmark_probability),
            raw.get("association_confidence", d.association_confidence))
        return cls(
            initial_pose=_pose(raw["initial_pose"], "initial_pose") if "initial_pose" in raw else d.initial_pose,
            prior_noise=_sigmas(raw["prior_noise"], "prior_noise", POSE) if "prior_noise" in raw else d.prior_noise,
            motion_noise=motion,
            measurement_noise=(_sigmas(raw["measurement_noise"], "measurement_noise", RANGE_BEARING)
                               if "measurement_noise" in raw else d.measurement_noise),
            loop_closure_noise=motion if closure is None else _sigmas(closure, "loop_closure_noise", POSE),
            robust=_robust(raw.get("robust")),
            world_size=None if size is None else positive(size, "world_size"),
            association_probability=gate,
            new_landmark_probability=near,
            association_confidence=confidence,
        )

    def to_dict(self) -> dict[str, Any]:
        return {
            "model": "se2",
            "initial_pose": list(self.initial_pose),
            "prior_noise": list(self.prior_noise),
            "motion_noise": list(self.motion_noise),
            "measurement_noise": list(self.measurement_noise),
            "loop_closure_noise": list(self.closure_noise),
            "robust": None if self.robust is None else self.robust.to_dict(),
            "world_size": self.world_size,
            "association_probability": self.association_probability,
            "new_landmark_probability": self.new_landmark_probability,
            "association_confidence": self.association_confidence,
        }

    @property
    def closure_noise(self) -> Sigmas:
        return self.motion_noise if self.loop_closure_noise is None else self.loop_closure_noise

    def parse_step(self, raw: Mapping[str, Any]) -> SE2Step:
        """Validate a whole step before anything is applied (j < k is the engine's to check)."""
        if not isinstance(raw, Mapping):
            raise InvalidInput(f"a step must be an object, got {raw!r}")
        unknown(raw, STEP_KEYS, "a step")
        if "motion" not in raw:
            raise InvalidInput("motion is required: [dx, dy, dθ] from p_k to p_{k+1}")
        motion = _delta(_numbers(raw["motion"], "motion", ("dx", "dy", "dθ")), "motion", 0)
        noise = raw.get("motion_noise")
        return SE2Step(
            tuple(_measurement(item, f"measurements[{i}]")
                  for i, item in enumerate(_list(raw.get("measurements"), "measurements"))),
            tuple(_loop_closure(item, f"loop_closures[{i}]")
                  for i, item in enumerate(_list(raw.get("loop_closures"), "loop_closures"))),
            motion,
            None if noise is None else _sigmas(noise, "motion_noise", POSE),
        )


def _list(value: object, field: str) -> Sequence[Any]:
    if value is None:
        return ()
    if not is_list(value):
        raise InvalidInput(f"{field} must be a list, got {value!r}")
    return value


def _measurement(item: object, field: str) -> Measurement:
    if not is_list(item) or len(item) not in (3, 5):
        raise InvalidInput(f"{field} must be [id, range, bearing] or [id, range, bearing, σrange, σbearing],"
                           f" got {item!r}")
    values: tuple[Any, ...] = tuple(item)
    name = None if values[0] is None else str(landmark_id(values[0], f"{field}[0] (landmark id)"))
    if name is not None and len(name) > MAX_LANDMARK_ID:
        raise InvalidInput(f"{field}[0] (landmark id) must have at most {MAX_LANDMARK_ID} characters,"
                           f" got {len(name)}")
    distance = number(values[1], f"{field}[1] (range)")
    if not distance > 0.0:  # at range 0 the bearing is undefined, and its factor's Jacobian singular
        raise InvalidInput(f"{field}[1] (range) must be positive: a landmark at the sensor has no bearing,"
                           f" got {distance!r}")
    sigmas = None
    if len(values) == 5:
        sigmas = tuple(positive(values[3 + i], f"{field}[{3 + i}] (σ{n})") for i, n in enumerate(RANGE_BEARING))
    return Measurement(name, distance, _angle(values[2], f"{field}[2] (bearing)"), sigmas)


def _loop_closure(item: object, field: str) -> LoopClosure:
    if not is_list(item) or len(item) not in (4, 7):
        raise InvalidInput(f"{field} must be [j, dx, dy, dθ] or [j, dx, dy, dθ, σx, σy, σθ], got {item!r}")
    values: tuple[Any, ...] = tuple(item)
    j = values[0]
    if (isinstance(j, bool) or not isinstance(j, int)) and not (isinstance(j, float) and j.is_integer()):
        raise InvalidInput(f"{field}[0] (pose) must be an integer index of an earlier pose, got {j!r}")
    j = int(j)
    if j < 0:
        raise InvalidInput(f"{field}[0] (pose) must be at least 0, got {j}")
    sigmas = None
    if len(values) == 7:
        sigmas = tuple(positive(values[4 + i], f"{field}[{4 + i}] (σ{n})") for i, n in enumerate(POSE))
    return LoopClosure(j, *_delta(values, field, 1), sigmas)
