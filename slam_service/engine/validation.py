"""Validation shared by every model, with one vocabulary: each check names the field it refuses.

The engine takes any finite number; :class:`Bounds` is how a service narrows that.
Every model words a refusal through these functions, so that the same mistake reads
the same in every model (and the service above them).
"""

from __future__ import annotations

import math
from collections.abc import Hashable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from numbers import Integral, Real
from typing import Any, TypeGuard

from ..errors import InvalidInput

MAX_LANDMARK_ID = 128  # characters; ids are keys in every answer, so keep them short
MADE_UP = "~"  # the first character of the ids the engine makes up (data association); no client's id has it

LandmarkId = Hashable  # an int or a non-empty str


@dataclass(frozen=True)
class Bounds:
    """How large a coordinate and how small or large a noise may be, beyond finite and positive.

    The engine takes any finite number; a service sets bounds so that no value
    can swamp the others, and ``note`` names where they come from in messages.
    """

    max_coordinate: float = math.inf
    min_noise: float = 0.0
    max_noise: float = math.inf
    coordinate_note: str = ""
    noise_note: str = ""

    def coordinate(self, value: float, field: str) -> float:
        if abs(value) > self.max_coordinate:
            raise InvalidInput(
                f"{field} must be at most {self.max_coordinate:g} in magnitude{self.coordinate_note}, got {value!r}"
            )
        return value

    def noise(self, value: float, field: str) -> float:
        if not self.min_noise <= value <= self.max_noise:
            raise InvalidInput(
                f"{field} must be between {self.min_noise:g} and {self.max_noise:g}{self.noise_note}, got {value!r}"
            )
        return value


UNBOUNDED = Bounds()


def unknown(raw: Iterable[object], known: Sequence[str], what: str) -> None:
    """InvalidInput naming the first key of ``raw`` that is not one of ``known`` (``what`` says of what)."""
    extra = sorted(str(k) for k in raw if k not in known)
    if extra:
        raise InvalidInput(f"{extra[0]} is not a field of {what} (it takes {', '.join(known)})")


def fields(raw: object, what: str, allowed: Sequence[str], required: Sequence[str] = ()) -> Mapping[str, Any]:
    """``raw`` as ``what``: a mapping with only ``allowed`` keys and every ``required`` one."""
    if not isinstance(raw, Mapping):
        raise InvalidInput(f"{what} must be an object, got {raw!r}")
    unknown(raw, allowed, what)
    for key in required:
        if key not in raw:
            raise InvalidInput(f"{key} is required")
    return raw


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


def probability(value: object, field: str) -> float:
    """A number strictly between 0 and 1."""
    result = number(value, field)
    if not 0.0 < result < 1.0:
        raise InvalidInput(f"{field} must be between 0 and 1 (exclusive), got {result!r}")
    return result


def association_probabilities(gate: object, near: object, confidence: object) -> tuple[float, float, float]:
    """The gates of sightings without ids (:mod:`.association`), each strictly between 0 and 1:
    ``association_probability`` (a pairing's) and ``new_landmark_probability`` (within it of a known
    landmark, an unpaired sighting is kept aside), which must be at least the first; and
    ``association_confidence`` (a pairing is made when its hypothesis is c/(1-c) times as likely as any
    rival's)."""
    p = probability(gate, "association_probability")
    p_new = probability(near, "new_landmark_probability")
    if p_new < p:
        raise InvalidInput(f"new_landmark_probability must be at least association_probability ({p!r}), "
                           f"got {p_new!r}")
    return p, p_new, probability(confidence, "association_confidence")


def landmark_id(value: object, field: str) -> LandmarkId:
    """An int (not a bool) or a non-empty str not starting with ``~`` (the engine's own, :data:`MADE_UP`);
    ints are normalized to ``int``."""
    if type(value) is int:  # the common case, without the slower ABC check below (a bool's type is bool)
        return value
    if isinstance(value, str):
        if not value:
            raise InvalidInput(f"{field} must not be empty")
        if value.startswith(MADE_UP):
            raise InvalidInput(f"{field}: landmark ids starting with {MADE_UP} are the service's own, got {value!r}")
        if len(value) > MAX_LANDMARK_ID:
            raise InvalidInput(f"{field} must have at most {MAX_LANDMARK_ID} characters, got {len(value)}")
        if not value.isascii():
            try:  # JSON can spell a lone surrogate ("\ud800"), which no answer could encode
                value.encode("utf-8")
            except UnicodeEncodeError:
                raise InvalidInput(f"{field} must be valid Unicode text, got {value!r}") from None
        return value
    if isinstance(value, bool) or not isinstance(value, Integral):
        raise InvalidInput(f"{field} must be an int or a non-empty str, got {value!r}")
    return int(value)


def is_list(value: object) -> TypeGuard[Sequence[Any]]:
    """A list, tuple or array; not a str, bytes or mapping (which also have a length)."""
    return type(value) is list or (hasattr(value, "__len__") and not isinstance(value, (str, bytes, dict)))


def pair(value: object, field: str) -> tuple[float, float]:
    if not is_list(value):
        raise InvalidInput(f"{field} must be a pair [x, y], got {value!r}")
    if len(value) != 2:
        raise InvalidInput(f"{field} must have 2 elements [x, y], got {len(value)}")
    x, y = value
    return number(x, f"{field}[0]"), number(y, f"{field}[1]")


