"""Outlier decisions for ``robust: {"kernel": "tls"}``: truncated least squares, decided per step.

A loop closure or a sighting i (a *candidate*; the prior and the odometry are always inliers) is
an inlier when its whitened squared residual u_i = ‖r_i‖² at the estimate is at most its gate
c̄²_i = χ²_{d_i}(p) (d = 3 for a closure, 2 for a sighting). An inlier has weight s_i = 1, an
outlier s_i = 0 (it pulls nothing), and the estimate is the least-squares minimum over the
inliers: the truncated least-squares problem

    min_x  Σ_known ½‖r_i(x)‖² + Σ_candidates ½ min(‖r_i(x)‖², c̄²_i).

After each step's solve, before its error check (``Solver.verify``: a wrong closure is judged before
it can be relinearized into the map), the decisions are checked against their gates: the step's new
candidates always, every candidate whenever the solver has evaluated the error at the estimate since the last
check (each relinearization, and every 1st to 4th solve: between those the estimate is the
quadratic model's, which the solver vouched for). When none contradicts its gate (an inlier above
it, an outlier below) nothing more is done: on clean data, every step, so that ``tls`` there is
the computation without a kernel plus a pass over the residuals when the solver made one. Else an
*active set* A is decided jointly: the step's new candidates beyond their gates (all of them when
none is), the outliers back within their gates, the ``CONTESTED`` old inliers pushed furthest beyond
theirs (an old wrong closure accepted alone must be able to lose to the true ones that come later),
and the outliers whose decision changed in the last ``REVIEW`` steps (a true closure rejected alone
must be able to come back with the next closures of its loop) while they could: alone at weight 1,
an outlier's residual at the model's minimum would be (I + S_ii)⁻¹ r_i, at least
‖r_i‖ / (1 + tr S_ii) in norm, so one with ‖r_i‖² > ``SLACK`` (1 + tr S_ii)² c̄²_i stays out of A
(S_ii kept from its decision, H without it then; H has gained information since, which only shrinks
S_ii, except where weights were lowered or the map relinearized: ``SLACK`` covers those). A wrong
closure lies tens of gates beyond, so this keeps the review for the borderline ones it is for.

A is decided in its innovation space, the rest of the graph held by the solver's kept factor. With
J the whitened rows of A's factors at the linearization point, H the model's information (A's
factors in it at their present weights w⁰) and δ = J Δx, the model's minimum at weights w is

    δ(w) = −S (I + D S)⁻¹ D r,   S = J H⁻¹ Jᵀ,   D = diag(w − w⁰)   (Woodbury)

with r A's residuals in the model at the estimate (its minimum at w⁰): S costs one forward solve a row
of J, and a round of GNC on it O(|A|³). Graduated non-convexity (Yang, Antonante, Tzoumas,
Carlone 2020, TLS case) runs on that problem: every weight 1 first, μ₀ = min c̄²/(2u − c̄²) over
those above their gate (u_i = ‖r_i + δ_i‖²), then rounds of the surrogate's weights

    s = 1 if u ≤ μ/(μ+1) c̄²,   s = 0 if u ≥ (μ+1)/μ c̄²,   s = c̄ √(μ(μ+1)/u) − μ between,

μ ← 1.4 μ, until the weights are binary and the same as the round before. The decided weights
change the solver's factor by rank updates and downdates (``Solver.amend``), and A's residuals
are re-checked at the new estimate: where linearization misled (a decision against its gate: the
model's x̄ is stale for a large move, a long loop's closing), the solver relinearizes where the
decisions took the map and A is decided again in that fresh model, at most ``PASSES`` times a step
(deciding again from the true residuals with the stale model's S rejected true closures that close
a long loop, one after another). GNC's binary weights are then improved by single flips on the reduced
problem's TLS objective (``tls_descent``: GNC weighs a factor by its own residual after the fit, not
by the pull it puts on the rest), and an acceptance of a candidate ``FAR`` gates beyond its gate at x̄
is checked by both converged minima, with it and without it (``_basins``): a wrong closure that a
long chain absorbs fits its gate once the map bends, and the model linearized there cannot see it.
Such an acceptance is refused when at least as many closures on the same diagonal (k' − j' = k − j,
within ``RUN`` poses: one sequence match of a front end) lie ``FAR`` gates beyond their gates at the
bent minimum as are accepted (``_contradicted``), and taken back when such mates arrive later
(``_revisit``): a wrong match
whose members agree where both stretches run alike bends a loosely hinged map for less than their
gates, so TLS alone keeps it, while its own mates contradict the bend by hundreds of gates.
A landmark left with no inlier sighting keeps its best one: alone, a sighting of a landmark is fitted
exactly (u = 0), so it is an inlier at the optimum.

Everything is a function of the steps: no clock, no randomness, rounds bounded by count.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.stats import chi2

from .factors import FactorKind
from .graph import Checkpoint, FactorGraph, Values
from .rows import Rows
from .solver import Solver

MU_STEP = 1.4
MAX_ROUNDS = 100
PASSES = 3  # gate checks and GNC runs a step, at most
REVIEW = 10  # steps an outlier stays in the active set after its decision changed
CONTESTED = 2  # of the old inliers a step's new candidates push beyond their gates, the furthest join A
SLACK = 4.0  # on the review's bound of how near its gate an outlier could come (see the module's docstring)
MARGIN = 0.5  # gates by which a flip must lower the TLS objective (``tls_descent``, ``_basins``)
FAR = 25.0  # gates beyond at x̄ from which an acceptance is checked by both minima (``_basins``)
RUN = 10  # closures (j + i, k + i) with |i| ≤ RUN are one sequence match (``_contradicted``)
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
    step at which its decision last changed and tr S_ii at the weights then decided (∞ before)."""

    def __init__(self, graph: FactorGraph, probability: float) -> None:
        self.kinds: tuple[FactorKind, ...] = (graph.between, graph.bearing_range)
        self.gates = tuple(float(chi2.ppf(probability, kind.residual_width)) for kind in self.kinds)
        self.changed = [Rows(1, np.int64) for _ in self.kinds]
        self.spread = [Rows(1) for _ in self.kinds]
        self.bent = [Rows(1, bool) for _ in self.kinds]  # accepted by both minima (``_basins``) once
        self.rounds = 0  # GNC rounds run, for the benchmark
        self.basins = 0  # acceptances checked by both minima (``_basins``), for the benchmark
        self.contradicted = 0  # closures refused or taken back for their run-mates (``_contradicted``), likewise
        self.checked = 0  # the solver's count of error evaluations at the last full check

    def outlier(self, kind: FactorKind) -> np.ndarray:
        """Whether each factor of ``kind`` (a candidate kind) is an outlier now."""
        return kind.robust.view[:, 0] & (kind.weights.view[:, 0] < 0.5)

    def truncate(self, checkpoint: Checkpoint, graph: FactorGraph) -> None:
        for kind, *kept in zip(self.kinds, self.changed, self.spread, self.bent, strict=True):
            n = checkpoint.factors[graph.kinds.index(kind)]
            for rows in kept:
                rows.truncate(min(rows.n, n))

    def _squared(self, graph: FactorGraph, since: Checkpoint | None = None) -> list[np.ndarray]:
        """u_i = ‖r_i‖² of the factors of each candidate kind (after ``since``, all without) at the
        estimate, weights aside."""
        return [np.einsum("ij,ij->i", r, r) for r in graph.whitened(self.kinds, since)]

    def decide(self, graph: FactorGraph, solver: Solver, step: int, since: Checkpoint) -> None:
        """After step ``step``'s solve: its new candidates decided, old decisions revisited (see above)."""
        new = []
        for kind, changed, spread, bent in zip(self.kinds, self.changed, self.spread, self.bent, strict=True):
            changed.append(np.full(kind.n - changed.n, step))
            spread.append(np.full(kind.n - spread.n, np.inf))
            bent.append(np.zeros(kind.n - bent.n, dtype=bool))
            new.append(np.arange(kind.n) >= since.factors[graph.kinds.index(kind)])
        if solver.checks == self.checked:  # the estimate is the model's: the new candidates alone are checked
            u = self._squared(graph, since)
            if not any((kind.robust.view[kind.n - len(uk):, 0] & (uk > gate)).any()
                       for kind, gate, uk in zip(self.kinds, self.gates, u, strict=True)) \
                    and not any(len(f) for f in self._far(graph, solver.linearization_point, new)):
                return
        u = self._squared(graph)
        self.checked = solver.checks
        crossed = self._crossed(u)
        if not any(c.any() for c in crossed):
            return
        solver.flush(graph)
        before = [kind.weights.view[:, 0].copy() for kind in self.kinds]
        # the new candidates beyond their gates, or, when none is, every new one (one within its gate
        # may be what pushed old inliers out); a new one within its gate is held as the rest is
        beyond = any((c & f).any() for c, f in zip(crossed, new, strict=True))
        active = []
        for kind, changed, spread, gate, cross, fresh, uk in zip(self.kinds, self.changed, self.spread, self.gates,
                                                                 crossed, new, u, strict=True):
            fresh = fresh & kind.robust.view[:, 0] & (cross | (not beyond))
            outlier = kind.weights.view[:, 0] < 0.5
            # the outliers under review that could come back (see the module's docstring)
            recent = (outlier & kind.robust.view[:, 0] & (changed.view[:, 0] >= step - REVIEW)
                      & (uk <= SLACK * np.square(1.0 + spread.view[:, 0]) * gate))
            # of the old inliers pushed beyond their gates (by the new candidates, mostly), the furthest
            pushed = np.flatnonzero(cross & ~fresh & ~outlier)
            contested = pushed[np.argsort(-uk[pushed], kind="stable")[:CONTESTED]]
            active.append(np.union1d(np.flatnonzero(fresh | recent | (cross & outlier)), contested))
        start = tuple(x.copy() for x in solver.linearization_point)  # x̄: no pull of this step's factors
        # of A, those whose acceptance both minima would judge (``_basins``): new or out before, FAR beyond at x̄
        bending = self._far(graph, start, [rows[fresh[rows] | (was[rows] < 0.5)]
                                           for rows, fresh, was in zip(active, new, before, strict=True)])
        self._jointly(graph, solver, active, bending)
        self._basins(graph, solver, start, before, new)
        self._revisit(graph, solver, new)
        for kind, was, changed in zip(self.kinds, before, self.changed, strict=True):
            changed.view[kind.weights.view[:, 0] != was, 0] = step
        self.checked = solver.checks

    def _crossed(self, u: list[np.ndarray]) -> list[np.ndarray]:
        """Per candidate kind, the candidates on the wrong side of their gate at squared residuals ``u``:
        an inlier above it, an outlier within it."""
        out = []
        for kind, gate, uk in zip(self.kinds, self.gates, u, strict=True):
            inlier = kind.weights.view[:, 0] >= 0.5
            out.append(kind.robust.view[:, 0] & np.where(inlier, uk > gate, uk <= gate))
        return out

    def _gates(self, active: list[np.ndarray]) -> np.ndarray:
        """c̄² of each factor of ``active`` (rows of each candidate kind), stacked."""
        return np.concatenate([np.full(len(rows), gate) for rows, gate in zip(active, self.gates, strict=True)])

    def _jointly(self, graph: FactorGraph, solver: Solver, active: list[np.ndarray], bending: list[np.ndarray]
                 ) -> None:
        """GNC-TLS over the ``active`` rows of each candidate kind in their innovation space, the other
        weights held; applied, re-checked, and decided again where linearization misled.

        Where the decision accepts one of ``bending`` (``FAR`` gates beyond at x̄) and the re-check fails,
        no more passes: the model absorbed a bend the map does not fit, and a model relinearized in the
        bent map fits it and accepts it again (random 20%: 44 of 46 such acceptances, taken back by both
        minima after 2 or 3 passes). Both minima judge it (``_basins``); what is then against its gate is
        left to the next steps' checks, as after the last pass."""
        gates = self._gates(active)
        for attempt in range(PASSES):
            if attempt:  # the model misled (its linearization is stale for a large move): a fresh one, where
                solver.relinearize(graph)  # its decisions took the map, as the error check would make it
            now = np.concatenate([kind.weights.view[rows, 0] for kind, rows in zip(self.kinds, active, strict=True)])
            b, jacobian, owner = _stacked(graph, self.kinds, active, solver.linearization_point)
            r = b + jacobian.T @ solver.offset(graph.dim)  # at the estimate, the model's minimum x̄ ⊕ δ
            s = solver.innovation(jacobian)
            weights = tls_descent(r, s, owner, gates, now, reduced_gnc(r, s, owner, gates, now, self))
            trace = np.bincount(owner, np.diag(decided_innovation(s, owner, weights - now)), minlength=len(gates))
            for spread, rows, t in zip(self.spread, active, np.split(trace, [len(active[0])]), strict=True):
                spread.view[rows, 0] = t
            self._apply(graph, solver, active, np.split(weights, [len(active[0])]))
            if self._consistent(graph, active) or any((kind.weights.view[rows, 0] >= 0.5).any()
                                                      for kind, rows in zip(self.kinds, bending, strict=True)):
                break

    def _basins(self, graph: FactorGraph, solver: Solver, start: Values, before: list[np.ndarray],
                new: list[np.ndarray]) -> None:
        """The joint decision's acceptances of candidates ``FAR`` gates beyond their gates at x̄ (``start``,
        the map before they pulled it) checked by the true objective: Gauss-Newton with them in, from
        the estimate, against Gauss-Newton with them out, from ``start``; the lower TLS objective
        (error + ½ c̄² per candidate out) is kept, a tie within ``MARGIN`` of the cut going to the map
        they did not bend (on w10000 a wrong closure 1,273 poses long bent the map 45 m for 8 units
        of error, the cut's ½ c̄² less 0.05).

        A wrong closure whose pull an open chain can absorb bends the map to a minimum where every
        factor lies within its gate, and the model linearized in the bent map sees little gain in
        taking it out (its rotation of a long chain is far from linear): only the two minima,
        compared, show that the bend costs hundreds of gates."""
        accepted = [np.flatnonzero(kind.robust.view[:, 0] & (kind.weights.view[:, 0] >= 0.5) & (fresh | (was < 0.5)))
                    for kind, fresh, was in zip(self.kinds, new, before, strict=True)]
        far = self._far(graph, start, accepted)
        if not any(len(rows) for rows in far):
            return
        self.basins += 1
        solver.relinearize(graph)
        at = self.kinds.index(graph.between)
        vetoed = self._contradicted(graph, far[at], np.flatnonzero(graph.between.robust.view[:, 0]))
        if len(vetoed):  # their runs' bend is contradicted: out, the rest judged without them
            self._refuse(graph, vetoed)
            far[at] = np.setdiff1d(far[at], vetoed)
            if any(len(rows) for rows in far):
                solver.reweigh(graph)
        inside = solver.error
        kept = tuple(x.copy() for x in graph.variables.values())
        held = [kind.weights.view[:, 0].copy() for kind in self.kinds]
        for kind, rows in zip(self.kinds, far, strict=True):
            kind.set_weights(rows, np.zeros(len(rows)))
        self._hold_landmarks(graph)
        graph.set_estimate(tuple(np.concatenate([s, x[len(s):]]) for s, x in zip(start, kept, strict=True)))
        solver.reweigh(graph)
        cut = 0.5 * sum(len(rows) * gate for rows, gate in zip(far, self.gates, strict=True))
        if not cut or solver.error + cut < inside + MARGIN * cut:  # a near tie goes to the map they did not bend
            return
        for kind, w, bent, rows in zip(self.kinds, held, self.bent, far, strict=True):
            kind.set_weights(np.arange(kind.n), w)
            bent.view[rows, 0] = True
        graph.set_estimate(kept)  # the minimum found with them in; raised weights leave L a bound
        solver.relinearize(graph)

    def _revisit(self, graph: FactorGraph, solver: Solver, new: list[np.ndarray]) -> None:
        """The accepted members of runs that once bent the map (a member accepted by both minima, ``bent``),
        judged again (``_contradicted``) when the step brings them a new mate; those refused are rejected
        and the map solved without them: a wrong sequence match whose agreeing members came first is
        contradicted by the mates that come after. (The members accepted after the first needed no check
        of their own: the map had bent to them already.)"""
        at = self.kinds.index(graph.between)
        closures = graph.between
        index = closures.index.view
        accepted = np.flatnonzero(closures.robust.view[:, 0] & (closures.weights.view[:, 0] >= 0.5))
        bent = accepted[self.bent[at].view[accepted, 0]]
        if not len(bent):
            return
        rows = accepted[run_mates(index, bent, accepted).any(axis=0)]
        rows = rows[run_mates(index, rows, np.flatnonzero(new[at] & closures.robust.view[:, 0])).any(axis=1)]
        vetoed = self._contradicted(graph, rows, np.flatnonzero(closures.robust.view[:, 0]))
        if not len(vetoed):
            return
        self._refuse(graph, vetoed)
        solver.reweigh(graph)

    def _refuse(self, graph: FactorGraph, rows: np.ndarray) -> None:
        """The closures at ``rows`` out for their runs (``_contradicted``), counted for the benchmark."""
        self.contradicted += len(rows)
        graph.between.set_weights(rows, np.zeros(len(rows)))

    def _contradicted(self, graph: FactorGraph, rows: np.ndarray, pool: np.ndarray) -> np.ndarray:
        """Of the accepted closures at ``rows``, at the minimum with them in (the estimate), those whose run,
        the closures (j', k') on the same diagonal, k' − j' = k − j, with |k' − k| ≤ ``RUN``, has at least
        as many members ``FAR`` gates beyond their gates (among ``pool``) as accepted ones.

        Consecutive closures (j + i, k + i) are one sequence match of a front end (vertigo's ``grouped``;
        a place recognizer matching a stretch of poses): the odometry of both stretches, a known inlier,
        ties them together, so if the match is right every member fits where the map bends to it. A
        subset that fits a bend its own mates contradict by tens of gates is a wrong match whose members
        happen to agree where both stretches run alike: on w10000 (σ × 0.05, 20% ``grouped``) three of a
        group of ten, (66, 1281) .. (68, 1283), bent the map 36 m for 10.5 units of error against the
        24.4 of their cut (the map hinges on odometry alone, whose heading σ is 2.8 × what the data
        has), while the bend left their mates (60, 1275) .. (65, 1280) 240 to 4,000 gates beyond theirs.
        TLS alone prefers that bend at every prefix (by 12 to 14 units up to 3,000 steps); the mates are
        the evidence it truncates. A true closure beyond its gate lies within a few gates of it, and a
        wrong closure that lands on a true run's diagonal by chance is one against the run's many."""
        closures = graph.between
        if not len(rows):
            return rows
        index = closures.index.view
        others = np.setdiff1d(pool, rows)
        mates = run_mates(index, rows, others)
        near = others[mates.any(axis=0)]
        if not len(near):
            return rows[:0]
        r, _, owner = _stacked(graph, (closures,), [near], graph.variables.values(), jacobians=False)
        beyond = near[np.bincount(owner, r * r, minlength=len(near)) > FAR * self.gates[self.kinds.index(closures)]]
        against = mates[:, np.isin(others, beyond)].sum(axis=1)
        accepted = np.flatnonzero(closures.robust.view[:, 0] & (closures.weights.view[:, 0] >= 0.5))
        return rows[(against > 0) & (against >= run_mates(index, rows, accepted).sum(axis=1))]

    def _far(self, graph: FactorGraph, start: Values, rows: list[np.ndarray]) -> list[np.ndarray]:
        """Of the candidates at ``rows`` (indices or masks per kind), those more than ``FAR`` gates beyond
        their gates at ``start``. A new one that fits its gate after the step's solve but was far
        beyond it before bent the map to fit: what it pushed is checked (``decide``).

        Loop closures only. A sighting is far beyond its gate at x̄ whenever the landmark's estimate moves
        with the map, and testing its acceptance by both minima cut true sightings: on Victoria Park with
        5% wrong ids the landmarks ended 10.6 m from the reference (0.038 m without), at 20% the
        trajectory 67.5 m (0.029 m)."""
        far = []
        for kind, at, gate in zip(self.kinds, rows, self.gates, strict=True):
            at = np.flatnonzero(at & kind.robust.view[:, 0]) if at.dtype == bool else at
            if kind is not graph.between:  # loop closures only: see the docstring
                at = at[:0]
            if len(at):
                r, _, owner = _stacked(graph, (kind,), [at], start, jacobians=False)
                at = at[np.bincount(owner, r * r, minlength=len(at)) > FAR * gate]
            far.append(at)
        return far

    def _apply(self, graph: FactorGraph, solver: Solver, active: list[np.ndarray], weights: list[np.ndarray]) -> None:
        """The ``active`` rows of each kind at ``weights`` (landmarks held), into the solver's factor."""
        held = [kind.weights.view[:, 0].copy() for kind in self.kinds]
        for kind, rows, w in zip(self.kinds, active, weights, strict=True):
            if len(rows):
                kind.set_weights(rows, w)
        self._hold_landmarks(graph)
        changes = [np.flatnonzero(kind.weights.view[:, 0] != w) for kind, w in zip(self.kinds, held, strict=True)]
        if not any(len(c) for c in changes):
            return
        b, a, row_of = _stacked(graph, self.kinds, changes, solver.linearization_point)
        change = np.concatenate([kind.weights.view[c, 0] - w[c] for kind, c, w in
                                 zip(self.kinds, changes, held, strict=True)])[row_of]
        seen = solver.bounded
        assert seen is not None  # the solver has a factor: it relinearized once
        bounded = np.concatenate([c < seen.factors[graph.kinds.index(kind)]
                                  for kind, c in zip(self.kinds, changes, strict=True)])[row_of]
        solver.amend(graph, a, b, change, bounded)

    def _consistent(self, graph: FactorGraph, active: list[np.ndarray]) -> bool:
        """Whether every factor of ``active`` is on its side of its gate at the estimate."""
        gates = self._gates(active)
        r, _, owner = _stacked(graph, self.kinds, active, graph.variables.values(), jacobians=False)
        u = np.bincount(owner, r * r, minlength=len(gates))
        inlier = np.concatenate([kind.weights.view[rows, 0] for kind, rows in zip(self.kinds, active, strict=True)])
        return not np.any(np.where(inlier >= 0.5, u > gates, u <= gates))

    def _hold_landmarks(self, graph: FactorGraph) -> None:
        """A landmark whose every sighting has weight 0 gets its best one (least u at the estimate) back
        at weight 1."""
        sightings = self.kinds[1]
        if not sightings.n:
            return
        landmark = sightings.index.view[:, 1]
        weights = sightings.weights.view[:, 0]
        free = (np.bincount(landmark, weights=weights) == 0.0)[landmark]
        if not free.any():
            return
        rows = np.flatnonzero(free)
        r, _, owner = _stacked(graph, (sightings,), [rows], graph.variables.values(), jacobians=False)
        u = np.bincount(owner, r * r, minlength=len(rows))
        rows = rows[np.lexsort((u, landmark[rows]))]
        first = np.concatenate([[True], landmark[rows][1:] != landmark[rows][:-1]])
        sightings.set_weights(rows[first], np.ones(int(first.sum())))


