"""SE2SLAM: the class the service talks to for the SE(2) model, one step at a time."""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np
from sksparse.cholmod import cholesky_AAt

from ...errors import InvalidInput
from .geometry import compose
from .graph import FactorGraph
from .settings import SE2Settings, SE2Step
from .solver import Solver


def check(step: SE2Step, k: int) -> None:
    """InvalidInput unless every loop closure of step ``k`` is to an earlier pose."""
    for i, closure in enumerate(step.loop_closures):
        if closure.pose >= k:
            raise InvalidInput(f"loop_closures[{i}][0] (pose) must name an earlier pose (0..{k - 1}),"
                               f" got {closure.pose}")


class SE2SLAM:
    """The maximum a posteriori of poses and landmarks after every step (see solver.py)."""

    def __init__(self, settings: SE2Settings) -> None:
        self.settings = settings
        kernel = None if settings.robust is None else settings.robust.function
        self.graph = FactorGraph(np.array(settings.initial_pose), np.array(settings.prior_noise), kernel)
        self.solver = Solver()
        self.landmark_ids: list[str] = []
        self._landmark_index: dict[str, int] = {}
        self._closures: list[tuple[int, int]] = []

    @property
    def steps(self) -> int:
        return self.graph.pose_rows.n - 1

    def step(self, raw: Mapping[str, Any]) -> tuple[float, float, float]:
        return self.apply(self.settings.parse_step(raw))

    def apply(self, step: SE2Step) -> tuple[float, float, float]:
        """Add step k's factors (sightings and loop closures at p_k, the motion to p_{k+1}), then settle."""
        k = self.steps
        check(step, k)
        s = self.settings
        g = self.graph
        robust = s.robust is not None
        counts = g.counts()
        pose = g.poses[k].copy()
        if step.measurements:
            index = np.empty((len(step.measurements), 2), dtype=np.int64)
            index[:, 0] = k
            measured = np.array([(m.range, m.bearing) for m in step.measurements])
            for i, m in enumerate(step.measurements):
                found = self._landmark_index.get(m.landmark)
                if found is None:  # a first sighting places the landmark where it was seen: a leaf
                    local = np.array([[m.range * np.cos(m.bearing), m.range * np.sin(m.bearing), 0.0]])
                    found = g.add_landmark(compose(pose[None], local)[0, :2])
                    self._landmark_index[m.landmark] = found
                    self.landmark_ids.append(m.landmark)
                index[i, 1] = found
            sigmas = np.array([m.sigmas or s.measurement_noise for m in step.measurements])
            g.add_sightings(index, measured, sigmas, np.full(len(index), robust))
        if step.loop_closures:
            c = step.loop_closures
            g.add_betweens(np.array([(x.pose, k) for x in c]), np.array([(x.dx, x.dy, x.dtheta) for x in c]),
                           np.array([x.sigmas or s.closure_noise for x in c]), np.full(len(c), robust))
            self._closures.extend((x.pose, k) for x in c)
        motion = np.array([step.motion])
        g.add_pose(compose(pose[None], motion)[0])
        g.add_betweens(np.array([(k, k + 1)]), motion, np.array([step.motion_noise or s.motion_noise]),
                       np.zeros(1, dtype=bool))
        try:
            first_offset = int(g.pose_offset.view[k + 1, 0]) if g.landmark_rows.n == counts[1] else \
                int(g.landmark_offset.view[counts[1], 0])
            leaves = not step.loop_closures and len(step.measurements) == g.landmark_rows.n - counts[1]
            self.solver.settle(g, counts[2], counts[3], first_offset, leaves)
        except BaseException:  # nothing of the step stays (e.g. CHOLMOD gave up, or an interrupt)
            self.solver.forget(counts[0], counts[1])
            self._undo(counts, len(self.landmark_ids) - (g.landmark_rows.n - counts[1]))
            raise
        return tuple(float(v) for v in g.poses[k + 1])  # type: ignore[return-value]

    def _undo(self, counts: tuple[int, int, int, int], landmarks: int) -> None:
        for name in self.landmark_ids[landmarks:]:
            del self._landmark_index[name]
        del self.landmark_ids[landmarks:]
        self._closures = [(j, k) for j, k in self._closures if k < counts[0] - 1]
        self.graph.truncate(counts)

    # -- reading ----------------------------------------------------------------

    def poses(self) -> np.ndarray:
        return self.graph.poses.copy()

    def landmarks(self, ids: Iterable[str] | None = None) -> dict[str, tuple[float, float]]:
        points = self.graph.landmarks
        if ids is not None:
            return {name: (float(points[i, 0]), float(points[i, 1])) for name in ids
                    for i in (self._landmark_index[name],)}
        return {name: (float(points[i, 0]), float(points[i, 1])) for i, name in enumerate(self.landmark_ids)}

    def loop_closures(self) -> list[tuple[int, int]]:
        return list(self._closures)

    def error(self) -> float:
        return self.graph.error()

    def _marginals(self, offsets: np.ndarray, width: int) -> np.ndarray:
        """Blocks of (J'J)⁻¹ at the current estimate for the variables at ``offsets``, (k, width, width)."""
        a, _, _ = self.graph.linearize()
        factor = cholesky_AAt(a)
        columns = (offsets[:, None] + np.arange(width)).ravel()
        unit = np.zeros((self.graph.dim, len(columns)))
        unit[columns, np.arange(len(columns))] = 1.0
        solved = factor(unit)[columns].reshape(len(offsets), width, len(offsets), width)
        return np.stack([solved[i, :, i, :] for i in range(len(offsets))])

    def pose_covariance(self) -> np.ndarray:
        return self._marginals(self.graph.pose_offset.view[-1:, 0], 3)[0]

    def landmark_covariances(self) -> dict[str, np.ndarray]:
        if not self.landmark_ids:
            return {}
        blocks = self._marginals(self.graph.landmark_offset.view[:, 0], 2)
        return dict(zip(self.landmark_ids, blocks, strict=False))

    def nbytes(self, steps: Sequence[SE2Step] = ()) -> int:
        """About the bytes held; with ``steps``, about what they would be after them (their factors and
        variables at the graph's present bytes per factor and variable)."""
        held = self.graph.nbytes + self.solver.nbytes + 64 * len(self.landmark_ids) + 16 * len(self._closures)
        grown = sum(len(s.measurements) + len(s.loop_closures) + 2 for s in steps)  # factors and new poses, at most
        return held + grown * (held // max(1, self.steps + len(self.landmark_ids) + len(self._closures)) + 64)
