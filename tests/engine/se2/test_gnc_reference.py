"""The independent GNC-TLS of the tests against brute force, and its fixtures against their making.

Each fixture's outliers are known by construction; brute force (every inlier subset) must find
exactly them, at the end and at every prefix the fixture names; GNC must find the same set and
the same estimate. The residuals are checked against reference.py's, written apart.
"""

from __future__ import annotations

import numpy as np
import pytest

from .gnc_reference import CASES, Case, Problem, Result, brute_force, gnc, tls_weights
from .reference import Graph


@pytest.fixture(scope="module", params=CASES, ids=lambda make: make.__name__)
def case(request: pytest.FixtureRequest) -> Case:
    return request.param()


@pytest.fixture(scope="module")
def solved(case: Case) -> tuple[Result, Result]:
    """GNC's answer and brute force's on the whole fixture (brute force is the slow part)."""
    p = Problem(case.header, case.steps)
    return gnc(p), brute_force(p)


def test_residuals_are_reference_graphs(case: Case) -> None:
    """½ Σ ‖r_i‖² here equals reference.py's error at the same (perturbed) state, and least squares
    with every weight 1 lands on reference.py's optimum."""
    p, g = Problem(case.header, case.steps), Graph(case.header, case.steps)
    x = p.x0 + np.random.default_rng(0).normal(0.0, 0.05, len(p.x0))
    assert 0.5 * p.squared(x).sum() == pytest.approx(g.error(x), rel=1e-10)
    assert np.allclose(p.solve(np.ones(len(p.dims)), p.x0), g.solve(), atol=1e-6)


def test_tls_weights_bracket_the_gate() -> None:
    """1 below μ/(μ+1) c̄², 0 above (μ+1)/μ c̄², continuous between; a step at c̄² as μ → ∞."""
    gate, mu = np.array([9.0]), 0.5
    lower, upper = mu / (mu + 1) * 9.0, (mu + 1) / mu * 9.0
    for u, w in ((lower * 0.999, 1.0), (lower * 1.0001, 1.0), (upper * 0.9999, 0.0), (upper * 1.001, 0.0)):
        assert tls_weights(np.array([u]), gate, mu)[0] == pytest.approx(w, abs=1e-3)
    middle = tls_weights(np.array([9.0]), gate, mu)[0]
    assert 0.0 < middle < 1.0
    assert tls_weights(np.array([8.9, 9.1]), np.array([9.0, 9.0]), 1e6).tolist() == [1.0, 0.0]


def test_brute_force_finds_the_outliers_made(case: Case, solved: tuple[Result, Result]) -> None:
    assert solved[1].outliers == case.outliers


def test_gnc_agrees_with_brute_force(solved: tuple[Result, Result]) -> None:
    found, best = solved
    assert found.outliers == best.outliers
    assert found.cost == pytest.approx(best.cost, rel=1e-9)
    assert np.allclose(found.x, best.x, atol=1e-6)


def test_a_decision_changes_as_evidence_arrives() -> None:
    case = next(make() for make in CASES if make.__name__ == "flips_with_evidence")
    decided = {}
    for n, expected in case.prefixes.items():
        p = Problem(case.header, case.steps[:n])
        decided[n] = gnc(p).outliers
        assert decided[n] == expected == brute_force(p).outliers
    assert len(set(decided.values())) == 2


def test_tls_on_clean_data_is_least_squares(case: Case) -> None:
    """Without the wrong factors no residual passes its gate: GNC returns the least-squares optimum."""
    steps = [dict(s, loop_closures=[c for c in s["loop_closures"] if (c[0], k) not in case.outliers],
                  measurements=[m for m in s["measurements"] if (k, m[0]) not in case.outliers])
             for k, s in enumerate(case.steps)]
    p = Problem(case.header, steps)
    found = gnc(p)
    assert found.outliers == frozenset() and found.rounds == 0
    assert np.allclose(found.x, Graph(case.header, steps).solve(), atol=1e-7)
