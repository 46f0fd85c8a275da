"""The SE(2) model behind the common interface (:mod:`..interface`), within a caller's bounds."""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from dataclasses import replace
from typing import Any

from ...errors import UnsupportedByModel
from ..interface import SLAM, LinearSLAM, Outliers, Resolved, as_sent, decoded
from ..validation import UNBOUNDED, Bounds
from .settings import SE2Settings, SE2Step, TruncatedLeastSquares
from .slam import SE2SLAM, check


class SE2Model:
    name = "se2"
    closes_loops = True

    def __init__(self, settings: SE2Settings) -> None:
        self.settings = settings

    @classmethod
    def parse(cls, raw: Mapping[str, Any], bounds: Bounds = UNBOUNDED) -> SE2Model:
        s = SE2Settings.parse(raw)
        for i, value in enumerate(s.initial_pose[:2]):
            bounds.coordinate(value, f"initial_pose[{i}]")
        if s.world_size is not None:
            bounds.coordinate(s.world_size, "world_size")
        for name in ("prior_noise", "motion_noise", "measurement_noise", "loop_closure_noise"):
            for i, sigma in enumerate(getattr(s, name) or ()):
                bounds.noise(sigma, f"{name}[{i}]")
        return cls(s)

    def __eq__(self, other: object) -> bool:
        return isinstance(other, SE2Model) and other.settings == self.settings

    def __hash__(self) -> int:
        return hash(self.settings)

    def to_dict(self) -> dict[str, Any]:
        return self.settings.to_dict()

    def parse_step(self, raw: Mapping[str, Any], bounds: Bounds = UNBOUNDED) -> SE2Step:
        step = self.settings.parse_step(raw)
        if bounds is not UNBOUNDED:
            _bounded(step, bounds)
        return step

    def decode_step(self, text: str) -> SE2Step:
        return self.settings.parse_step(json.loads(text))

    def check(self, step: SE2Step, k: int) -> None:
        check(step, k)

    def resolve(self, slam: SLAM, steps: Sequence[SE2Step]) -> list[Resolved[SE2Step]]:
        return as_sent(steps)  # every sighting names its landmark: nothing to decide

    def decode_resolved(self, sent: str, resolved: str | None) -> Resolved[SE2Step]:
        return decoded(self.decode_step(sent), resolved, self._with_ids)

    @staticmethod
    def _with_ids(step: SE2Step, ids: tuple[str | None, ...]) -> SE2Step:
        """``step`` with its sightings' decided ids; a sighting kept aside (None) is left out."""
        sightings = (replace(m, landmark=i) for m, i in zip(step.measurements, ids, strict=True) if i is not None)
        return replace(step, measurements=tuple(sightings))

    def loop_closures(self, step: SE2Step) -> tuple[int, ...]:
        return tuple(c.pose for c in step.loop_closures)

    def outliers(self, slam: SLAM) -> Outliers | None:
        """``slam.outliers()`` with ``robust: {"kernel": "tls"}``; None with another kernel or none."""
        if not isinstance(self.settings.robust, TruncatedLeastSquares):
            return None
        assert isinstance(slam, SE2SLAM)
        return slam.outliers()

    def linear(self, slam: SLAM) -> LinearSLAM:
        raise UnsupportedByModel(
            self.name,
            "the se2 model has no linear Ω and ξ: its system is nonlinear, relinearized at each estimate "
            "(its marginal covariances come with the estimate)",
        )

    def new(self) -> SE2SLAM:
        return SE2SLAM(self.settings)


def _bounded(step: SE2Step, bounds: Bounds) -> None:
    """Lengths within ``bounds.max_coordinate``, sigmas within the noise bounds (angles are wrapped anyway)."""
    for i, m in enumerate(step.measurements):
        bounds.coordinate(m.range, f"measurements[{i}][1] (range)")
        for j, sigma in enumerate(m.sigmas or ()):
            bounds.noise(sigma, f"measurements[{i}][{3 + j}]")
    for i, c in enumerate(step.loop_closures):
        bounds.coordinate(c.dx, f"loop_closures[{i}][1] (dx)")
        bounds.coordinate(c.dy, f"loop_closures[{i}][2] (dy)")
        for j, sigma in enumerate(c.sigmas or ()):
            bounds.noise(sigma, f"loop_closures[{i}][{4 + j}]")
    bounds.coordinate(step.motion[0], "motion[0]")
    bounds.coordinate(step.motion[1], "motion[1]")
    for j, sigma in enumerate(step.motion_noise or ()):
        bounds.noise(sigma, f"motion_noise[{j}]")
