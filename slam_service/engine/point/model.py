"""The notebook's point model behind the common interface (:mod:`..interface`).

:class:`GraphSLAM` keeps its own interface (positional steps, ids as given);
here steps are objects as ``POST /steps`` takes them, and landmark ids are text,
so that 5 and "5" are one landmark.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np
import scipy.sparse as sp

from .. import association
from ..interface import SLAM, Outliers, Resolved, decoded, in_turn
from ..validation import MADE_UP, UNBOUNDED, Bounds, fields
from .frontier import Frontier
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
        """Each step's sightings without ids decided (:meth:`decide`), step i as following steps < i
        (:func:`..interface.in_turn`)."""
        return in_turn(self.linear(slam), steps, self.decide, self._with_ids)

    def decide(self, slam: PointSLAM, step: Step) -> tuple[str | None, ...]:
        """The id of each of ``step``'s sightings, as step ``slam.steps`` after ``slam``'s.

        A named sighting keeps its id. The unnamed ones are decided together: candidates are the
        landmarks whose estimate could pass a sighting's gate (a true bound for this linear model);
        JCBB pairs them jointly from the exact covariance of (p_k, candidates), never with one named
        elsewhere in the step (mutual exclusion); an unpaired sighting is kept aside (None) when it lies
        within the new-landmark gate of a candidate, else it is a new landmark ``~k.i``.
        """
        s, graph = self.settings, slam.graph
        unnamed = [i for i, m in enumerate(step.measurements) if m.landmark is None]
        named = {m.landmark for m in step.measurements if m.landmark is not None}
        ids: list[str | None] = [m.landmark for m in step.measurements]  # type: ignore[misc]
        known = slam.landmark_ids
        decided: list[str | None] = [f"{MADE_UP}{slam.steps}.{i}" for i in unnamed]
        if known:
            z = np.array([[step.measurements[i].dx, step.measurements[i].dy] for i in unnamed])
            noise = np.array([step.measurements[i].variance * np.eye(2) for i in unnamed])
            pose, pose_covariance = np.array(graph.pose()), graph.pose_covariance()
            near, means = slam.near(pose, pose_covariance, z, noise, s.new_landmark_probability)

            def joint_covariance(at: np.ndarray) -> np.ndarray:
                """The exact covariance of (p_k, the candidates ``at``), which also makes their bounds exact."""
                joint = graph.joint_covariance([known[c] for c in near[at].tolist()])
                slam.tighten(near[at], np.diag(joint)[2::2])
                return joint

            decided = association.identify(
                association.LINEAR, pose, pose_covariance, [known[c] for c in near.tolist()],
                means, np.sqrt(slam.variance_bound[near]),
                z, noise, decided, joint_covariance, named,  # type: ignore[arg-type]  # text ids
                s.association_probability, s.new_landmark_probability, slack=1.0,
                confidence=s.association_confidence,
            )
        for i, given in zip(unnamed, decided, strict=True):
            ids[i] = given
        return tuple(ids)

    def decode_resolved(self, sent: str, resolved: str | None) -> Resolved[Step]:
        return decoded(self.decode_step(sent), resolved, self._with_ids)

    @staticmethod
    def _with_ids(step: Step, ids: tuple[str | None, ...]) -> Step:
        """``step`` with its sightings' decided ids; a sighting kept aside (None) is left out (its index
        kept in ``aside``)."""
        sightings = (m._replace(landmark=i) for m, i in zip(step.measurements, ids, strict=True) if i is not None)
        aside = tuple(k for k, i in enumerate(ids) if i is None)
        return step._replace(measurements=tuple(sightings), aside=aside)

    def loop_closures(self, step: Step) -> tuple[int, ...]:
        return ()  # revisiting is re-sighting a landmark

    def outliers(self, slam: SLAM, step: int | None = None) -> Outliers | None:
        return None  # every factor pulls: no robust setting

    def linear(self, slam: SLAM) -> PointSLAM:
        if not isinstance(slam, PointSLAM):
            raise TypeError(f"the point model's engine is a PointSLAM, got {type(slam).__name__}")
        return slam

    def new(self) -> PointSLAM:
        return PointSLAM(self)


class PointSLAM:
    """:class:`GraphSLAM` with steps as objects and ids as text; sightings without ids decided."""

    def __init__(self, model: PointModel) -> None:
        s = model.settings
        self.model = model
        self.graph = GraphSLAM(
            s.world_size, s.motion_noise, s.measurement_noise, initial_pose=s.initial_pose, noise_model=s.noise_model
        )
        self._associations: list[list[str | None]] = []
        # per landmark (first-sighting order) its marginal variance per axis as last known: it only shrinks
        self.variance_bound = np.empty(0)
        # the prior's landmarks by their prior means m₀, from the first decision after a fold (None: not yet)
        self._index: association.SpatialIndex | None = None
        self._index_sd = np.empty(0)  # the σ bounds the index was built with: at least the prior's √Σ₀_jj

    @property
    def frontier(self) -> Frontier:
        return self.graph.frontier

    @property
    def steps(self) -> int:
        return self.graph.steps

    @property
    def landmark_ids(self) -> list[str]:
        return self.graph.landmark_ids  # type: ignore[return-value]  # text: every step came through parse_step

    @property
    def landmark_count(self) -> int:
        return self.graph.landmark_count

    def knows(self, landmark: str) -> bool:
        return self.graph.knows(landmark)

    def apply(self, step: Step) -> tuple[float, float]:
        """Apply a parsed step; its sightings without ids are decided first (the model's resolve)."""
        if step.unnamed:
            step = self.model.resolve(self, [step])[0].step
        before, pose = self.graph.landmark_count, self.graph.pose_variance()
        pose_k1 = self.graph.apply(step)
        if self.frontier.active.size <= 2:  # a fold (or nothing seen since one): the prior's means are new
            self._index = None
        made = self.graph.landmark_ids_since(before)  # not landmark_ids: a copy of every id, each step
        if made:  # a new landmark's variance now: p_k's and that of its first sighting in the step
            first = {m.landmark: m.variance for m in reversed(step.measurements)}
            self.variance_bound = np.concatenate([self.variance_bound, [pose + first[i] for i in made]])
        self._associations.append(step.associations())  # type: ignore[arg-type]  # text ids
        return pose_k1

    def step(self, raw: Mapping[str, Any]) -> tuple[float, float]:
        return self.apply(self.model.parse_step(raw))

    def associations(self) -> list[list[str | None]]:
        """Per step so far, the id each of its sightings was given, in order (the client's own where it
        named one; None: kept aside)."""
        return [list(ids) for ids in self._associations]

    def variance_bounds(self) -> dict[str, float]:
        """Each landmark's marginal variance per axis as last known (``variance_bound``), a bound above the
        exact one: a marginal variance only shrinks as constraints are added. Known at a landmark's first
        sighting (p_k's variance plus the sighting's) and made exact whenever the landmark is a candidate
        (:meth:`tighten`), so nothing here grows with the map (the exact read over a dense prior costs
        O(L |a|) a step, over a sparse one a factorization of the whole problem)."""
        return dict(zip(self.landmark_ids, self.variance_bound.tolist(), strict=True))

    def near(self, pose: np.ndarray, pose_covariance: np.ndarray, z: np.ndarray, noise: np.ndarray,
             probability: float) -> tuple[np.ndarray, np.ndarray]:
        """The landmarks that pass the candidate bound of sightings z (m, 2) from ``pose``,
        |p + z_i - l_j| ≤ k (reach_i + σ_j), k = √χ²₂(probability) (``association.candidates``, slack 1: a
        true bound), found without reading every landmark: their indices (ascending, first-sighting order)
        and their means (n, 2).

        Active landmarks (at most the active set's bound) are read as they are. A passive landmark's mean
        lies within s_j d of its prior mean m₀_j (``Frontier.drift``: d; s_j its σ bound when the index was
        built, at least √Σ₀_jj since a marginal only shrinks and no bound is tightened between a fold and
        the decision after it), so it can pass only when |p + z_i - m₀_j| ≤ k (reach_i + σ_j) + d s_j: the
        index over m₀ (``association.SpatialIndex``, built once per fold) finds a superset of those, the
        inequality itself keeps them, and the bound on their means now keeps exactly the landmarks the full
        pass over every landmark keeps."""
        frontier, k = self.frontier, math.sqrt(association.gate(2, probability))
        if self._index is None:
            held = frontier.prior_landmarks()
            self._index_sd = np.sqrt(self.variance_bound[:held])
            self._index = association.SpatialIndex(frontier.prior.mean[1:held + 1], self._index_sd,
                                                   k * self.model.settings.measurement_noise)
        centres = association.LINEAR.place(pose, z)
        reach = association.LINEAR.reach(z, noise, pose_covariance)
        drift = frontier.drift()
        active, _ = frontier.active_index()
        passive = np.setdiff1d(self._index.near(centres, k * reach, k + drift), active, assume_unique=True)
        gap = np.hypot(*(centres[:, None, :] - frontier.prior.mean[passive + 1][None, :, :]).transpose(2, 0, 1))
        slack = k * np.sqrt(self.variance_bound[passive]) + drift * self._index_sd[passive]
        passive = passive[(gap.reshape(len(z), -1) <= k * reach[:, None] + slack[None, :]).any(axis=0)]
        pool = np.union1d(passive, active)
        means = frontier.landmark_means_of(pool.tolist())
        at = association.candidates(association.LINEAR, pose, pose_covariance, means,
                                    np.sqrt(self.variance_bound[pool]), z, noise, probability, slack=1.0)
        return pool[at], means[at]

    def tighten(self, landmarks: np.ndarray, variances: np.ndarray) -> None:
        """Record the exact marginal variances of these landmarks (indices in first-sighting order)."""
        self.variance_bound[landmarks] = np.minimum(self.variance_bound[landmarks], variances)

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
        if len(steps) == 1 and len(steps[0].landmarks) == len(steps[0].measurements):
            return self.graph.nbytes(steps[0])  # no landmark sighted twice: the step is its own merge
        # The steps as one: a sighting of each landmark they see (what the active set and the prior grow by),
        # and the constraints of the other sightings and motions on top.
        sightings = [m for step in steps for m in step.measurements]
        distinct = tuple({m.landmark: m for m in sightings}.values())
        merged = steps[0]._replace(measurements=distinct)
        others = len(sightings) - len(distinct) + len(steps) - 1
        return self.graph.nbytes(merged) + CONSTRAINT_BYTES * others
