"""The linear model: what a step says, and how much each constraint weighs.

A step k is ``(measurements, motion)``. A measurement ``(landmark_id, dx, dy)``
says ``landmark - p_k = (dx, dy)`` and the motion says ``p_{k+1} - p_k = (dx, dy)``,
each with noise. A constraint of weight w adds w to Ω at its two variables'
diagonal, -w between them, and ±w·d to ξ: the x and y axes never mix and share
the same weights, so Ω is one matrix for both axes.

Validation lives here, apart from any solver, so that every solver (and the
service above them) rejects the same things with the same words.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from numbers import Integral, Real
from typing import Hashable, NamedTuple

NOISE_MODELS = ("seed", "gaussian")

LandmarkId = Hashable  # an int or a non-empty str


class InvalidInput(ValueError):
    """A setting or step the model cannot take; the message names the field."""


class Measurement(NamedTuple):
    landmark: LandmarkId
    dx: float
    dy: float
    variance: float  # 1 / weight


class Step(NamedTuple):
    measurements: tuple[Measurement, ...]
    dx: float
    dy: float
    variance: float  # of the motion, 1 / weight


def number(value: object, field: str) -> float:
    """``value`` as a finite float, or InvalidInput naming ``field``."""
    if type(value) is float:  # the common case, without the slower ABC check below
        if value - value == 0.0:  # false for nan and ±inf
            return value
        raise InvalidInput(f"{field} must be finite, got {value!r}")
    if isinstance(value, bool) or not isinstance(value, Real):
        raise InvalidInput(f"{field} must be a number, got {value!r}")
    try:
        result = float(value)
    except OverflowError:  # an int beyond a double's range (JSON allows any number of digits)
        raise InvalidInput(f"{field} must be finite, got an integer beyond a double's range") from None
    if not math.isfinite(result):
        raise InvalidInput(f"{field} must be finite, got {result!r}")
    return result


def positive(value: object, field: str) -> float:
    result = number(value, field)
    if result <= 0.0:
        raise InvalidInput(f"{field} must be positive, got {result!r}")
    return result


def landmark_id(value: object, field: str) -> LandmarkId:
    """An int (not a bool) or a non-empty str; ints are normalized to ``int``."""
    if isinstance(value, str):
        if not value:
            raise InvalidInput(f"{field} must not be empty")
        if not value.isascii():
            try:  # JSON can spell a lone surrogate ("\ud800"), which no answer could encode
                value.encode("utf-8")
            except UnicodeEncodeError:
                raise InvalidInput(f"{field} must be valid Unicode text, got {value!r}") from None
        return value
    if isinstance(value, Integral) and not isinstance(value, bool):
        return int(value)
    raise InvalidInput(f"{field} must be an int or a non-empty str, got {value!r}")


def is_list(value: object) -> bool:
    """A list, tuple or array; not a str, bytes or mapping (which also have a length)."""
    return hasattr(value, "__len__") and not isinstance(value, (str, bytes, dict))


def pair(value: object, field: str) -> tuple[float, float]:
    if not is_list(value):
        raise InvalidInput(f"{field} must be a pair [x, y], got {value!r}")
    if len(value) != 2:  # type: ignore[arg-type]
        raise InvalidInput(f"{field} must have 2 elements [x, y], got {len(value)}")  # type: ignore[arg-type]
    x, y = value  # type: ignore[misc]
    return number(x, f"{field}[0]"), number(y, f"{field}[1]")


@dataclass(frozen=True)
class Settings:
    """A session's fixed settings; ``variance`` turns a noise into 1 / weight.

    ``seed`` weighs a constraint by 1/noise (the notebook), ``gaussian`` reads the
    noise as a standard deviation σ and weighs by 1/σ².
    """

    world_size: float = 100.0
    motion_noise: float = 2.0
    measurement_noise: float = 2.0
    initial_pose: tuple[float, float] | None = None
    noise_model: str = "seed"

    def __post_init__(self) -> None:
        object.__setattr__(self, "world_size", positive(self.world_size, "world_size"))
        object.__setattr__(self, "motion_noise", positive(self.motion_noise, "motion_noise"))
        object.__setattr__(
            self, "measurement_noise", positive(self.measurement_noise, "measurement_noise")
        )
        if self.noise_model not in NOISE_MODELS:
            raise InvalidInput(
                f"noise_model must be one of {', '.join(NOISE_MODELS)}, got {self.noise_model!r}"
            )
        centre = self.world_size / 2.0
        pose = (centre, centre) if self.initial_pose is None else pair(self.initial_pose, "initial_pose")
        object.__setattr__(self, "initial_pose", pose)

    @property
    def start(self) -> tuple[float, float]:
        """p_0, pinned here with weight 1 (as in the notebook)."""
        return self.initial_pose  # type: ignore[return-value]

    def variance(self, noise: float) -> float:
        return noise if self.noise_model == "seed" else noise * noise

    def parse_step(
        self, measurements: object, motion: object, motion_noise: object = None
    ) -> Step:
        """Validate a whole step before anything is applied; InvalidInput names the field."""
        if not is_list(measurements):
            raise InvalidInput(f"measurements must be a list, got {measurements!r}")
        default = self.variance(self.measurement_noise)
        parsed = []
        for i, item in enumerate(measurements):
            field = f"measurements[{i}]"
            if not is_list(item):
                raise InvalidInput(f"{field} must be [id, dx, dy] or [id, dx, dy, noise], got {item!r}")
            if len(item) == 3:
                ident, dx, dy = item
                variance = default
            elif len(item) == 4:
                ident, dx, dy, noise = item
                variance = self.variance(positive(noise, f"{field}[3] (noise)"))
            else:
                raise InvalidInput(
                    f"{field} must have 3 or 4 elements [id, dx, dy(, noise)], got {len(item)}"
                )
            parsed.append(
                Measurement(
                    landmark_id(ident, f"{field}[0] (landmark id)"),
                    number(dx, f"{field}[1] (dx)"),
                    number(dy, f"{field}[2] (dy)"),
                    variance,
                )
            )
        mdx, mdy = pair(motion, "motion")
        noise = self.motion_noise if motion_noise is None else positive(motion_noise, "motion_noise")
        return Step(tuple(parsed), mdx, mdy, self.variance(noise))
