"""A sparse fold in the order planned at the fold before: exact at every step, the same floats whatever
the ordering thread's timing, and an engine pickled with an order still being found continues bit for bit.

The reference is a dense solve written here, apart from the engine: Ω and ξ of one axis built
constraint by constraint, μ = Ω⁻¹ξ.
"""

from __future__ import annotations

import pickle
import time
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
import scipy.sparse as sp
from sksparse.cholmod import cholesky

from clients.robot import make_data
from slam_service.engine import GraphSLAM
from slam_service.engine.point import ordering
from slam_service.engine.point.sparse_prior import SparsePrior

WORLD = 200.0
# sparse from the first fold on, a fold every few steps
SPARSE: dict[str, Any] = {"active_limit": 4, "sparse_above": 0, "sparse_active_limit": 6}
needs_metis = pytest.mark.skipif(ordering._LIB is None, reason="libmetis cannot be loaded: no order is planned")


@pytest.fixture(autouse=True)
def planned_whatever_the_share(monkeypatch: pytest.MonkeyPatch) -> None:
    """These worlds are small: their folds add more than ordering.PLANNED_SHARE of the variables, and would
    find fresh orders. The floats' exactness and determinism are those of any order: plan them all."""
    monkeypatch.setattr(ordering, "PLANNED_SHARE", 1.0)


def dense_reference(data: Any, start: tuple[float, float], weight: float = 0.5) -> tuple[np.ndarray, dict[Any, Any]]:
    """(poses, landmark id -> mean) of the steps so far: the seed noise model, every noise 2 (weight 1/2), p_0
    pinned to ``start`` with weight 1; variables poses then landmarks by first sighting."""
    ids: dict[Any, int] = {}
    for measurements, _ in data:
        for m in measurements:
            ids.setdefault(m[0], len(ids))
    poses = len(data) + 1
    n = poses + len(ids)
    omega, xi = np.zeros((n, n)), np.zeros((n, 2))
    omega[0, 0] += 1.0
    xi[0] += start
    for k, (measurements, motion) in enumerate(data):
        links = [(poses + ids[m[0]], (m[1], m[2])) for m in measurements] + [(k + 1, tuple(motion))]
        for b, d in links:  # b - p_k = d
            omega[[k, b], [k, b]] += weight
            omega[k, b] -= weight
            omega[b, k] -= weight
            xi[k] -= np.multiply(weight, d)
            xi[b] += np.multiply(weight, d)
    mu = np.linalg.solve(omega, xi)
    return mu[:poses], {i: mu[poses + j] for i, j in ids.items()}


def planned(slam: GraphSLAM) -> ordering.PlannedOrdering | None:
    """The order the sparse prior planned for its next fold."""
    prior = slam._frontier.prior
    assert isinstance(prior, SparsePrior)
    return prior._next


def world(steps: int = 260, landmarks: int = 40, seed: int = 4) -> list[Any]:
    return make_data(steps, landmarks, WORLD, 40.0, 2.0, 2.0, 15.0, seed=seed).data


def run(data: list[Any]) -> Iterator[tuple[GraphSLAM, tuple[float, float]]]:
    slam = GraphSLAM(world_size=WORLD, **SPARSE)
    for measurements, motion in data:
        yield slam, slam.step(measurements, motion)


def floats(slam: GraphSLAM) -> tuple[bytes, dict[Any, tuple[float, float]]]:
    return slam.poses().tobytes(), slam.landmarks()


def slowed(monkeypatch: pytest.MonkeyPatch, seconds: float) -> list[float]:
    """Every order found ``seconds`` late (the thread sleeps first); returns the times the orders were done."""
    done: list[float] = []
    find = ordering.nested_dissection

    def late(adjacency: sp.csr_matrix) -> np.ndarray:
        time.sleep(seconds)
        order = find(adjacency)
        done.append(time.perf_counter())
        return order

    monkeypatch.setattr(ordering, "nested_dissection", late)
    return done


@needs_metis
def test_every_step_across_planned_folds_is_the_dense_solve() -> None:
    data = world()
    folds = 0
    for k, (slam, newest) in enumerate(run(data), 1):
        prior = slam._frontier.prior
        folds += isinstance(prior, SparsePrior) and prior._next is not None and slam._frontier.active.size <= 3
        poses, landmarks = dense_reference(data[:k], slam.settings.start)
        np.testing.assert_allclose(newest, poses[-1], rtol=0, atol=1e-9 * WORLD)
        np.testing.assert_allclose(slam.poses(), poses, rtol=0, atol=1e-9 * WORLD)
        estimate = slam.landmarks()
        assert estimate.keys() == landmarks.keys()
        for i, value in landmarks.items():
            np.testing.assert_allclose(estimate[i], value, rtol=0, atol=1e-9 * WORLD)
    assert folds > 20  # most of them in an order planned the fold before


