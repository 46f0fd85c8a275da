"""The reduced problem of ``tls`` (outliers.py): the innovation-space step against dense solves.

For an active set A of candidates with whitened Jacobian rows J and residuals r (at the model's
minimum with A at weights w⁰), the engine predicts the residuals at the model's minimum with weights
w as r + δ, δ = −S (I + D S)⁻¹ D r, S = J H⁻¹ Jᵀ, D = diag(w − w⁰). Here that is checked against the
dense weighted normal equations of the whole linearized graph (gnc_reference.py's, Jacobians by
central differences, nothing of the engine), and the engine's S from its kept CHOLMOD factor against
a dense inverse of the same information.
"""

from __future__ import annotations

import numpy as np
import pytest

from slam_service.engine.se2 import SE2SLAM, SE2Settings
from slam_service.engine.se2.outliers import _stacked, decided_innovation, predicted_squared

from .gnc_reference import CASES, Problem

TLS = {"kernel": "tls", "probability": 0.99}


def _case(name: str):  # type: ignore[no-untyped-def]
    return next(make() for make in CASES if make.__name__ == name)


@pytest.mark.parametrize("name", ["grouped_outlier", "wrong_sighting"])
def test_reduced_step_is_the_dense_weighted_solve(name: str) -> None:
    """δ(w) from S alone equals J (Δx_w − Δx_w⁰) of the dense solves of the linearized graph, for
    weights that reject, halve and keep candidates (sightings and closures alike)."""
    case = _case(name)
    problem = Problem(case.header, case.steps)
    x = problem.x0 + 0.01 * np.sin(np.arange(len(problem.x0)))  # a point off every optimum
    candidates = np.flatnonzero(problem.candidate)
    rng = np.random.default_rng(7)
    w0 = np.ones(len(problem.dims))
    w0[candidates[::3]] = 0.0  # some of A out of H at first
    w = w0.copy()
    w[candidates] = rng.choice([0.0, 0.5, 1.0], size=len(candidates))

    h0, g0 = problem.normal_equations(x, w0)
    hw, gw = problem.normal_equations(x, w)
    # the rows of the candidates: their Jacobians and residuals at x, kind by kind as Problem stacks them
    rows, residuals = [], []
    for kind in problem.kinds:
        j, r = kind.jacobian(x), kind.whitened(x)
        for i in range(len(r)):
            full = np.zeros((j.shape[1], len(x)))
            full[:, kind.index[i]] = j[i]
            rows.append(full)
            residuals.append(r[i])
    jacobian = np.concatenate([rows[i] for i in candidates])
    at_x = np.concatenate([residuals[i] for i in candidates])
    owner = np.repeat(np.arange(len(candidates)), problem.dims[candidates])

    step0 = -np.linalg.solve(h0, g0)  # the model's minimum at w⁰, from x
    stepw = -np.linalg.solve(hw, gw)
    r = at_x + jacobian @ step0  # A's residuals there: what the engine starts from
    s = jacobian @ np.linalg.solve(h0, jacobian.T)
    expected = np.bincount(owner, (at_x + jacobian @ stepw) ** 2)
    got = predicted_squared(r, s, owner, (w - w0)[candidates])
    np.testing.assert_allclose(got, expected, rtol=1e-7, atol=1e-9)
    # and S at the new weights, what the review's bound keeps: J Hw⁻¹ Jᵀ
    np.testing.assert_allclose(decided_innovation(s, owner, (w - w0)[candidates]),
                               jacobian @ np.linalg.solve(hw, jacobian.T), rtol=1e-7, atol=1e-10)


@pytest.mark.parametrize("name", ["grouped_outlier", "wrong_sighting", "flips_with_evidence"])
def test_innovation_is_the_dense_inverse(name: str) -> None:
    """Solver.innovation (forward solves on the kept factor) is J H⁻¹ Jᵀ with H the dense information of
    the model at its linearization point, every candidate's rows in J."""
    case = _case(name)
    slam = SE2SLAM(SE2Settings.parse({**case.header, "robust": TLS}))
    for step in case.steps:
        slam.step(step)
    solver, graph = slam.solver, slam.graph
    solver.flush(graph)
    a, _, _ = graph.linearize(values=solver.linearization_point)
    h = (a @ a.T).toarray()
    kinds = slam.tls.kinds if slam.tls is not None else ()
    rows = [np.flatnonzero(kind.robust.view[:, 0]) for kind in kinds]
    _, j, _ = _stacked(graph, kinds, rows, solver.linearization_point)
    dense = j.T.toarray() @ np.linalg.solve(h, j.toarray())
    np.testing.assert_allclose(solver.innovation(j), dense, rtol=1e-8, atol=1e-10 * np.abs(dense).max())