def run_mates(index: np.ndarray, rows: np.ndarray, others: np.ndarray) -> np.ndarray:
    """Whether closure ``others[b]`` is on the run of closure ``rows[a]`` (``index``: the closures' (j, k)):
    the same diagonal, k' − j' = k − j, with |k' − k| ≤ ``RUN``; (len(rows), len(others))."""
    span, k = index[:, 1] - index[:, 0], index[:, 1]
    return (span[others][None, :] == span[rows][:, None]) & (np.abs(k[others][None, :] - k[rows][:, None]) <= RUN)


def predicted_squared(r: np.ndarray, s: np.ndarray, owner: np.ndarray, change: np.ndarray) -> np.ndarray:
    """u_i = ‖r_i + δ_i‖² per factor of an active set at the model's minimum after its weights change
    by ``change`` (Δw per factor; ``owner``: the factor of each stacked residual row), with
    δ = −S (I + D S)⁻¹ D r, D = diag(Δw) on the rows (see the module's docstring)."""
    d = change[owner]
    system = np.eye(len(r)) + d[:, None] * s
    try:
        delta = -s @ np.linalg.solve(system, d * r)
    except np.linalg.LinAlgError:  # a variable left free by these weights: any of its minima
        delta = -s @ np.linalg.lstsq(system, d * r, rcond=None)[0]
    e = r + delta
    return np.bincount(owner, e * e, minlength=len(change))


