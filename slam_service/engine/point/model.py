"""The notebook's point model behind the common interface (:mod:`..interface`).

:class:`GraphSLAM` keeps its own interface (positional steps, ids as given);
here steps are objects as ``POST /steps`` takes them, and landmark ids are text,
so that 5 and "5" are one landmark.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np
import scipy.sparse as sp

from ..interface import SLAM, Resolved, as_sent, decoded
from ..validation import UNBOUNDED, Bounds, fields
from .graph_slam import CONSTRAINT_BYTES, GraphSLAM
from .settings import Settings, Step

STEP_FIELDS = ("measurements", "motion", "motion_noise")


class PointModel:
    name = "point"
    closes_loops = False  # revisiting is re-sighting a landmark

    def __init__(self, settings: Settings) -> None:
        self.settings = settings

    @classmethod
    def parse(cls, raw: Mapping[str, Any], bounds: Bounds = UNBOUNDED) -> PointModel:
        return cls(Settings.parse(raw, bounds))

    def __eq__(self, other: object) -> bool:
        return isinstance(other, PointModel) and other.settings == self.settings

    def __hash__(self) -> int:
        return hash(self.settings)

    def to_dict(self) -> dict[str, Any]:
        return {"model": self.name, **self.settings.to_dict()}

    def parse_step(self, raw: Mapping[str, Any], bounds: Bounds = UNBOUNDED) -> Step:
        raw = fields(raw, "a step", STEP_FIELDS, ("measurements", "motion"))
        return self.settings.parse_step(
            raw["measurements"], raw["motion"], raw.get("motion_noise"), bounds=bounds, text_ids=True
        )

    def decode_step(self, text: str) -> Step:
        measurements, motion, motion_noise = json.loads(text)
        return self.settings.parse_step(measurements, motion, motion_noise, text_ids=True)

    def check(self, step: Step, k: int) -> None:
        """Any parsed step can be any step: a sighting may be of a new landmark or an old one."""

    def resolve(self, slam: SLAM, steps: Sequence[Step]) -> list[Resolved[Step]]:
        return as_sent(steps)  # every sighting names its landmark: nothing to decide

    def decode_resolved(self, sent: str, resolved: str | None) -> Resolved[Step]:
        return decoded(self.decode_step(sent), resolved, self._with_ids)

    @staticmethod
    def _with_ids(step: Step, ids: tuple[str | None, ...]) -> Step:
        """``step`` with its sightings' decided ids; a sighting kept aside (None) is left out."""
        sightings = (m._replace(landmark=i) for m, i in zip(step.measurements, ids, strict=True) if i is not None)
        return step._replace(measurements=tuple(sightings))

    def loop_closures(self, step: Step) -> tuple[int, ...]:
        return ()  # revisiting is re-sighting a landmark

    def linear(self, slam: SLAM) -> PointSLAM:
        if not isinstance(slam, PointSLAM):
            raise TypeError(f"the point model's engine is a PointSLAM, got {type(slam).__name__}")
        return slam

    def new(self) -> PointSLAM:
        return PointSLAM(self)


class PointSLAM:
    """:class:`GraphSLAM` with steps as objects and ids as text."""

    def __init__(self, model: PointModel) -> None:
        s = model.settings
        self.model = model
        self.graph = GraphSLAM(
            s.world_size, s.motion_noise, s.measurement_noise, initial_pose=s.initial_pose, noise_model=s.noise_model
        )

    @property
    def steps(self) -> int:
        return self.graph.steps

    @property
    def landmark_ids(self) -> list[str]:
        return self.graph.landmark_ids  # type: ignore[return-value]  # text: every step came through parse_step

    def apply(self, step: Step) -> tuple[float, float]:
        return self.graph.apply(step)

    def step(self, raw: Mapping[str, Any]) -> tuple[float, float]:
        return self.graph.apply(self.model.parse_step(raw))

    def poses(self) -> np.ndarray:
        return self.graph.poses()

    def landmarks(self, ids: Iterable[str] | None = None) -> dict[str, tuple[float, float]]:
        return self.graph.landmarks(ids)  # type: ignore[return-value]

    def pose_covariance(self) -> np.ndarray:
        return self.graph.pose_covariance()

    def landmark_covariances(self) -> dict[str, np.ndarray]:
        return self.graph.landmark_covariances()  # type: ignore[return-value]

    def loop_closures(self) -> list[tuple[int, int]]:
        return []  # the point model has none: revisiting is re-sighting a landmark

    def information(self) -> tuple[sp.csr_matrix, np.ndarray]:
        return self.graph.information()

    def nbytes(self, steps: Sequence[Step] = ()) -> int:
        if not steps:
            return self.graph.nbytes()
        # The steps as one: a sighting of each landmark they see (what the active set and the prior grow by),
        # and the constraints of the other sightings and motions on top.
        sightings = [m for step in steps for m in step.measurements]
        distinct = tuple({m.landmark: m for m in sightings}.values())
        merged = steps[0]._replace(measurements=distinct)
        others = len(sightings) - len(distinct) + len(steps) - 1
        return self.graph.nbytes(merged) + CONSTRAINT_BYTES * others
