"""The incremental solver: Gauss-Newton on the whole graph, only when the error bound asks.

Let F_k be the error (½ Σ ρ) of the graph after step k and F*_k its minimum. Adding
factors never lowers the minimum, so a lower bound L ≤ F*_s taken at a solve at step
s stays one for every later step: F*_k ≥ F*_s ≥ L. A step that only adds leaves
(odometry to a new pose, the first sighting of a landmark) adds factors of zero
error and changes nothing else at the optimum; a step that adds loop closures or
re-sightings raises F_k by those factors' errors at the current estimate. While

    F_k(x) ≤ (1 + τ) L

(plus a floor of rounding) the estimate is within 1 + τ of the prefix optimum and nothing is solved.
Beyond it, Gauss-Newton (Levenberg-Marquardt when a step does not lower the error)
relinearizes everything and solves (J'J + λI) δ = -J'r with CHOLMOD, until the
error is within 1 + τ/2 of the bound it can now prove, the minimum of the
quadratic model: F(x) - ½ g'(J'J)⁻¹g (exact where the problem is linear, and its
linearization's optimum beside one).

Everything here is a function of the graph and of the previous bound: no clock.
"""

from __future__ import annotations

import numpy as np
from sksparse.cholmod import cholesky_AAt

from .graph import FactorGraph

TOLERANCE = 0.005  # τ: the estimate's error stays within 1 + τ of a lower bound of the optimum
FLOOR = 1e-9  # an error this small is rounding, not a reason to solve (the graph of leaves has 0)
MAX_ITERATIONS = 30
TAIL_ITERATIONS = 3
CONVERGED = 1e-12  # relative predicted decrease at which a Gauss-Newton step is rounding
INITIAL_DAMPING = 1e-6  # λ relative to the mean of diag(J'J), when Gauss-Newton does not descend


class Solver:
    """The bound L and the current error F, carried from step to step."""

    def __init__(self, tolerance: float = TOLERANCE) -> None:
        self.tolerance = tolerance
        self.lower_bound = 0.0
        self.error = 0.0
        self.solves = 0  # full relinearizations, for the benchmark
        self.iterations = 0

    def state(self) -> tuple[float, float, int, int]:
        return self.lower_bound, self.error, self.solves, self.iterations

    def restore(self, state: tuple[float, float, int, int]) -> None:
        self.lower_bound, self.error, self.solves, self.iterations = state

    def settle(self, graph: FactorGraph, first_between: int, first_sighting: int, first_offset: int) -> None:
        """After step k's factors joined (betweens from ``first_between``, sightings from
        ``first_sighting``; the variables from ``first_offset`` are p_k and newer): the new
        part is optimized alone, then everything if the bound no longer holds."""
        self.error += graph.error(first_between=first_between, first_sighting=first_sighting)
        if self.error > (1.0 + self.tolerance) * self.lower_bound + FLOOR:
            self.error += self.optimize_tail(graph, max(first_between - 1, 0), first_sighting, first_offset)
        if self.error > (1.0 + self.tolerance) * self.lower_bound + FLOOR:
            self.optimize(graph)

    def optimize_tail(self, graph: FactorGraph, first_between: int, first_sighting: int,
                      first_offset: int) -> float:
        """Gauss-Newton on p_k and what came after it alone, the rest held: the change of error.

        The tail's factors are the odometry into p_k and everything step k added; it
        is a few variables, solved densely.
        """
        change = 0.0
        for _ in range(TAIL_ITERATIONS):
            a, b, error = graph.linearize(first_between, first_sighting)
            local = a[first_offset:].toarray()
            try:
                delta = -np.linalg.solve(local @ local.T, local @ b)
            except np.linalg.LinAlgError:  # a sighting at range 0 leaves its landmark's bearing free
                break
            poses, landmarks = graph.retract(delta, first_offset)
            trial = graph.error(poses, landmarks, first_between, first_sighting)
            if not trial < error:
                break
            graph.set_estimate(poses, landmarks)
            change += trial - error
        return change

    def optimize(self, graph: FactorGraph) -> None:
        self.solves += 1
        damping = 0.0
        factor = None
        bound = self.lower_bound
        base = 0.0
        robust = graph.kernel is not None
        for _ in range(MAX_ITERATIONS):
            a, b, error = graph.linearize()
            self.iterations += 1
            if factor is None:
                factor = cholesky_AAt(a, beta=damping)
            else:
                factor.cholesky_AAt_inplace(a, beta=damping)
            gradient = a @ b
            delta = -factor(gradient)
            predicted = -0.5 * float(gradient @ delta)  # F - min of the (damped) quadratic model
            if predicted <= CONVERGED * error:  # at a minimum already
                bound = max(bound, error - predicted)
                break
            poses, landmarks = graph.retract(delta)
            trial = graph.error(poses, landmarks)
            if trial >= error:  # not a descent: damp more (Levenberg-Marquardt) and retry
                if damping == 0.0:
                    base = INITIAL_DAMPING * float(np.bincount(a.indices, a.data * a.data, minlength=a.shape[0]).mean())
                damping = base if damping == 0.0 else damping * 10.0
                continue
            graph.set_estimate(poses, landmarks)
            if damping == 0.0 and not robust:  # the undamped model's minimum bounds the optimum from below
                bound = max(bound, min(trial, error - predicted))
            elif damping == 0.0 and error - trial <= 0.1 * self.tolerance * trial:
                # IRLS's model lies above a robust loss (its majorizer): no bound from it, but
                # Gauss-Newton's last gain being this small says the minimum is near
                bound = max(bound, trial)
            damping = damping / 10.0 if damping > base else 0.0
            error = trial
            if error <= (1.0 + 0.5 * self.tolerance) * bound + FLOOR:
                break
        self.error = error
        self.lower_bound = bound