def test_without_libmetis_every_fold_finds_its_own_order_and_is_exact(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(ordering, "_LIB", None)
    data = world(steps=120)
    for slam, _ in run(data):
        assert not slam.sparse or planned(slam) is None
    poses, landmarks = dense_reference(data, slam.settings.start)
    np.testing.assert_allclose(slam.poses(), poses, rtol=0, atol=1e-9 * WORLD)
    for i, value in landmarks.items():
        np.testing.assert_allclose(slam.landmarks()[i], value, rtol=0, atol=1e-9 * WORLD)


def replay(data: list[Any]) -> tuple[list[tuple[float, float]], tuple[bytes, dict[Any, tuple[float, float]]]]:
    """Every step's answer, then the trajectory and the landmarks at the end."""
    answers, last = [], None
    for slam, newest in run(data):
        answers.append(newest)
        last = slam
    assert last is not None
    return answers, floats(last)


@needs_metis
def test_the_floats_do_not_depend_on_when_the_order_is_ready(monkeypatch: pytest.MonkeyPatch) -> None:
    """A replay gives the same floats bit for bit, whether each fold found its order done or had to wait for
    a thread still at work."""
    data = world(steps=160)
    prompt = replay(data)
    done = slowed(monkeypatch, 0.02)
    assert replay(data) == prompt
    assert len(done) > 10  # the slowed thread did find the orders, which the folds waited for


@needs_metis
def test_an_engine_pickled_while_its_next_order_is_being_found_continues_bit_for_bit(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    data = world(steps=200)
    slowed(monkeypatch, 0.5)
    slam = GraphSLAM(world_size=WORLD, **SPARSE)
    for measurements, motion in data[:100]:
        slam.step(measurements, motion)
        pending = planned(slam) if slam.sparse else None
        if pending is not None and pending._thread is not None:
            break  # a fold has just planned the next order: its thread sleeps for half a second yet
    assert slam.sparse
    pending = planned(slam)
    assert pending is not None and pending._thread is not None and pending._thread.is_alive()
    copy = pickle.loads(pickle.dumps(slam))  # waits for the order, and pickles the order itself
    again = planned(copy)
    assert again is not None and again._thread is None
    monkeypatch.undo()
    for measurements, motion in data[slam.steps :]:
        assert slam.step(measurements, motion) == copy.step(measurements, motion)
    assert floats(slam) == floats(copy)


def test_the_extended_order_keeps_the_old_variables_in_their_order_and_puts_the_new_ones_last() -> None:
    """Ω of 5 poses and 3 landmarks (variables 0-4, 5-7), then of 7 poses and 4 landmarks (0-6, 7-10)."""
    planned = ordering.PlannedOrdering.__new__(ordering.PlannedOrdering)
    planned.__setstate__({"poses": 5, "landmarks": 3, "order": np.array([6, 0, 2, 7, 1, 3, 5, 4])})
    # landmarks 5, 6, 7 are now 7, 8, 9; poses 5, 6 and landmark 10 are new
    order = planned.extended(7, 4)
    assert order is not None and order.tolist() == [8, 0, 2, 9, 1, 3, 7, 4, 5, 6, 10]


@needs_metis
def test_nested_dissection_is_a_permutation_and_the_same_each_time() -> None:
    rng = np.random.default_rng(3)
    a = rng.integers(0, 300, 900)
    b = rng.integers(0, 300, 900)
    keep = a != b
    pattern = sp.coo_matrix((np.ones(keep.sum()), (a[keep], b[keep])), shape=(300, 300))
    graph = ordering.graph(pattern + pattern.T + sp.identity(300))
    assert graph.diagonal().tolist() == [0.0] * 300
    order = ordering.nested_dissection(graph)
    assert sorted(order.tolist()) == list(range(300))
    assert (ordering.nested_dissection(graph) == order).all()


@needs_metis
def test_an_order_planned_a_fold_ahead_fills_l_about_as_little_as_a_fresh_one(monkeypatch: pytest.MonkeyPatch) -> None:
    """40 steps after the fold it was found at (1.2 % new variables), L in the planned order has at most a
    quarter more nonzeros than in CHOLMOD's own METIS order for the same Ω; past the share, no order."""
    monkeypatch.undo()
    data = make_data(3001, 300, 1000.0, 50.0, 2.0, 2.0, 20.0, seed=2).data
    slam = GraphSLAM(world_size=1000.0)
    for measurements, motion in data[:2960]:
        slam.step(measurements, motion)
    earlier, landmarks = slam._constraints, len(slam.landmark_ids)
    omega, _ = earlier.axis_information(landmarks)
    planned = ordering.PlannedOrdering(omega, earlier.steps + 1, landmarks)
    for measurements, motion in data[2960:]:
        slam.step(measurements, motion)
    omega, _ = slam._constraints.axis_information(len(slam.landmark_ids))
    order = planned.extended(slam.steps + 1, len(slam.landmark_ids))
    assert order is not None
    assert sorted(order.tolist()) == list(range(omega.shape[0]))
    ahead = cholesky(omega.tocsr()[order][:, order].tocsc(), ordering_method="natural").L().nnz
    fresh = cholesky(omega.tocsc(), ordering_method="metis").L().nnz
    assert ahead <= 1.25 * fresh
    share = int(ordering.PLANNED_SHARE * omega.shape[0]) + 1  # new poses that take it past the share
    assert planned.extended(slam.steps + 1 + share, len(slam.landmark_ids)) is None


def test_a_map_within_twice_the_bound_is_never_folded_and_is_exact_at_every_step() -> None:
    """40 landmarks, a bound of 20: the frontier is kept active whole; with a bound of 8 it folds."""
    data = world(steps=150)
    small = GraphSLAM(world_size=WORLD, active_limit=20)
    folding = GraphSLAM(world_size=WORLD, active_limit=8)
    for k, (measurements, motion) in enumerate(data, 1):
        newest = small.step(measurements, motion)
        folding.step(measurements, motion)
        assert small._frontier.prior.size == 1  # the first pose alone: nothing was ever folded
        if k % 25 == 0:
            poses, landmarks = dense_reference(data[:k], small.settings.start)
            np.testing.assert_allclose(newest, poses[-1], rtol=0, atol=1e-9 * WORLD)
            for i, value in landmarks.items():
                np.testing.assert_allclose(small.landmarks()[i], value, rtol=0, atol=1e-9 * WORLD)
    assert len(small.landmark_ids) == 40
    assert folding._frontier.prior.size > 1
