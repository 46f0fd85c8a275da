"""A step as the service keeps it: validated, normalized, and as JSON text.

Normalizing (landmark ids as strings, numbers as floats) makes 5 and "5" one
landmark and makes a retry comparable with the stored step, whatever spelling
the client used. A step is validated completely before it is stored, so every
stored step can be applied again on replay.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field

from .engine import GraphSLAM, InvalidInput, Settings
from .engine.model import Measurement as Parsed
from .engine.model import Step

MAX_LANDMARK_ID = 128  # characters; ids are keys in every answer, so keep them short

Measurement = tuple  # (id: str, dx: float, dy: float) or (id, dx, dy, noise: float)


@dataclass(frozen=True)
class StepBody:
    measurements: tuple[Measurement, ...]
    motion: tuple[float, float]
    motion_noise: float | None = None
    # the engine's own parse of it, so that applying it does not validate it again
    parsed: Step | None = field(default=None, compare=False, repr=False)

    @classmethod
    def parse(
        cls, settings: Settings, measurements: object, motion: object, motion_noise: object = None
    ) -> StepBody:
        """Validate with the engine's own rules, then normalize; InvalidInput names the field."""
        step = settings.parse_step(measurements, motion, motion_noise)
        normalized, engine = [], []
        for i, (raw, parsed) in enumerate(zip(measurements, step.measurements)):  # type: ignore[call-overload]
            ident = str(parsed.landmark)
            if len(ident) > MAX_LANDMARK_ID:
                raise InvalidInput(
                    f"measurements[{i}][0] (landmark id) must have at most {MAX_LANDMARK_ID} "
                    f"characters, got {len(ident)}"
                )
            noise = (float(raw[3]),) if len(raw) == 4 else ()
            normalized.append((ident, parsed.dx, parsed.dy, *noise))
            engine.append(Parsed(ident, parsed.dx, parsed.dy, parsed.variance))
        noise = None if motion_noise is None else float(motion_noise)  # type: ignore[arg-type]
        return cls(tuple(normalized), (step.dx, step.dy), noise, step._replace(measurements=tuple(engine)))

    def to_json(self) -> str:
        return json.dumps([self.measurements, self.motion, self.motion_noise], separators=(",", ":"))

    @classmethod
    def from_json(cls, text: str) -> StepBody:
        measurements, motion, motion_noise = json.loads(text)
        return cls(tuple(map(tuple, measurements)), tuple(motion), motion_noise)  # type: ignore[arg-type]

    def apply(self, slam: GraphSLAM) -> tuple[float, float]:
        if self.parsed is not None:
            return slam.apply(self.parsed)
        return slam.step(self.measurements, self.motion, self.motion_noise)


def replay(settings: Settings, bodies: list[str]) -> tuple[GraphSLAM, tuple[float, float]]:
    """The engine after the stored steps, and its newest pose as the last step returned it.

    Bit-identical to the live engine: the engine is deterministic.
    """
    slam = GraphSLAM(
        settings.world_size,
        settings.motion_noise,
        settings.measurement_noise,
        initial_pose=settings.initial_pose,
        noise_model=settings.noise_model,
    )
    pose = settings.start
    for text in bodies:
        pose = StepBody.from_json(text).apply(slam)
    return slam, pose
