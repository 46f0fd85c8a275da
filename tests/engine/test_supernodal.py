"""The supernodal factor against a dense inverse of the same Ω."""

from __future__ import annotations

import pickle

import numpy as np
import pytest
import scipy.sparse as sp

from clients.robot import make_data
from slam_service.engine import GraphSLAM
from slam_service.engine.supernodal import Supernodal


def information(n: int, seed: int) -> sp.csc_matrix:
    """A graph's Laplacian plus a diagonal: symmetric positive definite, sparse, with long and short cycles."""
    rng = np.random.default_rng(seed)
    a = np.concatenate((np.arange(n - 1), rng.integers(0, n, 3 * n)))
    b = np.concatenate((np.arange(1, n), rng.integers(0, n, 3 * n)))
    w = rng.uniform(0.1, 2.0, len(a))
    keep = a != b
    a, b, w = a[keep], b[keep], w[keep]
    rows = np.concatenate((a, b, a, b, np.arange(n)))
    cols = np.concatenate((a, b, b, a, np.arange(n)))
    vals = np.concatenate((w, w, -w, -w, rng.uniform(0.01, 1.0, n)))
    return sp.csc_matrix((vals, (rows, cols)), shape=(n, n))


@pytest.mark.parametrize(("n", "seed"), [(1, 0), (2, 1), (40, 2), (300, 3)])
def test_the_paths_give_the_dense_inverse_and_the_solution_the_dense_solve(n: int, seed: int) -> None:
    omega = information(n, seed)
    rhs = np.random.default_rng(seed).normal(size=(n, 2))
    factor = Supernodal(omega, rhs)
    dense = omega.toarray()
    sigma = np.linalg.inv(dense)
    np.testing.assert_allclose(factor.solution, np.linalg.solve(dense, rhs), rtol=0, atol=1e-9)
    paths = [dict(factor.path(i)) for i in range(n)]
    for i in range(n):
        for j in range(i, n, max(1, n // 17)):
            shared = paths[i].keys() & paths[j].keys()
            value = sum(float(paths[i][s] @ paths[j][s]) for s in shared)
            assert value == pytest.approx(sigma[i, j], abs=1e-9)


@pytest.mark.parametrize(("n", "seed"), [(3, 4), (200, 5)])
def test_the_backward_pass_of_a_path_is_a_column_of_the_inverse(n: int, seed: int) -> None:
    omega = information(n, seed)
    factor = Supernodal(omega, np.zeros((n, 2)))
    sigma = np.linalg.inv(omega.toarray())
    for i in (0, n // 2, n - 1):
        column = factor.backward({s: np.column_stack((g, 2 * g)) for s, g in factor.path(i)})
        np.testing.assert_allclose(column[:, 0], sigma[:, i], rtol=0, atol=1e-9)
        np.testing.assert_allclose(column[:, 1], 2 * sigma[:, i], rtol=0, atol=1e-9)


def test_a_path_leaves_no_trace_for_the_next() -> None:
    """path() works in a scratch vector that must be all zeros again when it returns."""
    omega = information(120, 6)
    factor = Supernodal(omega, np.zeros((120, 2)))
    first = factor.path(7)
    for i in range(120):
        factor.path(i)
    again = factor.path(7)
    assert [s for s, _ in first] == [s for s, _ in again]
    for (_, g), (_, h) in zip(first, again, strict=True):
        np.testing.assert_array_equal(g, h)


def test_a_sparse_engine_pickled_mid_run_continues_bit_for_bit() -> None:
    world = make_data(300, 40, 200.0, 40.0, 2.0, 2.0, 15.0, seed=9)
    slam = GraphSLAM(world_size=200.0, active_limit=8, sparse_above=0, sparse_active_limit=12)
    for measurements, motion in world.data[:150]:
        slam.step(measurements, motion)
    assert slam.sparse
    copy = pickle.loads(pickle.dumps(slam))
    for measurements, motion in world.data[150:]:
        assert slam.step(measurements, motion) == copy.step(measurements, motion)
    assert slam.landmarks() == copy.landmarks()
    assert (slam.poses() == copy.poses()).all()


@pytest.mark.parametrize(("n", "seed"), [(60, 7), (300, 8)])
def test_a_factor_for_some_variables_keeps_their_paths_alone_and_they_are_exact(n: int, seed: int) -> None:
    """With ``wanted``, only the supernodes on those variables' paths are kept: their paths and the
    backward pass still give the dense inverse, a path of another variable is refused, and it holds less."""
    omega = information(n, seed)
    wanted = n // 2
    factor = Supernodal(omega, np.zeros((n, 2)), wanted=wanted)
    sigma = np.linalg.inv(omega.toarray())
    paths = {i: dict(factor.path(i)) for i in range(wanted, n)}
    for i in range(wanted, n, 3):
        for j in range(i, n, 5):
            shared = paths[i].keys() & paths[j].keys()
            assert sum(float(paths[i][s] @ paths[j][s]) for s in shared) == pytest.approx(sigma[i, j], abs=1e-9)
    column = factor.backward({s: np.column_stack((g, -g)) for s, g in factor.path(n - 2)})
    np.testing.assert_allclose(column[:, 0], sigma[wanted:, n - 2], rtol=0, atol=1e-9)
    np.testing.assert_allclose(column[:, 1], -sigma[wanted:, n - 2], rtol=0, atol=1e-9)
    with pytest.raises(IndexError, match="below the wanted"):
        factor.path(wanted - 1)
    assert factor.nbytes() < Supernodal(omega, np.zeros((n, 2))).nbytes()


@pytest.mark.parametrize(("n", "seed", "wanted"), [(1, 10, 0), (50, 11, 0), (400, 12, 150)])
def test_a_walk_over_several_variables_gives_their_block_of_the_dense_inverse(n: int, seed: int, wanted: int) -> None:
    """One walk for V (random sets sharing most of their paths, neighbours in Ω, one variable, repeats):
    Gᵀ G is Σ[V, V] in V's order, and each column of G is that variable's own path."""
    omega = information(n, seed)
    factor = Supernodal(omega, np.zeros((n, 2)), wanted=wanted)
    sigma = np.linalg.inv(omega.toarray())
    rng = np.random.default_rng(seed)
    sets = [[n - 1], [wanted], list(range(wanted, n)), rng.integers(wanted, n, min(n, 25)).tolist(),
            [n - 1, wanted, n - 1, wanted], rng.permutation(np.arange(wanted, n))[: max(1, (n - wanted) // 3)].tolist()]
    for v in sets:
        walk = factor.walk(v)
        np.testing.assert_allclose(walk.gram(), sigma[np.ix_(v, v)], rtol=0, atol=1e-9)
        rank = walk.rank
        for k in {0, len(v) // 2, len(v) - 1}:
            own = dict(factor.path(v[k]))
            column = {s: g[:, rank[k] - a] for s, a, b, g in walk.steps if a <= rank[k] < b}
            assert set(own) <= set(column)  # the supernodes off a path may hold its column, as zeros
            for s, g in column.items():
                np.testing.assert_allclose(g, own.get(s, np.zeros_like(g)), rtol=0, atol=1e-12)
    assert factor.walk([]).gram().shape == (0, 0)
    with pytest.raises(IndexError, match="below the wanted"):
        factor.walk([n - 1, wanted - 1] if wanted else [-1])


def test_the_variances_of_many_variables_walked_in_chunks_are_the_dense_inverse_s_diagonal() -> None:
    n = 300
    omega = information(n, 13)
    factor = Supernodal(omega, np.zeros((n, 2)), wanted=40)
    sigma = np.linalg.inv(omega.toarray())
    v = np.random.default_rng(13).permutation(np.arange(40, n))
    for chunk in (1, 7, 1000):
        np.testing.assert_allclose(factor.variances(v, chunk), np.diag(sigma)[v], rtol=0, atol=1e-9)
    assert len(factor.variances(np.empty(0, dtype=np.intp))) == 0


@pytest.mark.parametrize(("n", "seed", "wanted"), [(2, 14, 0), (80, 15, 0), (300, 16, 120)])
def test_each_kept_block_is_its_supernode_s_columns_of_the_dense_factor(n: int, seed: int, wanted: int) -> None:
    """The blocks against numpy's Cholesky factor of Ω permuted into the factor's order (L is unique): a kept
    supernode's block holds its columns on its rows, zeros above the diagonal, and the columns have nothing
    off those rows (the random graph's separators make supernodes several columns wide)."""
    omega = information(n, seed)
    factor = Supernodal(omega, np.zeros((n, 2)), wanted=wanted)
    order = np.argsort(factor.iperm)  # column of L -> variable
    lower = np.linalg.cholesky(omega.toarray()[np.ix_(order, order)])
    assert set(factor.of[factor.iperm[wanted:]].tolist()) <= set(factor.blocks)  # the wanted ones' are kept
    wide = 0
    for s, block in factor.blocks.items():
        first, w, rows = int(factor.first[s]), factor.widths[s], factor.rows[s]
        assert block.shape == (len(rows), w)
        assert (rows[:w] == np.arange(first, first + w)).all()
        scale = float(np.abs(lower).max())
        np.testing.assert_allclose(block, lower[rows, first : first + w], rtol=0, atol=1e-12 * scale)
        off = np.ones(n, dtype=bool)
        off[rows] = False
        assert not lower[off, first : first + w].any()
        assert (np.triu(block[:w], 1) == 0).all()
        wide += w > 1 and len(rows) > w
    assert n < 80 or wide  # supernodes wider than a column, with rows below them, were checked
