"""SE2SLAM: the class the service talks to for the SE(2) model, one step at a time."""

from __future__ import annotations

import copy
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any

import numpy as np

from ...errors import InvalidInput
from ..association import RangeBearing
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
        self.tls = (Decisions(self.graph, robust.probability)
                    if isinstance(robust, TruncatedLeastSquares) else None)
        self.solver = Solver(judged=self.tls is not None)
        self._closures: list[tuple[int, int]] = []
        self._associations: list[list[str | None]] = []
        # a bound above each landmark's largest marginal σ (``_reach``), kept from the first step whose ids
        # were decided on (None before)
        self._sd: list[float] | None = None
        self._read: dict[str, tuple[int, np.ndarray]] = {}  # what step k read of the estimate (a function of it)

    def __deepcopy__(self, memo: dict[int, Any]) -> SE2SLAM:
        """A copy that continues as this engine does, float for float: CHOLMOD's factor is copied by its
        own ``copy`` (it does not pickle), everything else deeply."""
        factor = self.solver.factor
        twin = type(self).__new__(type(self))
        memo[id(self)] = twin
        self.solver.factor = None
        try:
            twin.__dict__.update(copy.deepcopy(self.__dict__, memo))
        finally:
            self.solver.factor = factor
        twin.solver.factor = None if factor is None else factor.copy()
        return twin

    @property
    def steps(self) -> int:
        return self.graph.variables.poses.n - 1

    @property
    def landmark_ids(self) -> list[str]:
        """The landmarks' ids in the order they were first seen."""
        return [key.id for key in self.graph.variables.landmarks.keys if isinstance(key, LandmarkKey)]

    @property
    def landmark_count(self) -> int:
        return self.graph.variables.landmarks.n

    def knows(self, landmark: str) -> bool:
        return LandmarkKey(landmark) in self.graph.variables

    def step(self, raw: Mapping[str, Any]) -> tuple[float, float, float]:
        return self.apply(self.settings.parse_step(raw))

    def apply(self, step: SE2Step) -> tuple[float, float, float]:
        """Add step k's factors (sightings and loop closures at p_k, the motion to p_{k+1}), then settle.

        Its sightings without ids are decided first (the model's resolve)."""
        k = self.steps
        check(step, k)
        if step.unnamed:
            from .model import SE2Model  # the model makes this engine: imported here, not at the top

            step = SE2Model(self.settings).resolve(self, [step])[0].step
        if step.decided and self._sd is None:  # a session that named every landmark until now
            self._sd = self.landmark_sd().tolist()
        s = self.settings
        g = self.graph
        v = g.variables
        bounds: dict[str, float] = {}  # per landmark sighted, its bound after the step (new ones in order)
        if self._sd is not None and step.measurements:
            for m, reach in zip(step.measurements, self._reach(step.measurements), strict=True):
                name = str(m.landmark)
                known = self._sd[v.row(LandmarkKey(name))] if LandmarkKey(name) in v else reach
                bounds[name] = min(bounds.get(name, known), known, reach)
        robust = s.robust is not None
        checkpoint = g.checkpoint()
        at = v.row(PoseKey(k))
        pose = g.poses[at].copy()
        if step.measurements:
            index = np.empty((len(step.measurements), 2), dtype=np.int64)
            index[:, 0] = at
            measured = np.array([(m.range, m.bearing) for m in step.measurements])
            for i, m in enumerate(step.measurements):
                key = LandmarkKey(str(m.landmark))  # decided above: every sighting is named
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
        if self._sd is not None:
            for name, bound in bounds.items():
                row = v.row(LandmarkKey(name))
                if row < len(self._sd):
                    self._sd[row] = bound
                else:
                    self._sd.append(bound)
        self._associations.append(step.associations())
        self._read.clear()
        return tuple(float(x) for x in g.poses[after])  # type: ignore[return-value]

    def _reach(self, sightings: Sequence[Any]) -> list[float]:
        """Per sighting from p_k, a bound above the largest σ of where it puts its landmark, h⁻¹(p_k, z): its
        reach (σ_r, r (σ_b + σ_θ) and p_k's own spread; association.RangeBearing.reach), to first order.

        It bounds the landmark's marginal σ from then on: the landmark given p_k's marginal and this
        sighting alone has that spread, and every other factor only shrinks a marginal. So a landmark's
        bound is the least reach of its sightings (from the first step whose ids were decided), a function
        of the steps alone: an engine rebuilt from them keeps the same bounds, and decides the same.
        """
        z = np.array([(m.range, m.bearing) for m in sightings])
        noise = np.array([np.diag(np.square(m.sigmas or self.settings.measurement_noise)) for m in sightings])
        return RangeBearing().reach(z, noise, self.pose_covariance()).tolist()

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

    def outliers(self, step: int | None = None) -> dict[str, list[list[int | str]]]:
        """The factors judged outliers now (none without ``tls``): loop closures as [j, k] (pose j seen
        from pose k), sightings as [k, landmark id], each in the order the factors arrived. With
        ``step`` = k, only those step k brought (its loop closures [j, k] and its sightings [k, id]),
        selected over the factors' index arrays, not from the whole list."""
        out: dict[str, list[list[int | str]]] = {"loop_closures": [], "measurements": []}
        if self.tls is None or (step is not None and not 0 <= step < self.steps):
            return out
        g = self.graph
        poses = g.variables.poses.keys
        at = None if step is None else g.variables.row(PoseKey(step))
        closures = g.between.index.view
        for j, k in closures[self.tls.outlier(g.between) & (True if at is None else closures[:, 1] == at)]:
            out["loop_closures"].append([_number(poses[j]), _number(poses[k])])
        names = g.variables.landmarks.keys
        sightings = g.bearing_range.index.view
        for k, i in sightings[self.tls.outlier(g.bearing_range) & (True if at is None else sightings[:, 0] == at)]:
            out["measurements"].append([_number(poses[k]), _name(names[i])])
        return out

    def error(self) -> float:
        return self.graph.error()

    def covariance(self, keys: Sequence[Key], keep: bool = False) -> np.ndarray:
        """The joint marginal covariance of the variables ``keys`` (PoseKey: x, y, θ; LandmarkKey:
        x, y), (Σ dims × Σ dims) in the order of the keys.

        From the solver's kept Cholesky factor, not refactored (see ``Solver.covariance``): the
        inverse of the information Σ JᵢᵀWᵢJᵢ with every factor linearized at the solver's
        linearization point x̄ (robust rows weighted at x̄ too), not at the estimate x̄ ⊕ δ; the
        two differ by O(‖δ‖), which the solver keeps small (x's error within 1 + τ of a bound
        of the optimum, else it relinearizes). With ``keep`` the keys' part of the solve is kept
        for the later reads of the same factor. KeyError for a key not in the graph.
        """
        columns = [offset + np.arange(dim) for offset, dim in map(self.graph.variables.offset, keys)]
        return self.solver.covariance(self.graph, np.concatenate(columns) if columns else np.zeros(0, np.int64), keep)

    def pose_covariance(self) -> np.ndarray:
        """The newest pose's covariance (3 × 3), see ``covariance``; read once a step (resolve's read is
        apply's), its solve kept for ``joint_covariance``."""
        return self._once("pose", lambda: self.covariance([PoseKey(self.steps)], keep=True))

    def _once(self, name: str, read: Callable[[], np.ndarray]) -> np.ndarray:
        """``read()`` once a step: resolve's read is apply's (the same floats, read once)."""
        k = self.steps
        if name not in self._read or self._read[name][0] != k:
            self._read[name] = (k, read())
        return self._read[name][1].copy()

    def joint_covariance(self, ids: Sequence[str]) -> np.ndarray:
        """The joint covariance of (p_k, l_ids), p_k the newest pose, see ``covariance``: what a decision
        on step k's sightings without ids reads (its cost: one solve with the kept factor per
        candidate's column, 2 len(ids), p_k's kept from ``pose_covariance``; the factors of steps of
        leaves only pending add p_k's old ancestor's 3 columns, kept as well, and no copy of the factor)."""
        return self.covariance([PoseKey(self.steps), *(LandmarkKey(i) for i in ids)])

    def landmark_sd(self, chunk: int = 256) -> np.ndarray:
        """Per landmark (``landmark_ids``' order), a bound above its marginal's largest σ: kept once a
        step's ids were decided (the least reach of its sightings since, ``_reach``), else exact now,
        ``chunk`` landmarks a solve."""
        if self._sd is not None:
            return np.array(self._sd)
        return self._once("sd", lambda: self._exact_sd(chunk))

    def _exact_sd(self, chunk: int) -> np.ndarray:
        keys = self.graph.variables.landmarks.keys
        out = []
        for at in range(0, len(keys), chunk):
            joint = self.covariance(keys[at:at + chunk])
            n = len(joint) // 2
            own = joint.reshape(n, 2, n, 2)[np.arange(n), :, np.arange(n), :]
            out.append(np.sqrt(np.maximum(np.linalg.eigvalsh(own)[:, -1], 0.0)))
        return np.concatenate(out) if out else np.zeros(0)

    def associations(self) -> list[list[str | None]]:
        """Per step so far, the id each of its sightings was given, in order (the client's own where it
        named one, ``~k.i`` a landmark the engine made, None: kept aside)."""
        return [list(ids) for ids in self._associations]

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
