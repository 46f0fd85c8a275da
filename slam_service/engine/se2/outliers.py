"""Outlier decisions for ``robust: {"kernel": "tls"}``: truncated least squares, decided per step.

A loop closure or a sighting i (a *candidate*; the prior and the odometry are always inliers) is
an inlier when its whitened squared residual u_i = ‖r_i‖² at the estimate is at most its gate
c̄²_i = χ²_{d_i}(p) (d = 3 for a closure, 2 for a sighting). An inlier has weight s_i = 1, an
outlier s_i = 0 (it pulls nothing), and the estimate is the least-squares minimum over the
inliers: the truncated least-squares problem

    min_x  Σ_known ½‖r_i(x)‖² + Σ_candidates ½ min(‖r_i(x)‖², c̄²_i).

After each step's solve the decisions are checked against their gates: the step's new candidates
always, every candidate whenever the solver has evaluated the error at the estimate since the last
check (each relinearization, and every 1st to 4th solve: between those the estimate is the
quadratic model's, which the solver vouched for). When none contradicts its gate (an inlier above
it, an outlier below) nothing more is done: on clean data, every step, so that ``tls`` there is
the computation without a kernel plus a pass over the residuals when the solver made one. Else
graduated non-convexity (Yang, Antonante, Tzoumas, Carlone 2020, TLS case) decides an *active
set* jointly on the engine's own solver: the step's new candidates, the candidates that crossed
their gate, and the outliers whose decision changed in the last ``REVIEW`` steps (a true closure
rejected alone must be able to come back with the next closures of its loop). With every active
weight 1 first, μ₀ = min c̄²/(2u − c̄²) over the active ones above their gate, then rounds of the
surrogate's weights

    s = 1 if u ≤ μ/(μ+1) c̄²,   s = 0 if u ≥ (μ+1)/μ c̄²,   s = c̄ √(μ(μ+1)/u) − μ between,

a Gauss-Newton solve, μ ← 1.4 μ, until the weights are binary and the same as the round before.
The others keep their weights. Decisions are re-checked at the new estimate, at most ``PASSES``
times a step. A landmark left with no inlier sighting keeps its best one: alone, a sighting of a
landmark is fitted exactly (u = 0), so it is an inlier at the optimum.

Everything is a function of the steps: no clock, no randomness, rounds bounded by count.
"""

from __future__ import annotations

import numpy as np
from scipy.stats import chi2

from .factors import FactorKind
from .graph import Checkpoint, FactorGraph
from .rows import Rows
from .solver import Solver

MU_STEP = 1.4
MAX_ROUNDS = 100
PASSES = 3  # gate checks and GNC runs a step, at most
REVIEW = 20  # steps an outlier stays in the active set after its decision changed
BINARY = 1e-4  # a weight this close to 0 or 1 is decided


def surrogate_weights(u: np.ndarray, gates: np.ndarray, mu: float) -> np.ndarray:
    """GNC-TLS's weights at squared residuals u, gates c̄² and convexity μ (see the module's docstring)."""
    lower, upper = mu / (mu + 1.0) * gates, (mu + 1.0) / mu * gates
    middle = np.sqrt(gates * mu * (mu + 1.0) / np.maximum(u, 1e-300)) - mu
    return np.where(u <= lower, 1.0, np.where(u >= upper, 0.0, middle))


def _binary(w: np.ndarray) -> bool:
    return bool(np.all(np.abs(w - np.round(w)) < BINARY))