def tls_cost(r: np.ndarray, s: np.ndarray, owner: np.ndarray, gates: np.ndarray, change: np.ndarray,
             weights: np.ndarray) -> float:
    """The truncated least-squares objective's change, in the model, when an active set's weights change
    by ``change`` to ``weights``: the model's minimum moves by ½ rᵀ z, z = (I + D S)⁻¹ D r (Woodbury:
    ½ rᵀ (D⁻¹ + S)⁻¹ r, the rest of the graph's pull included), and each factor left out costs ½ c̄².
    ∞ where I + D S is singular or nearly (a variable left free by these weights)."""
    return float(tls_costs(r, s, owner, gates, change[None], weights[None])[0])


def tls_costs(r: np.ndarray, s: np.ndarray, owner: np.ndarray, gates: np.ndarray, change: np.ndarray,
              weights: np.ndarray) -> np.ndarray:
    """``tls_cost`` for each row of ``change`` and ``weights`` (trials × factors), the systems solved as
    one stack (a descent's trials in one LAPACK call each, not one Python round a trial)."""
    d = change[:, owner]
    system = np.eye(len(r)) + d[:, :, None] * s[None]
    out = np.full(len(d), np.inf)
    solvable = ~(np.linalg.cond(system) > 1e10)
    if solvable.any():
        z = np.linalg.solve(system[solvable], (d[solvable] * r)[:, :, None])[:, :, 0]
        out[solvable] = [0.5 * float(r @ zi) + 0.5 * float((1.0 - w) @ gates)
                         for zi, w in zip(z, weights[solvable], strict=True)]
    return out


