"""The linear model: what a step says, and how much each constraint weighs.

A step k is ``(measurements, motion)``. A measurement ``(landmark_id, dx, dy)``
says ``landmark - p_k = (dx, dy)`` and the motion says ``p_{k+1} - p_k = (dx, dy)``,
each with noise. A constraint of weight w adds w to Ω at its two variables'
diagonal, -w between them, and ±w·d to ξ: the x and y axes never mix and share
the same weights, so Ω is one matrix for both axes.

A step is validated here, apart from any solver, with the words every model
shares (:mod:`..validation`). A sighting may come without its id (``[null, dx, dy]``):
the model's resolve phase decides which landmark it is (:mod:`..association`).
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from typing import Any, NamedTuple

from ...errors import InvalidInput
from ..association import CONFIDENCE, GATE_PROBABILITY, NEW_PROBABILITY, as_given
from ..validation import (
    UNBOUNDED,
    Bounds,
    LandmarkId,
    association_probabilities,
    is_list,
    landmark_id,
    number,
    pair,
    positive,
    unknown,
)

NOISE_MODELS = ("seed", "gaussian")


class Measurement(NamedTuple):
    landmark: LandmarkId | None  # None: not named, for the resolve phase to decide
    dx: float
    dy: float
    variance: float  # 1 / weight
    noise: float | None = None  # as the step gave it; None: the session's


class Step(NamedTuple):
    measurements: tuple[Measurement, ...]
    dx: float
    dy: float
    variance: float  # of the motion, 1 / weight
    noise: float | None = None  # the motion's own, as given; None: the session's
    aside: tuple[int, ...] = ()  # decided: the sightings (indices in what was sent) kept aside, not used

    @property
    def landmarks(self) -> set[LandmarkId]:
        return {m.landmark for m in self.measurements}

    @property
    def unnamed(self) -> bool:
        """Whether a sighting has no id yet (the resolve phase decides it)."""
        return any(m.landmark is None for m in self.measurements)

    def associations(self) -> list[LandmarkId | None]:
        """Per sighting as sent, in order, the landmark it was given; None: kept aside."""
        return as_given([m.landmark for m in self.measurements], self.aside)

    def to_json(self) -> str:
        """The step as the service stores it: ``[measurements, [dx, dy], motion_noise]``."""
        measurements = [[m.landmark, m.dx, m.dy] if m.noise is None else [m.landmark, m.dx, m.dy, m.noise]
                        for m in self.measurements]
        return json.dumps([measurements, [self.dx, self.dy], self.noise], separators=(",", ":"))


SETTINGS_FIELDS = ("world_size", "motion_noise", "measurement_noise", "initial_pose", "noise_model",
                   "association_probability", "new_landmark_probability", "association_confidence")


@dataclass(frozen=True)
class Settings:
    """A session's fixed settings; ``variance`` turns a noise into 1 / weight.

    ``seed`` weighs a constraint by 1/noise (the notebook), ``gaussian`` reads the
    noise as a standard deviation σ and weighs by 1/σ².

    Sightings without ids are decided with the gates of :mod:`..association`:
    ``association_probability`` p pairs a sighting with a landmark within χ²₂(p),
    and one that pairs with none but lies within χ²₂(``new_landmark_probability``)
    of a known landmark is kept aside rather than made new; a pairing that a rival hypothesis
    nearly as likely contests (``association_confidence``) is kept aside too.
    """

    world_size: float = 100.0
    motion_noise: float = 2.0
    measurement_noise: float = 2.0
    initial_pose: tuple[float, float] | None = None
    noise_model: str = "seed"
    association_probability: float = GATE_PROBABILITY
    new_landmark_probability: float = NEW_PROBABILITY
    association_confidence: float = CONFIDENCE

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
        gate, near, confidence = association_probabilities(
            self.association_probability, self.new_landmark_probability, self.association_confidence)
        object.__setattr__(self, "association_probability", gate)
        object.__setattr__(self, "new_landmark_probability", near)
        object.__setattr__(self, "association_confidence", confidence)
        centre = self.world_size / 2.0
        pose = (centre, centre) if self.initial_pose is None else pair(self.initial_pose, "initial_pose")
        object.__setattr__(self, "initial_pose", pose)

    @classmethod
    def parse(cls, raw: Mapping[str, Any], bounds: Bounds = UNBOUNDED) -> Settings:
        """Settings from a mapping of :data:`SETTINGS_FIELDS` (absent: the default), within ``bounds``."""
        unknown(raw, SETTINGS_FIELDS, "the point model's settings")
        settings = cls(**raw)
        bounds.coordinate(settings.world_size, "world_size")
        for i, value in enumerate(settings.start):
            bounds.coordinate(value, f"initial_pose[{i}]")
        bounds.noise(settings.motion_noise, "motion_noise")
        bounds.noise(settings.measurement_noise, "measurement_noise")
        return settings

    def to_dict(self) -> dict[str, Any]:
        """The settings as JSON-able values, every default filled in; ``parse`` takes them back."""
        values = asdict(self)
        values["initial_pose"] = list(self.start)
        return values

    @property
    def start(self) -> tuple[float, float]:
        """p_0, pinned here with weight 1 (as in the notebook)."""
        return self.initial_pose  # type: ignore[return-value]

    def variance(self, noise: float) -> float:
        return noise if self.noise_model == "seed" else noise * noise

    def parse_step(
        self,
        measurements: object,
        motion: object,
        motion_noise: object = None,
        *,
        bounds: Bounds = UNBOUNDED,
        text_ids: bool = False,
    ) -> Step:
        """Validate a whole step before anything is applied; InvalidInput names the field.

        One pass: every value is checked (finite, positive, within ``bounds``) and
        normalized (floats; with ``text_ids`` landmark ids as str, so that 5 and "5"
        are one landmark) as it is read. With ``text_ids`` (the model's steps) an id
        may be null: a sighting for the resolve phase to decide.
        """
        if not is_list(measurements):
            raise InvalidInput(f"measurements must be a list, got {measurements!r}")
        default = self.variance(self.measurement_noise)
        parsed = []
        for i, item in enumerate(measurements):
            field = f"measurements[{i}]"
            if not is_list(item):
                raise InvalidInput(f"{field} must be [id, dx, dy] or [id, dx, dy, noise], got {item!r}")
            noise: float | None = None
            if len(item) == 3:
                ident, dx, dy = item
                variance = default
            elif len(item) == 4:
                ident, dx, dy, given = item
                noise = bounds.noise(positive(given, f"{field}[3] (noise)"), f"{field}[3] (noise)")
                variance = self.variance(noise)
            else:
                raise InvalidInput(
                    f"{field} must have 3 or 4 elements [id, dx, dy(, noise)], got {len(item)}"
                )
            landmark: LandmarkId | None = None
            if ident is not None or not text_ids:
                landmark = landmark_id(ident, f"{field}[0] (landmark id)")
                if text_ids and not isinstance(landmark, str):
                    landmark = landmark_id(str(landmark), f"{field}[0] (landmark id)")
            x_field, y_field = f"{field}[1] (dx)", f"{field}[2] (dy)"
            parsed.append(Measurement(landmark, bounds.coordinate(number(dx, x_field), x_field),
                                      bounds.coordinate(number(dy, y_field), y_field), variance, noise))
        mdx, mdy = pair(motion, "motion")
        bounds.coordinate(mdx, "motion[0]")
        bounds.coordinate(mdy, "motion[1]")
        own = None if motion_noise is None else bounds.noise(positive(motion_noise, "motion_noise"), "motion_noise")
        return Step(tuple(parsed), mdx, mdy, self.variance(self.motion_noise if own is None else own), own)
