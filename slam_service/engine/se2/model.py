"""The SE(2) model behind the common interface (:mod:`..interface`), within a caller's bounds.

Sightings without ids (``[null, range, bearing]``) are decided in the resolve phase
(:meth:`SE2Model.decide`, :mod:`..association`), from the estimate before the step.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from dataclasses import replace
from typing import Any

import numpy as np

from ...errors import UnsupportedByModel
from .. import association
from ..interface import SLAM, LinearSLAM, Outliers, Resolved, decoded, in_turn
from ..validation import MADE_UP, UNBOUNDED, Bounds
from .settings import SE2Settings, SE2Step, TruncatedLeastSquares
from .slam import SE2SLAM, check
from .variables import Key, LandmarkKey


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
        """Each step's sightings without ids decided (:meth:`decide`), step i as following steps < i
        (:func:`..interface.in_turn`)."""
        return in_turn(self.engine(slam), steps, self.decide, self._with_ids)

    def decide(self, slam: SE2SLAM, step: SE2Step, joint: bool = True) -> tuple[str | None, ...]:
        """The id of each of ``step``'s sightings, as step k = ``slam.steps`` after ``slam``'s.

        A named sighting keeps its id. The unnamed ones are decided together from the estimate before
        the step (:func:`..association.identify`): range-bearing from the pose x_r = (t, θ) = p_k;
        candidates the landmarks whose mean lies within the bound of a sighting's gate (a vectorized
        O(L) pass over the landmarks' means and σ bounds, ``SE2SLAM.landmark_sd``); the joint
        covariance of (p_k, candidates) read from the solver's factor (``SE2SLAM.joint_covariance``);
        JCBB with the session's gates (``joint=False``: nearest neighbour, the benchmark's peer), never
        pairing a landmark named elsewhere in the step; an unpaired sighting within the new-landmark gate
        of a candidate is kept aside (None), else it is a new landmark ``~k.i``.
        """
        s = self.settings
        unnamed = [i for i, m in enumerate(step.measurements) if m.landmark is None]
        named = {m.landmark for m in step.measurements if m.landmark is not None}
        ids: list[str | None] = [m.landmark for m in step.measurements]
        decided: list[str | None] = [f"{MADE_UP}{slam.steps}.{i}" for i in unnamed]
        known = _Ids(slam.graph.variables.landmarks.keys)  # ``landmark_ids`` builds every id: O(L) a step
        if len(known) and unnamed:
            sightings = [step.measurements[i] for i in unnamed]
            z = np.array([(m.range, m.bearing) for m in sightings])
            noise = np.array([np.diag(np.square(m.sigmas or s.measurement_noise)) for m in sightings])
            decided = association.identify(
                RANGE_BEARING, slam.graph.poses[slam.steps].copy(), slam.pose_covariance(), known,
                slam.graph.landmarks.copy(), slam.landmark_sd(), z, noise, decided,  # type: ignore[arg-type]
                lambda at: slam.joint_covariance([known[c] for c in at.tolist()]), named,
                s.association_probability, s.new_landmark_probability, joint=joint,
                confidence=s.association_confidence,
            )
        for i, given in zip(unnamed, decided, strict=True):
            ids[i] = given
        return tuple(ids)

    def decode_resolved(self, sent: str, resolved: str | None) -> Resolved[SE2Step]:
        return decoded(self.decode_step(sent), resolved, self._with_ids)

    @staticmethod
    def _with_ids(step: SE2Step, ids: tuple[str | None, ...]) -> SE2Step:
        """``step`` with its sightings' decided ids; a sighting kept aside (None) is left out (its index
        kept in ``aside``)."""
        sightings = (replace(m, landmark=i) for m, i in zip(step.measurements, ids, strict=True) if i is not None)
        aside = tuple(k for k, i in enumerate(ids) if i is None)
        return replace(step, measurements=tuple(sightings), aside=aside, decided=True)

    def loop_closures(self, step: SE2Step) -> tuple[int, ...]:
        return tuple(c.pose for c in step.loop_closures)

    def outliers(self, slam: SLAM, step: int | None = None) -> Outliers | None:
        """``slam.outliers(step)`` with ``robust: {"kernel": "tls"}``; None with another kernel or none."""
        if not isinstance(self.settings.robust, TruncatedLeastSquares):
            return None
        assert isinstance(slam, SE2SLAM)
        return slam.outliers(step)

    def linear(self, slam: SLAM) -> LinearSLAM:
        raise UnsupportedByModel(
            self.name,
            "the se2 model has no linear Ω and ξ: its system is nonlinear, relinearized at each estimate "
            "(its marginal covariances come with the estimate)",
        )

    def engine(self, slam: SLAM) -> SE2SLAM:
        if not isinstance(slam, SE2SLAM):
            raise TypeError(f"the se2 model's engine is an SE2SLAM, got {type(slam).__name__}")
        return slam

    def new(self) -> SE2SLAM:
        return SE2SLAM(self.settings)


RANGE_BEARING = association.RangeBearing()  # stateless


class _Ids:
    """The landmarks' ids in first-sighting order, each read when asked (``association.Indexed``)."""

    def __init__(self, keys: Sequence[Key]) -> None:
        self.keys = keys

    def __len__(self) -> int:
        return len(self.keys)

    def __getitem__(self, position: int) -> str:
        key = self.keys[position]
        assert isinstance(key, LandmarkKey)
        return key.id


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