def tls_descent(r: np.ndarray, s: np.ndarray, owner: np.ndarray, gates: np.ndarray, now: np.ndarray,
                weights: np.ndarray) -> np.ndarray:
    """GNC's binary ``weights`` improved by single flips while one lowers the TLS objective (``tls_cost``)
    by more than ``MARGIN`` × ½ c̄²: the flip that lowers it most, at most 2|A| times.

    GNC weighs each factor by its own residual after the fit, so a wrong closure that an open chain (a
    large S) can absorb fits within its gate once the map bends to it, ‖(I + S)⁻¹ r‖² small, while
    the pull it puts on the rest, ½ rᵀ (I + S)⁻¹ r less that, is thousands of gates: a local minimum
    of the TLS objective that GNC stops in. The objective itself sees it."""
    w = weights.copy()
    if not len(w):
        return w
    best = tls_cost(r, s, owner, gates, w - now, w)
    every = np.arange(len(w))
    for _ in range(2 * len(w)):
        flipped = np.repeat(w[None], len(w), axis=0)
        flipped[every, every] = 1.0 - w
        trials = tls_costs(r, s, owner, gates, flipped - now, flipped)
        i = int(np.argmin(trials))
        if not trials[i] < best - MARGIN * 0.5 * gates[i]:
            break
        w[i] = 1.0 - w[i]
        best = trials[i]
    return w


