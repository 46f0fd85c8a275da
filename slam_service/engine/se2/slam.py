"""SE2SLAM: the class the service talks to for the SE(2) model, one step at a time."""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np

from ...errors import InvalidInput
from .geometry import compose
from .graph import Checkpoint, FactorGraph
from .outliers import Decisions
from .settings import RobustKernel, SE2Settings, SE2Step, TruncatedLeastSquares
from .solver import Solver
from .variables import Key, LandmarkKey, PoseKey


def check(step: SE2Step, k: int) -> None:
    """InvalidInput unless every loop closure of step ``k`` is to an earlier pose."""
    for i, closure in enumerate(step.loop_closures):
        if closure.pose >= k:
            raise InvalidInput(f"loop_closures[{i}][0] (pose) must name an earlier pose (0..{k - 1}),"
                               f" got {closure.pose}")


def _number(key: Key) -> int:
    assert isinstance(key, PoseKey)
    return key.index


def _name(key: Key) -> str:
    assert isinstance(key, LandmarkKey)
    return key.id


class SE2SLAM:
    """The maximum a posteriori of poses and landmarks after every step (see solver.py).

    Its variables are keyed: p_k is ``PoseKey(k)``, the landmark the client calls "a" is
    ``LandmarkKey("a")``.
    """

    def __init__(self, settings: SE2Settings) -> None:
        self.settings = settings
        robust = settings.robust
        kernel = robust.function if isinstance(robust, RobustKernel) else None
        self.graph = FactorGraph(np.array(settings.initial_pose), np.array(settings.prior_noise), kernel)
        self.solver = Solver()
        self.tls = (Decisions(self.graph, robust.probability)
                    if isinstance(robust, TruncatedLeastSquares) else None)
        self._closures: list[tuple[int, int]] = []

    @property
    def steps(self) -> int:
        return self.graph.variables.poses.n - 1

    @property
    def landmark_ids(self) -> list[str]:
        """The landmarks' ids in the order they were first seen."""
        return [key.id for key in self.graph.variables.landmarks.keys if isinstance(key, LandmarkKey)]

    def step(self, raw: Mapping[str, Any]) -> tuple[float, float, float]:
        return self.apply(self.settings.parse_step(raw))

    def apply(self, step: SE2Step) -> tuple[float, float, float]:
        """Add step k's factors (sightings and loop closures at p_k, the motion to p_{k+1}), then settle."""
        k = self.steps
        check(step, k)
        s = self.settings
        g = self.graph
        v = g.variables
        robust = s.robust is not None
        checkpoint = g.checkpoint()
        at = v.row(PoseKey(k))
        pose = g.poses[at].copy()
        if step.measurements:
            index = np.empty((len(step.measurements), 2), dtype=np.int64)
            index[:, 0] = at
            measured = np.array([(m.range, m.bearing) for m in step.measurements])
            for i, m in enumerate(step.measurements):
                key = LandmarkKey(m.landmark)
                if key not in v:  # a first sighting places the landmark where it was seen: a leaf
                    local = np.array([[m.range * np.cos(m.bearing), m.range * np.sin(m.bearing), 0.0]])
                    v.add(key, compose(pose[None], local)[0, :2])
                index[i, 1] = v.row(key)
            sigmas = np.array([m.sigmas or s.measurement_noise for m in step.measurements])
            g.bearing_range.add(index, measured, sigmas, np.full(len(index), robust))
        if step.loop_closures:
            c = step.loop_closures
            g.between.add(np.array([(v.row(PoseKey(x.pose)), at) for x in c]),
                          np.array([(x.dx, x.dy, x.dtheta) for x in c]),
                          np.array([x.sigmas or s.closure_noise for x in c]), np.full(len(c), robust))
            self._closures.extend((x.pose, k) for x in c)
        motion = np.array([step.motion])
        after = v.add(PoseKey(k + 1), compose(pose[None], motion)[0])
        g.between.add(np.array([(at, after)]), motion, np.array([step.motion_noise or s.motion_noise]),
                      np.zeros(1, dtype=bool))
        try:
            seen = v.landmarks.n - checkpoint.variables[v.position(LandmarkKey)]
            leaves = not step.loop_closures and len(step.measurements) == seen
            weights = None if self.tls is None else [kind.weights.view.copy() for kind in self.tls.kinds]
            self.solver.settle(g, checkpoint, leaves)
            if self.tls is not None:
                self.tls.decide(g, self.solver, k, checkpoint)
            self.solver.verify(g)
        except BaseException:  # nothing of the step stays (e.g. CHOLMOD gave up, or an interrupt)
            self.solver.forget(checkpoint)
            self._undo(checkpoint)
            if self.tls is not None and weights is not None:  # the old factors' decisions as they were
                for kind, w in zip(self.tls.kinds, weights, strict=True):
                    kind.weights.view[: len(w)] = w[: kind.n]
            raise
        return tuple(float(x) for x in g.poses[after])  # type: ignore[return-value]

    def _undo(self, checkpoint: Checkpoint) -> None:
        steps = checkpoint.variables[self.graph.variables.position(PoseKey)] - 1
        self._closures = [(j, k) for j, k in self._closures if k < steps]
        if self.tls is not None:
            self.tls.truncate(checkpoint, self.graph)
        self.graph.truncate(checkpoint)

    # -- reading ----------------------------------------------------------------

    def poses(self) -> np.ndarray:
        return self.graph.poses.copy()

    def landmarks(self, ids: Iterable[str] | None = None) -> dict[str, tuple[float, float]]:
        points = self.graph.landmarks
        v = self.graph.variables
        if ids is not None:
            return {name: (float(points[i, 0]), float(points[i, 1])) for name in ids
                    for i in (v.row(LandmarkKey(name)),)}
        return {name: (float(points[i, 0]), float(points[i, 1])) for i, name in enumerate(self.landmark_ids)}

    def loop_closures(self) -> list[tuple[int, int]]:
        return list(self._closures)

    def outliers(self) -> dict[str, list[list[int | str]]]:
        """The factors judged outliers now (none without ``tls``): loop closures as [j, k] (pose j seen
        from pose k), sightings as [k, landmark id], each in the order the factors arrived."""
        out: dict[str, list[list[int | str]]] = {"loop_closures": [], "measurements": []}
        if self.tls is None:
            return out
        g = self.graph
        poses = g.variables.poses.keys
        for j, k in g.between.index.view[self.tls.outlier(g.between)]:
            out["loop_closures"].append([_number(poses[j]), _number(poses[k])])
        names = g.variables.landmarks.keys
        for k, i in g.bearing_range.index.view[self.tls.outlier(g.bearing_range)]:
            out["measurements"].append([_number(poses[k]), _name(names[i])])
        return out

    def error(self) -> float:
        return self.graph.error()

    def covariance(self, keys: Sequence[Key]) -> np.ndarray:
        """The joint marginal covariance of the variables ``keys`` (PoseKey: x, y, θ; LandmarkKey:
        x, y), (Σ dims × Σ dims) in the order of the keys.

        From the solver's kept Cholesky factor, not refactored (see ``Solver.covariance``): the
        inverse of the information Σ JᵢᵀWᵢJᵢ with every factor linearized at the solver's
        linearization point x̄ (robust rows weighted at x̄ too), not at the estimate x̄ ⊕ δ; the
        two differ by O(‖δ‖), which the solver keeps small (x's error within 1 + τ of a bound
        of the optimum, else it relinearizes). KeyError for a key not in the graph.
        """
        columns = [offset + np.arange(dim) for offset, dim in map(self.graph.variables.offset, keys)]
        return self.solver.covariance(self.graph, np.concatenate(columns) if columns else np.zeros(0, np.int64))

    def pose_covariance(self) -> np.ndarray:
        """The newest pose's covariance (3 × 3), see ``covariance``."""
        return self.covariance([PoseKey(self.steps)])

    def landmark_covariances(self) -> dict[str, np.ndarray]:
        """Each landmark's own covariance (2 × 2; the diagonal blocks of their joint one), see ``covariance``."""
        ids = self.landmark_ids
        joint = self.covariance([LandmarkKey(name) for name in ids])
        return {name: joint[2 * i:2 * i + 2, 2 * i:2 * i + 2] for i, name in enumerate(ids)}

    def nbytes(self, steps: Sequence[SE2Step] = ()) -> int:
        """About the bytes held; with ``steps``, about what they would be after them (their factors and
        variables at the graph's present bytes per factor and variable)."""
        landmarks = self.graph.variables.landmarks.n
        held = self.graph.nbytes + self.solver.nbytes + 64 * landmarks + 16 * len(self._closures)
        grown = sum(len(s.measurements) + len(s.loop_closures) + 2 for s in steps)  # factors and new poses, at most
        return held + grown * (held // max(1, self.steps + landmarks + len(self._closures)) + 64)
