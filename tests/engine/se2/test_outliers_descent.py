"""The reduced problem's TLS objective (``tls_cost``) and the single-flip descent after GNC
(``tls_descent``), against a dense least-squares solve for every weight vector (brute force)."""

from __future__ import annotations

import itertools

import numpy as np

from slam_service.engine.se2.outliers import reduced_gnc, tls_cost, tls_descent


def _problem(rng: np.random.Generator, n: int, widths: list[int], prior: float
             ) -> tuple[np.ndarray, np.ndarray, list[np.ndarray], list[np.ndarray]]:
    """A quadratic ½(x-x₀)ᵀH(x-x₀) (information ``prior`` on a random basis) and candidate rows J_i, b_i."""
    q = np.linalg.qr(rng.normal(size=(n, n)))[0]
    h = q @ np.diag(prior * rng.uniform(0.5, 2.0, n)) @ q.T
    x0 = rng.normal(size=n)
    js = [rng.normal(size=(d, n)) for d in widths]
    bs = [rng.normal(size=d) for d in widths]
    return h, x0, js, bs


def _dense(h: np.ndarray, x0: np.ndarray, js: list[np.ndarray], bs: list[np.ndarray], w: np.ndarray,
           gates: np.ndarray) -> float:
    """min_x ½(x-x₀)ᵀH(x-x₀) + ½Σ w_i‖b_i + J_i x‖² + ½Σ (1-w_i) c̄²_i, solved densely."""
    a = h + sum(wi * j.T @ j for wi, j in zip(w, js, strict=True))
    g = h @ x0 - sum(wi * j.T @ b for wi, j, b in zip(w, js, bs, strict=True))
    x = np.linalg.solve(a, g)
    value = 0.5 * (x - x0) @ h @ (x - x0)
    value += 0.5 * sum(wi * np.sum((b + j @ x) ** 2) for wi, j, b in zip(w, js, bs, strict=True))
    return float(value + 0.5 * (1.0 - w) @ gates)


def _reduced(h: np.ndarray, x0: np.ndarray, js: list[np.ndarray], bs: list[np.ndarray], now: np.ndarray
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The active set's stacked residuals at the model's minimum at weights ``now``, S = J H⁻¹ Jᵀ, owners."""
    a = h + sum(wi * j.T @ j for wi, j in zip(now, js, strict=True))
    g = h @ x0 - sum(wi * j.T @ b for wi, j, b in zip(now, js, bs, strict=True))
    x = np.linalg.solve(a, g)
    jac = np.vstack(js)
    r = np.concatenate(bs) + jac @ x
    owner = np.concatenate([np.full(len(b), i) for i, b in enumerate(bs)])
    return r, jac @ np.linalg.solve(a, jac.T), owner


def test_tls_cost_is_the_dense_objective_difference() -> None:
    rng = np.random.default_rng(3)
    for _ in range(20):
        widths = [3, 2, 3, 3]
        h, x0, js, bs = _problem(rng, 8, widths, 1.0)
        gates = np.array([16.27, 13.82, 16.27, 16.27])
        now = rng.integers(0, 2, len(widths)).astype(float)
        r, s, owner = _reduced(h, x0, js, bs, now)
        base = _dense(h, x0, js, bs, now, gates)
        for ws in itertools.product((0.0, 1.0), repeat=len(widths)):
            w = np.array(ws)
            assert np.isclose(tls_cost(r, s, owner, gates, w - now, w) - 0.5 * (1.0 - now) @ gates,
                              _dense(h, x0, js, bs, w, gates) - base, rtol=1e-8, atol=1e-8)


def test_a_closure_an_open_chain_absorbs_is_rejected() -> None:
    """One wrong candidate on a weakly held state (an open chain's large S) with three true ones:
    GNC keeps it (it fits once the state bends to it), the descent rejects it, as the brute force."""
    rng = np.random.default_rng(5)
    n = 6
    h = np.diag([0.01, 0.01, 0.01, 1.0, 1.0, 1.0])  # x₀..x₂ weakly held: S = 100 there
    x_true = rng.normal(size=n)
    x0 = x_true.copy()
    js = [np.hstack([np.zeros((3, 3)), rng.normal(size=(3, 3))]) for _ in range(3)]
    bs = [-j @ x_true + 0.1 * rng.normal(size=3) for j in js]  # true: fit x_true
    wrong_j = np.hstack([np.eye(3), np.zeros((3, 3))])
    js.append(wrong_j)
    bs.append(-wrong_j @ x_true + np.array([60.0, -40.0, 30.0]))  # 60 σ off; (I + S)⁻¹ r fits its gate
    gates = np.full(4, 16.27)
    now = np.ones(4)
    r, s, owner = _reduced(h, x0, js, bs, now)
    gnc = reduced_gnc(r, s, owner, gates, now)
    assert np.array_equal(gnc, np.ones(4))  # GNC's local minimum: the wrong one kept
    w = tls_descent(r, s, owner, gates, now, gnc)
    costs = {ws: _dense(h, x0, js, bs, np.array(ws), gates) for ws in itertools.product((0.0, 1.0), repeat=4)}
    assert np.array_equal(w, np.array(min(costs, key=costs.__getitem__)))
    assert np.array_equal(w, [1.0, 1.0, 1.0, 0.0])


def test_descent_never_raises_the_objective() -> None:
    rng = np.random.default_rng(11)
    for _ in range(30):
        widths = [3] * 5
        h, x0, js, bs = _problem(rng, 7, widths, rng.choice([1e-3, 1.0]))
        bs = [b * rng.choice([1.0, 20.0]) for b in bs]
        gates = np.full(5, 16.27)
        now = np.ones(5)
        r, s, owner = _reduced(h, x0, js, bs, now)
        start = reduced_gnc(r, s, owner, gates, now)
        w = tls_descent(r, s, owner, gates, now, start)
        assert _dense(h, x0, js, bs, w, gates) <= _dense(h, x0, js, bs, start, gates) + 1e-9
        assert set(np.unique(w)) <= {0.0, 1.0}