def decided_innovation(s: np.ndarray, owner: np.ndarray, change: np.ndarray) -> np.ndarray:
    """S after an active set's weights change by ``change`` (Δw per factor): with H' = H + Jᵀ D J,
    J H'⁻¹ Jᵀ = S (I + D S)⁻¹ (Woodbury), solved as (I + S D)⁻¹ S transposed (S is symmetric)."""
    d = change[owner]
    try:
        return np.linalg.solve(np.eye(len(s)) + s * d[None, :], s).T
    except np.linalg.LinAlgError:  # a variable left free by these weights: its S is unbounded
        return np.full_like(s, np.inf)


def reduced_gnc(r: np.ndarray, s: np.ndarray, owner: np.ndarray, gates: np.ndarray, now: np.ndarray,
                count: Decisions | None = None) -> np.ndarray:
    """GNC-TLS's binary weights of the factors of an active set in its innovation space (see the
    module's docstring): ``r`` their whitened residuals stacked, ``s`` = J H⁻¹ Jᵀ, ``owner`` the
    factor of each row, ``gates`` c̄², ``now`` the weights H holds them at."""

    def squared(w: np.ndarray) -> np.ndarray:
        return predicted_squared(r, s, owner, w - now)

    w = np.ones(len(gates))
    u = squared(w)
    above = u > gates
    if not above.any():
        return w
    mu = float(np.min(gates[above] / (2.0 * u[above] - gates[above])))
    previous: np.ndarray | None = None
    for _ in range(MAX_ROUNDS):
        if count is not None:
            count.rounds += 1
        w = surrogate_weights(u, gates, mu)
        u = squared(w)
        if (previous is not None and _binary(w) and _binary(previous)
                and np.array_equal(np.round(w), np.round(previous))):
            break
        previous = w
        mu *= MU_STEP
    return np.round(w)


