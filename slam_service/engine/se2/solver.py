"""The incremental solver: a linear system kept up to date, relinearized when the error asks.

Between relinearizations (iSAM's scheme, Kaess 2008, with CHOLMOD in place of Givens):
every variable has a linearization point x̄, every factor i joins the quadratic model
m(δ) = Σ ρ_i(x̄) + ½ Σ ‖√w_i (r_i + J_i δ)‖² at the x̄ of its variables, and the
estimate is x = x̄ ⊕ δ with δ = -H⁻¹g (H = Σ J'WJ, g = Σ J'Wr). A new factor is a
rank update of H's Cholesky factor (cholmod_updown), a solve is O(nnz L). The factor is
kept for room ahead: slots for the next variables, ordered last (as iSAM orders new
variables), hold a placeholder diagonal that a variable's first factors replace.

When to relinearize. Let F_k be the error (½ Σ ρ) after step k and F*_k its minimum.
Adding factors never lowers the minimum, so a bound L ≤ F*_s taken at step s holds for
every later step; the model's own minimum m(δ) = Σρ(x̄) - ½ g'H⁻¹g tracks F*_k as
factors join (exact where the problem is linear). While

    F_k(x) ≤ (1 + τ) max(L, m(δ))

the estimate is within 1 + τ of the prefix optimum, as far as the model sees, and
nothing more is done. F_k(x) costs a pass over every factor, so it is evaluated after
every solve at first and then, while it stays within 1 + τ/2 of the bound (where a
relinearization leaves it), after every 2nd, then every 4th solve (an interval halved
again beyond 1 + 3τ/4): between two evaluations the estimate is the model's, which the
last evaluation vouched for. Beyond it, or when the room ahead is used up, Gauss-Newton
(Levenberg-Marquardt when a step does not lower the error) relinearizes everything at
the estimate, reorders (METIS) and refactors, until the error is within 1 + τ/2 of the
minimum of its quadratic model, which becomes L. (With a robust kernel IRLS's model lies
above the loss, so there L alone is the bound, taken when Gauss-Newton's gain fades.)

A step that only adds leaves (odometry to a new pose, a first sighting) changes no
other variable at the optimum: its new variables are placed exactly, nothing is solved,
and its factors join the factor with the next step that solves.
Everything here is a function of the steps: no clock, no randomness.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import splu
from sksparse.cholmod import CholmodError, Factor, analyze_AAt, cholesky_AAt

from ..supernodal import METIS
from .graph import Checkpoint, FactorGraph, Values
from .rows import Rows

TOLERANCE = 0.005  # τ: the estimate's error stays within 1 + τ of a lower bound of the optimum
FLOOR = 1e-9  # an error this small is rounding, not a reason to solve (a graph of leaves has 0)
MAX_ITERATIONS = 30
CONVERGED = 1e-12  # relative predicted decrease at which a Gauss-Newton step is rounding
INITIAL_DAMPING = 1e-6  # λ relative to the mean of diag(J'J), when Gauss-Newton does not descend
MAX_INTERVAL = 4  # at most this many solves between evaluations of the error
ROOM = 600  # slots for new variables' dimensions after a relinearization (200 poses)


class Solver:
    """The linear system (factor, g, Σρ(x̄)), the linearization points, the bound L."""

    def __init__(self, tolerance: float = TOLERANCE, judged: bool = False) -> None:
        self.tolerance = tolerance
        # the robust factors are candidates judged after each step's solve (tls): see ``_renew``
        self.judged = judged
        self.lower_bound = 0.0
        self.error = 0.0
        self.model_error = 0.0  # Σ ρ_i(x̄) of the model's factors
        self.factor: Any = None  # a sksparse.cholmod.Factor
        self.kept: dict[int, np.ndarray] = {}  # H⁻¹ e_p of the factor as it is, by place p (``covariance``)
        # the pending leaves' rows (``_leaves``): where they were read, M = A_nᵀ, the old columns they touch, A_o there
        self.leaves: tuple[tuple[Checkpoint, Checkpoint], sp.csc_matrix, np.ndarray, np.ndarray] | None = None
        self.gradient = np.zeros(0)  # g, in the factor's order
        self.position = np.zeros(0, dtype=np.int64)  # state offset -> place in the factor's order
        self.capacity = 0
        self.placeholder = 1.0
        self.lin: list[Rows] = []  # x̄, one block of rows a variable kind
        self.delta = np.zeros(0)  # δ of the last solve, by state offset: the estimate is x̄ ⊕ δ (``offset``)
        self.pending: Checkpoint | None = None  # where the factors and variables not in the factor yet begin
        self.unverified = 0  # solves since the error was last evaluated
        self.due: np.ndarray | None = None  # δ of a solve whose error is to be evaluated (``verify``)
        self.amended = False  # whether weights changed since the last relinearization
        self.bounded: Checkpoint | None = None  # the graph as the last relinearization saw it (L bounds it)
        self.interval = 1  # solves between evaluations of the error
        self.solves = 0  # relinearizations, for the benchmark
        self.checks = 0  # evaluations of the error at the estimate (each relinearization's included)
        self.iterations = 0

    # -- the step ---------------------------------------------------------------

    def settle(self, graph: FactorGraph, since: Checkpoint, leaves_only: bool) -> None:
        """After step k's factors and variables joined (those after ``since``), its estimate placed.

        A step of leaves only is not even added to the factor yet: its factors wait
        for the next step that solves (one rank update for all of them).
        """
        # before the first relinearization x̄ has no blocks yet: the zip is empty then
        for rows, values in zip(self.lin, graph.variables.values(), strict=False):
            rows.append(values[rows.n:])
        if self.pending is None:
            self.pending = since
        if self.factor is None or graph.dim > self.capacity:
            self._renew(graph, since)
            return
        if leaves_only:  # no error at the estimate, no other variable moves: nothing to solve
            return
        try:
            self._add(graph, self.pending)
        except CholmodError:  # a placeholder not replaced by enough information: start over
            self._renew(graph, since)
            return
        self.pending = None
        delta = self._solve(graph)
        self.unverified += 1
        if self.unverified >= self.interval:
            self.due = delta

    def _renew(self, graph: FactorGraph, since: Checkpoint) -> None:
        """The relinearization a step asks for (no factor yet, the room used up, CHOLMOD refusing an update).

        With ``judged`` candidates, the step's own robust factors (after ``since``) are held out of it at
        weight 0 and then added by a rank update at x̄, as any step's are, and solved: a wrong candidate
        is judged before it is relinearized into the map (with one in, Gauss-Newton ran out of its 30
        iterations, about 1 s a step at 3,000 steps of w10000). L, taken without them, stays a bound:
        a factor added only raises the optimum."""
        firsts = [since.factors[i] for i in range(len(graph.kinds))]
        held = [kind.weights.view[first:, 0].copy() for kind, first in zip(graph.kinds, firsts, strict=True)]
        robust = [kind.robust.view[first:, 0] & (w > 0.0)
                  for kind, first, w in zip(graph.kinds, firsts, held, strict=True)]
        if not self.judged or self.factor is None or not any(r.any() for r in robust):
            self.relinearize(graph)
            return
        rows = [np.arange(first, kind.n) for kind, first in zip(graph.kinds, firsts, strict=True)]
        for kind, at, r, w in zip(graph.kinds, rows, robust, held, strict=True):
            kind.set_weights(at, np.where(r, 0.0, w))
        try:
            self.relinearize(graph)
            for kind, at, r, w in zip(graph.kinds, rows, robust, held, strict=True):
                kind.set_weights(at, np.where(r, w, 0.0))  # the held rows alone: the rest is in the factor
            a, b, error = graph.linearize(since, self._lin())
        finally:
            for kind, at, w in zip(graph.kinds, rows, held, strict=True):
                kind.set_weights(at, w)
        self._changed()
        a = self._ordered(_weighed_out(a))
        self.factor.update_inplace(a)
        self.gradient += a @ b
        self.model_error += error
        self.due = self._solve(graph)

    def verify(self, graph: FactorGraph) -> None:
        """The error evaluated at the estimate if the interval says so (``settle`` leaves it due, so that
        the outlier decisions can change the weights first: a wrong closure in the model would
        otherwise be relinearized into the map before it is rejected)."""
        if self.due is not None:
            delta, self.due = self.due, None
            self._verify(graph, delta)

    def _verify(self, graph: FactorGraph, delta: np.ndarray) -> None:
        """The error at the estimate x̄ ⊕ δ against the bound: relinearized beyond 1 + τ of it; the
        interval to the next evaluation doubled or halved by the slack."""
        model = self.model_error + 0.5 * float(self.gradient @ delta)
        # IRLS's model lies above a robust loss (its majorizer): then only L bounds the optimum
        bound = self.lower_bound if graph.robust else max(self.lower_bound, model)
        self.error = graph.error()
        self.checks += 1
        self.unverified = 0
        slack = self.error / bound - 1.0 if bound > 0.0 else 0.0
        # after weights changed (``amend``) L bounds the optimum no more and the model's minimum does only
        # where the model predicts the error: a model that misses it by τ/2 is relinearized
        missed = self.amended and abs(self.error - model) > 0.5 * self.tolerance * model + FLOOR
        self.amended = False
        if missed or self.error > (1.0 + self.tolerance) * bound + FLOOR:
            self.relinearize(graph)
        elif slack < 0.5 * self.tolerance:  # as good as a relinearization leaves it: look again later
            self.interval = min(2 * self.interval, MAX_INTERVAL)
        elif slack > 0.75 * self.tolerance:  # the margin is going: look sooner
            self.interval = max(self.interval // 2, 1)

    def flush(self, graph: FactorGraph) -> None:
        """The factors of steps of leaves only into the factor, so that it holds every factor and the
        estimate is its model's minimum (what ``innovation`` and ``amend`` assume)."""
        if self.pending is None:
            return
        try:
            self._add(graph, self.pending)
        except CholmodError:
            self.relinearize(graph)
            return
        self.pending = None
        delta = self._solve(graph)
        if self.due is not None:
            self.due = delta

    def innovation(self, a: sp.csc_matrix) -> np.ndarray:
        """S = Aᵀ H⁻¹ A for A = Jᵀ (state order, a column per row of J) at the kept factor: with
        H = P'ᵀ L D Lᵀ P', S = Bᵀ D⁻¹ B where B = L⁻¹ P' A (forward solves only, one per column)."""
        b = self.factor.solve_L(self.factor.apply_P(self._ordered(a).toarray()), use_LDLt_decomposition=True)
        s: np.ndarray = b.T @ self.factor.solve_D(b)
        return 0.5 * (s + s.T)

    def amend(self, graph: FactorGraph, a: sp.csc_matrix, b: np.ndarray, change: np.ndarray,
              bounded: np.ndarray) -> None:
        """Rows of the model (A = Jᵀ in state order and b, whitened, at x̄) have their weights changed by
        Δw (after the factor kinds' weights were set): H += A ΔW Aᵀ (cholmod_updown, the increases
        first so that H stays positive definite), g += A ΔW b, Σρ(x̄) += ½ Σ Δw b²; the estimate
        becomes the model's minimum.

        A lower weight lowers the optimum, where L was taken with the row in the graph (``bounded``:
        its factor is older than the last relinearization; L bounds the graph of then, and a row
        added since, at whatever weight, only raises the optimum above it). For those rows
        F*' ≥ F* − Σ |Δw| ½ ‖r_i(x*')‖², so L drops by that at the new estimate (the model's rows
        there). The error is due there, and the model must predict it (``_verify``): a large change
        of the map by a change of weights is where the model's minimum, which the check takes as a
        bound beside L, is furthest from the optimum. If CHOLMOD refuses (H no longer positive
        definite), H is relinearized with the new weights."""
        self._changed()
        ordered = self._ordered(a)
        try:
            for rows, subtract in ((np.flatnonzero(change > 0.0), False), (np.flatnonzero(change < 0.0), True)):
                if len(rows):
                    root = sp.diags(np.sqrt(np.abs(change[rows])))
                    self.factor.update_inplace((ordered[:, rows] @ root).tocsc(), subtract=subtract)
        except CholmodError:
            self.reweigh(graph)
            return
        self.gradient += ordered @ (change * b)
        self.model_error += 0.5 * float(change @ (b * b))
        delta = self._solve(graph)
        lowered = np.flatnonzero((change < 0.0) & bounded)
        model = b[lowered] + a[:, lowered].T @ delta[self.position[: graph.dim]]
        self.lower_bound = max(0.0, self.lower_bound - 0.5 * float(-change[lowered] @ (model * model)))
        self.interval = 1
        self.due = delta
        self.amended = True

    def reweigh(self, graph: FactorGraph) -> None:
        """After factors' weights s_i changed: a lower weight lowers the optimum, so L bounds it no
        more. Gauss-Newton from the estimate, its bound taken afresh; and again while that lowers
        the error by more than τ/2 (far from the optimum the model's minimum is no bound)."""
        error = np.inf
        while True:
            self.lower_bound = 0.0
            self.relinearize(graph)
            if self.error >= (1.0 - 0.5 * self.tolerance) * error:
                return
            error = self.error

    def forget(self, checkpoint: Checkpoint) -> None:
        """A step failed half-way: drop what it added after ``checkpoint``; the next step relinearizes."""
        for rows, n in zip(self.lin, checkpoint.variables, strict=False):
            rows.truncate(n)
        self.factor = None
        self._changed()
        self.pending = None
        self.due = None

    def _lin(self) -> Values:
        return tuple(rows.view for rows in self.lin)

    def offset(self, dim: int) -> np.ndarray:
        """δ with the estimate x̄ ⊕ δ, by state offset up to ``dim`` (variables placed since the last solve: 0,
        their x̄ is where they were placed). Not the estimate less x̄: a heading that the model turned by
        more than π differs from its x̄ by the turn less 2π, and the model's residuals b + J δ need the turn."""
        out = np.zeros(dim)
        out[: len(self.delta)] = self.delta[:dim]
        return out

    @property
    def linearization_point(self) -> Values:
        """x̄: where every factor of the model is linearized."""
        return self._lin()

    def _solve(self, graph: FactorGraph) -> np.ndarray:
        """δ = -H⁻¹g, the estimate x̄ ⊕ δ; δ (in the factor's order) returned."""
        delta: np.ndarray = -self.factor(self.gradient)
        self.delta = delta[self.position[: graph.dim]]
        graph.set_estimate(graph.retract(self.delta, base=self._lin()))
        return delta

    def _add(self, graph: FactorGraph, since: Checkpoint) -> None:
        """The factors after ``since`` into the model at x̄, and the new variables' placeholders out."""
        self._changed()
        a, b, error = graph.linearize(since, self._lin())
        a = self._ordered(a)
        self.factor.update_inplace(a)
        new = self.position[since.dim:graph.dim]
        placeholder = sp.csc_matrix((np.full(len(new), np.sqrt(self.placeholder)), new, np.arange(len(new) + 1)),
                                    shape=(self.capacity, len(new)))
        self.factor.update_inplace(placeholder, subtract=True)
        self.gradient += a @ b
        self.model_error += error

    def _ordered(self, a: sp.csc_matrix) -> sp.csc_matrix:
        """A's rows (state offsets) moved to their places in the factor's order, with the room."""
        # a copy of the data: sorting the new indices permutes it in place
        out = sp.csc_matrix((a.data.copy(), self.position[a.indices], a.indptr), shape=(self.capacity, a.shape[1]))
        out.has_sorted_indices = False
        out.sort_indices()
        return out

    # -- reading ----------------------------------------------------------------

    def covariance(self, graph: FactorGraph, columns: np.ndarray, keep: bool = False) -> np.ndarray:
        """Σ = (H⁻¹)[columns, columns], the joint marginal covariance of the state's ``columns``.

        H is the kept factor: the information Σ JᵢᵀWᵢJᵢ of every factor at the linearization
        point x̄ of its variables (the estimate is x̄ ⊕ δ; as in iSAM, the covariance is not
        relinearized at it). With E the unit columns asked in the factor's order, H X = E is
        solved for X (CHOLMOD applies its permutation P, and ``position`` maps a state index to
        its place in the order the system was built in), and Σ is X's rows at the columns,
        symmetrized. With ``keep`` the columns of X are kept until the factor changes, and later
        reads solve only the columns not kept (a step's decisions read the newest pose, then the
        pose with its candidates). Forward solves only (Σ = Bᵀ D⁻¹ B, B = L⁻¹ P E) answer the
        same, but sksparse's ``solve_L`` converts a factor that was just updated before it solves
        (0.48 against 0.25 ms at 10,000 landmarks) while CHOLMOD's full solve does not (0.30 ms).

        The factors of steps of leaves only, not in the factor yet, are taken exactly without
        touching it (``_leaves``). Without a factor (before the first step, after a failed one)
        or when those factors leave a new variable undetermined, H is factored afresh, at the
        estimate.
        """
        if self.factor is not None:
            new = columns >= (graph.dim if self.pending is None else self.pending.dim)
            if not new.any():
                old, at = np.unique(columns, return_inverse=True)
                return self._marginal(old, keep)[np.ix_(at, at)]
            try:
                old, gain, noise = self._leaves(graph, columns, new)
            except RuntimeError:  # a leaf's rows do not determine it (e.g. at weight 0): H afresh
                pass
            else:
                out = gain @ self._marginal(old, keep) @ gain.T + noise
                return 0.5 * (out + out.T)
        with METIS:  # CHOLMOD's default may order by METIS
            factor = cholesky_AAt(graph.linearize()[0])
        solved = factor(_unit(graph.dim, columns))[columns]
        return 0.5 * (solved + solved.T)

    def _marginal(self, old: np.ndarray, keep: bool) -> np.ndarray:
        """Σ over the state's columns ``old`` (distinct, all in the factor) from the kept factor: X's
        columns in ``kept`` reused, the others solved (and kept with ``keep``)."""
        places = self.position[old]
        missing = [p for p in places.tolist() if p not in self.kept]
        fresh = dict(zip(missing, self.factor(_unit(self.capacity, np.array(missing, dtype=np.int64))).T,
                         strict=True))
        if keep:
            self.kept.update(fresh)
        x = np.empty((len(places), len(places)))
        for i, p in enumerate(places.tolist()):
            x[:, i] = (fresh[p] if p in fresh else self.kept[p])[places]
        return 0.5 * (x + x.T)

    def _leaves(self, graph: FactorGraph, columns: np.ndarray, new: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The pending factors of steps of leaves only, taken exactly: x_c = G x_u + ε, ε ~ N(0, Σ_ε).

        Their rows A = Jᵀ (in state order, whitened, at x̄) split over the variables already in
        the factor (A_o) and the new ones (A_n, ``new`` marks the asked ones). Each new variable
        has exactly its own rows (a pose its motion, a landmark its first sighting: |n| = |rows|),
        so M = A_nᵀ is square and the linearized rows say δ_n = -M⁻¹ A_oᵀ δ_o + ε with
        cov ε = (A_n A_nᵀ)⁻¹ = M⁻¹ M⁻ᵀ: the old variables' marginal is the factor's, unchanged
        (the leaves marginalize out exactly), and a new one's follows from its old ancestors'.
        Answered: u, the old columns to read from the factor (the asked old ones and the old
        variables the rows touch), G (|columns| × |u|) and Σ_ε (zero but at new × new);
        RuntimeError where M is singular.
        """
        assert self.pending is not None
        at = self.pending.dim
        since = (self.pending, graph.checkpoint())
        if self.leaves is None or self.leaves[0] != since:  # linearized once for a step's reads
            a = graph.linearize(self.pending, self._lin())[0]
            touched = a[:at]
            anchors = np.unique(touched.indices)
            self.leaves = (since, a[at:].T.tocsc(), anchors, touched[anchors].toarray())
        _, m, anchors, touched = self.leaves
        old = np.unique(np.concatenate([columns[~new], anchors]))
        gain = np.zeros((len(columns), len(old)))
        gain[np.flatnonzero(~new), np.searchsorted(old, columns[~new])] = 1.0
        # Z = M⁻ᵀ E_c over the asked new columns: their rows of M⁻¹ are Zᵀ (splu: RuntimeError if M is singular)
        z = splu(m).solve(_unit(graph.dim - at, columns[new] - at), trans="T")
        gain[np.ix_(np.flatnonzero(new), np.searchsorted(old, anchors))] = -(touched @ z).T
        noise = np.zeros((len(columns), len(columns)))
        noise[np.ix_(new, new)] = z.T @ z
        return old, gain, noise

    def _changed(self) -> None:
        """The factor changes: what ``covariance`` kept of it is dropped."""
        self.kept = {}
        self.leaves = None

    # -- relinearizing ----------------------------------------------------------

    def _reorder(self, graph: FactorGraph, a: sp.csc_matrix) -> None:
        """A fill-reducing order of the graph as it is (METIS: nested dissection keeps the
        elimination tree shallow, so a rank update's path to the root is short; AMD's tall
        tree made updates 1.5-2x dearer on w10000), the room's slots after it in creation order."""
        with METIS:  # one METIS call at a time in the process: its random state is global (supernodal.py)
            order = analyze_AAt(a, ordering_method="metis").P()
        self.capacity = graph.dim + ROOM
        self.position = np.arange(self.capacity, dtype=np.int64)
        self.position[order] = np.arange(graph.dim)
        diag = np.bincount(a.indices, a.data * a.data, minlength=graph.dim)
        self.placeholder = float(diag.mean()) if graph.dim else 1.0

    def _system(self, a: sp.csc_matrix) -> sp.csc_matrix:
        """A in the factor's order, with the room's placeholders as extra columns."""
        room = np.arange(a.shape[0], self.capacity)
        extra = sp.csc_matrix((np.full(len(room), np.sqrt(self.placeholder)), room, np.arange(len(room) + 1)),
                              shape=(self.capacity, len(room)))
        return sp.hstack([self._ordered(a), extra], format="csc")

    def relinearize(self, graph: FactorGraph) -> None:
        """Gauss-Newton on everything at the estimate, reordered; the last linearization is kept."""
        self.solves += 1
        self.checks += 1
        self.bounded = graph.checkpoint()
        damping = base = 0.0
        bound = self.lower_bound
        robust = graph.robust
        a, b, error = graph.linearize()
        a = _weighed_out(a)
        self._reorder(graph, a)
        factor: Any = None
        for _ in range(MAX_ITERATIONS):
            self.iterations += 1
            system = self._system(a)
            if factor is None:
                factor = cholesky_AAt(system, beta=damping, mode="simplicial", ordering_method="natural")
            else:
                factor.cholesky_AAt_inplace(system, beta=damping)
            ordered = self._ordered(a)
            gradient = ordered @ b
            delta = -factor(gradient)
            predicted = -0.5 * float(gradient @ delta)  # F - min of the (damped) quadratic model
            if predicted <= CONVERGED * error:  # at a minimum already
                bound = max(bound, error - predicted)
                if damping == 0.0:  # the estimate stays at x̄
                    self._keep(graph, factor, gradient, error, np.zeros(graph.dim))
                    break
                damping = 0.0
                continue
            moved = graph.retract(delta[self.position[: graph.dim]])
            trial = graph.error(moved)
            if trial >= error:  # not a descent: damp more (Levenberg-Marquardt) and retry
                if damping == 0.0:
                    base = INITIAL_DAMPING * float(np.bincount(a.indices, a.data * a.data).mean())
                damping = base if damping == 0.0 else damping * 10.0
                continue
            if damping == 0.0 and not robust:  # the undamped model's minimum bounds the optimum from below
                bound = max(bound, min(trial, error - predicted))
            elif damping == 0.0 and error - trial <= 0.1 * self.tolerance * trial:
                # IRLS's model lies above a robust loss (its majorizer): no bound from it, but
                # Gauss-Newton's last gain being this small says the minimum is near
                bound = max(bound, trial)
            done = damping == 0.0 and trial <= (1.0 + 0.5 * self.tolerance) * bound + FLOOR
            if done:  # the model at x̄ (this linearization) with its step δ is the state kept
                self._keep(graph, factor, gradient, error, delta[self.position[: graph.dim]])
            graph.set_estimate(moved)
            error = trial
            if done:
                break
            damping = damping / 10.0 if damping > base else 0.0
            a, b, _ = graph.linearize()
            a = _weighed_out(a)
        else:  # out of iterations: keep an undamped model at the estimate reached
            a, b, error = graph.linearize()
            a = _weighed_out(a)
            system = self._system(a)
            factor.cholesky_AAt_inplace(system)
            gradient = self._ordered(a) @ b
            self._keep(graph, factor, gradient, error, np.zeros(graph.dim))
        self.error = error
        self.lower_bound = bound
        self.pending = None
        self.due = None
        self.amended = False
        self.unverified = 0
        self.interval = 1

    @property
    def nbytes(self) -> int:
        """The arrays held (the CHOLMOD factor itself, about 12 bytes per entry of L, is not counted)."""
        return sum(rows.nbytes for rows in self.lin) + self.gradient.nbytes + self.position.nbytes

    def _keep(self, graph: FactorGraph, factor: Factor, gradient: np.ndarray, error: float, delta: np.ndarray) -> None:
        """x̄ = the estimate the model was linearized at; the estimate will be x̄ ⊕ δ (by state offset)."""
        self.factor = factor
        self._changed()
        self.gradient = gradient
        self.model_error = error
        self.delta = delta
        self.lin = []
        for block in graph.variables.blocks:
            rows = Rows(block.dim)
            rows.append(block.values.view)
            self.lin.append(rows)


def _weighed_out(a: sp.csc_matrix) -> sp.csc_matrix:
    """A without the entries of its columns that are all zero (the rows of factors at weight 0): a
    rejected factor then leaves no pattern, hence no fill, in the factor made from A."""
    count = np.diff(a.indptr)
    column = np.repeat(np.arange(a.shape[1]), count)
    empty = np.bincount(column, np.abs(a.data), minlength=a.shape[1]) == 0.0
    if not empty.any():
        return a
    keep = ~empty[column]
    indptr = np.concatenate([[0], np.cumsum(np.where(empty, 0, count))])
    return sp.csc_matrix((a.data[keep], a.indices[keep], indptr), shape=a.shape)


def _unit(size: int, places: np.ndarray) -> np.ndarray:
    """The unit columns e_p (size × len(places)) at ``places``."""
    unit = np.zeros((size, len(places)))
    unit[places, np.arange(len(places))] = 1.0
    return unit