class Decisions:
    """The decisions: the candidate kinds' weights (0 or 1 between steps) and, per candidate, the
    step at which its decision last changed."""

    def __init__(self, graph: FactorGraph, probability: float) -> None:
        self.kinds: tuple[FactorKind, ...] = (graph.between, graph.bearing_range)
        self.gates = tuple(float(chi2.ppf(probability, kind.residual_width)) for kind in self.kinds)
        self.changed = [Rows(1, np.int64) for _ in self.kinds]
        self.rounds = 0  # GNC rounds run, for the benchmark
        self.checked = 0  # the solver's count of error evaluations at the last full check

    def outlier(self, kind: FactorKind) -> np.ndarray:
        """Whether each factor of ``kind`` (a candidate kind) is an outlier now."""
        return kind.robust.view[:, 0] & (kind.weights.view[:, 0] < 0.5)

    def truncate(self, checkpoint: Checkpoint, graph: FactorGraph) -> None:
        for kind, changed in zip(self.kinds, self.changed, strict=True):
            changed.truncate(min(changed.n, checkpoint.factors[graph.kinds.index(kind)]))

    def _squared(self, graph: FactorGraph, since: Checkpoint | None = None) -> list[np.ndarray]:
        """u_i = ‖r_i‖² of the factors of each candidate kind (after ``since``, all without) at the
        estimate, weights aside."""
        return [np.einsum("ij,ij->i", r, r) for r in graph.whitened(self.kinds, since)]

    def decide(self, graph: FactorGraph, solver: Solver, step: int, since: Checkpoint) -> None:
        """After step ``step``'s solve: its new candidates decided, old decisions revisited (see above)."""
        new = []
        for kind, changed in zip(self.kinds, self.changed, strict=True):
            changed.append(np.full(kind.n - changed.n, step))
            new.append(np.arange(kind.n) >= since.factors[graph.kinds.index(kind)])
        if solver.checks == self.checked:  # the estimate is the model's: the new candidates alone are checked
            u = self._squared(graph, since)
            if not any((kind.robust.view[kind.n - len(uk):, 0] & (uk > gate)).any()
                       for kind, gate, uk in zip(self.kinds, self.gates, u, strict=True)):
                return
        for _ in range(PASSES):
            u = self._squared(graph)
            self.checked = solver.checks
            crossed, active = [], []
            for kind, gate, changed, fresh, uk in zip(self.kinds, self.gates, self.changed, new, u, strict=True):
                candidate = kind.robust.view[:, 0]
                inlier = kind.weights.view[:, 0] >= 0.5
                cross = candidate & np.where(inlier, uk > gate, uk <= gate)
                recent = candidate & ~inlier & (changed.view[:, 0] >= step - REVIEW)
                crossed.append(cross)
                active.append(cross | (candidate & fresh) | recent)
            if not any(c.any() for c in crossed):
                return
            self._gnc(graph, solver, [np.flatnonzero(a) for a in active], step)
        self.checked = solver.checks

    def _set(self, rows: list[np.ndarray], weights: list[np.ndarray], u: list[np.ndarray]) -> None:
        for kind, r, w in zip(self.kinds, rows, weights, strict=True):
            if len(r):
                kind.set_weights(r, w)
        self._hold_landmarks(u[1])

    def _hold_landmarks(self, u: np.ndarray) -> None:
        """A landmark whose every sighting has weight 0 gets its best one back at weight 1."""
        sightings = self.kinds[1]
        if not sightings.n:
            return
        landmark = sightings.index.view[:, 1]
        weights = sightings.weights.view[:, 0]
        free = (np.bincount(landmark, weights=weights) == 0.0)[landmark]
        if not free.any():
            return
        rows = np.flatnonzero(free)
        rows = rows[np.lexsort((u[rows], landmark[rows]))]
        first = np.concatenate([[True], landmark[rows][1:] != landmark[rows][:-1]])
        sightings.set_weights(rows[first], np.ones(int(first.sum())))

    def _gnc(self, graph: FactorGraph, solver: Solver, active: list[np.ndarray], step: int) -> None:
        """GNC-TLS over the ``active`` rows of each candidate kind, the other weights held."""
        before = [kind.weights.view[rows, 0] >= 0.5 for kind, rows in zip(self.kinds, active, strict=True)]
        weights = [np.ones(len(rows)) for rows in active]
        self._set(active, weights, self._squared(graph))
        solver.reweigh(graph)
        u = self._squared(graph)
        gates = [np.full(len(rows), gate) for rows, gate in zip(active, self.gates, strict=True)]
        ua, ga = np.concatenate([uk[rows] for uk, rows in zip(u, active, strict=True)]), np.concatenate(gates)
        above = ua > ga
        if above.any():
            mu = float(np.min(ga[above] / (2.0 * ua[above] - ga[above])))
            previous: np.ndarray | None = None
            for _ in range(MAX_ROUNDS):
                self.rounds += 1
                w = surrogate_weights(ua, ga, mu)
                split = np.split(w, [len(active[0])])
                self._set(active, split, u)
                solver.reweigh(graph)
                u = self._squared(graph)
                ua = np.concatenate([uk[rows] for uk, rows in zip(u, active, strict=True)])
                if (previous is not None and _binary(w) and _binary(previous)
                        and np.array_equal(np.round(w), np.round(previous))):
                    break
                previous = w
                mu *= MU_STEP
            binary = [np.round(s) for s in split]
            if any(not np.array_equal(b, s) for b, s in zip(binary, split, strict=True)):
                self._set(active, binary, u)
                solver.reweigh(graph)
        for kind, rows, was, changed in zip(self.kinds, active, before, self.changed, strict=True):
            flipped = rows[(kind.weights.view[rows, 0] >= 0.5) != was]
            changed.view[flipped, 0] = step