def _stacked(graph: FactorGraph, kinds: tuple[FactorKind, ...], rows: list[np.ndarray], values: Values,
             jacobians: bool = True) -> tuple[np.ndarray, sp.csc_matrix, np.ndarray]:
    """The whitened residuals of the factors at ``rows`` of each of ``kinds`` at ``values``, stacked
    (one entry a residual row), A = Jᵀ (state order, a column per residual row; empty without
    ``jacobians``) and the factor (its place in the stack of ``rows``) of each residual row."""
    v = graph.variables
    rs, datas, indices, counts, owners = [], [], [], [], []
    placed = 0
    for kind, at in zip(kinds, rows, strict=True):
        index = kind.index.view[at]
        args = [values[v.position(key)][index[:, j]] for j, key in enumerate(kind.keys)]
        info = kind.info.view[at]
        r, parts = kind.evaluate(args, kind.measured.view[at], jacobians)
        rs.append((r * info).ravel())
        owners.append(np.repeat(placed + np.arange(len(at)), kind.residual_width))
        placed += len(at)
        if jacobians:
            assert parts is not None
            blocks = np.concatenate(parts, axis=2) * info[:, :, None]
            cols = np.concatenate([v.block(key).columns(index[:, j]) for j, key in enumerate(kind.keys)], axis=1)
            datas.append(blocks.ravel())
            indices.append(np.broadcast_to(cols[:, None, :], blocks.shape).ravel())
            counts.append(np.full(len(at) * kind.residual_width, blocks.shape[2]))
    r = np.concatenate(rs)
    if not jacobians:
        return r, sp.csc_matrix((graph.dim, 0)), np.concatenate(owners)
    indptr = np.concatenate([[0], np.cumsum(np.concatenate(counts))])
    a = sp.csc_matrix((np.concatenate(datas), np.concatenate(indices), indptr), shape=(graph.dim, len(r)))
    return r, a, np.concatenate(owners)
