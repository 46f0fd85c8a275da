"""Data association (engine/association.py) against references written here, apart from it.

The references: χ² quantiles from the closed-form CDF of an even number of degrees of
freedom, solved by bisection (not scipy); measurement functions written again here and
differentiated by finite differences; and a brute force over every hypothesis of a step
with its D²_H by one dense solve.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from slam_service.engine.association import (
    Linear,
    Linearized,
    RangeBearing,
    SpatialIndex,
    associate,
    candidates,
    gate,
    gated,
    jcbb,
    nearest_neighbour,
)


def chi2_quantile(dof: int, p: float) -> float:
    """For even dof = 2k: CDF(x) = 1 - e^(-x/2) Σ_{i<k} (x/2)^i / i!, inverted by bisection."""
    k = dof // 2
    assert dof == 2 * k

    def cdf(x: float) -> float:
        return 1.0 - math.exp(-x / 2) * sum((x / 2) ** i / math.factorial(i) for i in range(k))

    lo, hi = 0.0, 1000.0
    for _ in range(200):
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if cdf(mid) < p else (lo, mid)
    return (lo + hi) / 2


def h_point(x: np.ndarray, j: int) -> np.ndarray:
    """Landmark j minus the robot, on the joint state x = (p, l_0, l_1, ...)."""
    return x[2 + 2 * j:4 + 2 * j] - x[:2]


def h_range_bearing(x: np.ndarray, j: int) -> np.ndarray:
    lx, ly = x[3 + 2 * j], x[4 + 2 * j]
    dx, dy = lx - x[0], ly - x[1]
    return np.array([math.hypot(dx, dy), math.atan2(dy, dx) - x[2]])


def angle(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def numeric_jacobian(
    h: Callable[[np.ndarray, int], np.ndarray], x: np.ndarray, j: int, eps: float = 1e-6
) -> np.ndarray:
    cols = []
    for c in range(len(x)):
        e = np.zeros(len(x))
        e[c] = eps
        diff = h(x + e, j) - h(x - e, j)
        diff[1:] = [angle(v) for v in diff[1:]] if h is h_range_bearing else diff[1:]
        cols.append(diff / (2 * eps))
    return np.stack(cols, axis=1)


class Reference:
    """A step's problem built from h, finite-difference Jacobians and P, as a textbook would."""

    def __init__(self, bearing: bool, x: np.ndarray, n: int, cov: np.ndarray, z: np.ndarray, noise: np.ndarray) -> None:
        self.h = h_range_bearing if bearing else h_point
        self.bearing = bearing
        self.x, self.n, self.cov, self.z, self.noise = x, n, cov, z, noise
        self.jac = [numeric_jacobian(self.h, x, j) for j in range(n)]

    def nu(self, i: int, j: int) -> np.ndarray:
        v = self.z[i] - self.h(self.x, j)
        if self.bearing:
            v[1] = angle(v[1])
        return v

    def d2(self, pairs: list[tuple[int, int]]) -> float:
        if not pairs:
            return 0.0
        nu = np.concatenate([self.nu(i, j) for i, j in pairs])
        jac = np.concatenate([self.jac[j] for _, j in pairs])
        s = jac @ self.cov @ jac.T
        for a, (i, _) in enumerate(pairs):
            s[2 * a:2 * a + 2, 2 * a:2 * a + 2] += self.noise[i]
        return float(nu @ np.linalg.solve(s, nu))

    def brute_force(self, p: float) -> list[tuple[int, float, tuple[int | None, ...]]]:
        """Every admissible hypothesis (mutually exclusive, individually compatible, every prefix in
        sighting order jointly compatible) as (pairings, D²_H, pairs), best first."""
        m = len(self.z)
        single = chi2_quantile(2, p)
        out = []
        for pairs in itertools.product([None, *range(self.n)], repeat=m):
            chosen = [j for j in pairs if j is not None]
            if len(set(chosen)) != len(chosen):
                continue
            hyp = [(i, j) for i, j in enumerate(pairs) if j is not None]
            if any(self.d2([pair]) > single for pair in hyp):
                continue
            if any(self.d2(hyp[:k]) > chi2_quantile(2 * k, p) for k in range(1, len(hyp) + 1)):
                continue
            out.append((len(hyp), self.d2(hyp), pairs))
        out.sort(key=lambda t: (-t[0], t[1]))
        return out


def random_step(seed: int) -> tuple[bool, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A small step: a few landmarks in a cluster, a joint covariance with correlations, sightings
    of some of them (noisy, some under a shared pose error) and maybe a spurious one."""
    rng = np.random.default_rng(seed)
    bearing = bool(rng.integers(2))
    n = int(rng.integers(1, 5))
    r = 3 if bearing else 2
    pose = np.array([*rng.normal(0, 1, 2), rng.uniform(-math.pi, math.pi)])[:r]
    centre = pose[:2] + rng.uniform(3, 8) * np.array([math.cos(t := rng.uniform(-math.pi, math.pi)), math.sin(t)])
    landmarks = centre + rng.normal(0, rng.uniform(0.2, 1.5), (n, 2))
    dim = r + 2 * n
    a = rng.normal(0, 1, (dim, dim)) * rng.uniform(0.05, 0.4)
    cov = a @ a.T + 1e-3 * np.eye(dim)
    if bearing:
        cov[2, :] *= 0.1
        cov[:, 2] *= 0.1
    x = np.concatenate([pose, landmarks.ravel()])
    h = h_range_bearing if bearing else h_point
    sd = np.array([rng.uniform(0.1, 0.5), rng.uniform(0.01, 0.05)]) if bearing else np.full(2, rng.uniform(0.1, 0.5))
    m = int(rng.integers(1, 5))
    seen = rng.permutation(n)
    z, noise = [], []
    shift = rng.multivariate_normal(np.zeros(dim), cov)
    for i in range(m):
        noise.append(np.diag(sd ** 2))
        if i < n and rng.uniform() < 0.85:
            zi = h(x + shift, int(seen[i])) + rng.normal(0, 1, 2) * sd
        else:
            zi = h(x, int(rng.integers(n))) + rng.normal(0, 4, 2) * sd
        if bearing:
            zi[1] = angle(zi[1])
        z.append(zi)
    return bearing, x, cov, np.array(z), np.array(noise), landmarks


def random_problem(seed: int) -> tuple[Reference, Linearized]:
    """A random step as the reference sees it and as the module builds it."""
    bearing, x, cov, z, noise, landmarks = random_step(seed)
    model = RangeBearing() if bearing else Linear()
    ref = Reference(bearing, x, len(landmarks), cov, z, noise)
    return ref, Linearized.build(model, x[:model.pose_dim], landmarks, cov, z, noise)


@settings(max_examples=400, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_jcbb_is_the_best_hypothesis_of_a_brute_force(seed: int) -> None:
    ref, problem = random_problem(seed)
    found = jcbb(problem, 0.99, confidence=0.5)  # rivals never contest: the search's best alone
    everything = ref.brute_force(0.99)
    pairings, best, pairs = everything[0]
    assert found.pairings == pairings
    assert found.distance == pytest.approx(best, rel=1e-6, abs=1e-9)
    assert ref.d2([(i, j) for i, j in enumerate(found.pairs) if j is not None]) == pytest.approx(best, rel=1e-6)
    runner_up = next((t for t in everything[1:] if t[0] == pairings), None)
    if runner_up is None or runner_up[1] > best * (1 + 1e-6) + 1e-9:
        assert found.pairs == pairs
    chosen = [j for j in found.pairs if j is not None]
    assert len(chosen) == len(set(chosen))  # mutual exclusion


@settings(max_examples=400, deadline=None)
@given(st.integers(0, 2**32 - 1), st.sampled_from([0.6, 0.9, 0.99]))
def test_a_pairing_a_rival_contests_is_left_unpaired(seed: int, confidence: float) -> None:
    """Against the brute force: a pairing of the best hypothesis is kept only when every other one with
    as many pairings and a D²_H below the best's + 2 ln(c / (1 - c)) pairs that sighting alike."""
    ref, problem = random_problem(seed)
    everything = ref.brute_force(0.99)
    pairings, best, pairs = everything[0]
    delta = 2 * math.log(confidence / (1 - confidence))
    same = [t for t in everything if t[0] == pairings]
    if pairings == 0 or (len(same) > 1 and same[1][1] <= best * (1 + 1e-6) + 1e-9):
        return  # nothing to contest, or a tie for the best (which one is best is rounding's)
    if any(abs(t[1] - best - delta) < 1e-6 * (1 + best) for t in same):
        return  # a rival on the margin's edge
    rivals = [t[2] for t in same if t[1] < best + delta]
    expected = tuple(j if all(r[i] == j for r in rivals) else None for i, j in enumerate(pairs))
    found = jcbb(problem, 0.99, confidence=confidence)
    assert found.pairs == expected
    assert found.distance == pytest.approx(ref.d2([(i, j) for i, j in enumerate(expected) if j is not None]),
                                           rel=1e-6, abs=1e-9)


def test_twins_seen_together_either_way_are_kept_aside() -> None:
    """Two sightings between twins, each pairing order nearly as likely as the other: at c = 0.9 (a
    margin of 2 ln 9 = 4.39 in D²_H) neither pairing is made, and both sightings are kept aside; with
    the rule off (c = 0.5) JCBB pairs them the nearer way."""
    model = Linear()
    landmarks = np.array([[10.0, 0.0], [11.0, 0.0]])
    cov = _known(2, 1e-6, 1e-6)
    z = np.array([[10.4, 0.0], [10.6, 0.0]])  # D²: (0.16, 0.36) against (0.36, 0.16) swapped
    noise = np.tile(np.eye(2) * 0.25, (2, 1, 1))  # σ 0.5: the twins are 2 σ apart
    problem = Linearized.build(model, np.zeros(2), landmarks, cov, z, noise)
    straight, swapped = (0.4**2 + 0.4**2) / 0.25, (0.6**2 + 0.6**2) / 0.25  # 1.28 and 2.88
    assert problem.joint([(0, 0), (1, 1)]) == pytest.approx(straight, rel=1e-5)
    assert problem.joint([(0, 1), (1, 0)]) == pytest.approx(swapped, rel=1e-5)
    assert associate(problem, confidence=0.5).pairs == (0, 1)
    decision = associate(problem, confidence=0.9)  # 2.88 - 1.28 = 1.6 < 4.39
    assert decision.pairs == (None, None) and decision.aside == (True, True)
    assert associate(problem, confidence=0.6).pairs == (0, 1)  # 2 ln 1.5 = 0.81 < 1.6: no rival


@settings(max_examples=200, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_individual_distances_and_predicted_covariance_against_finite_differences(seed: int) -> None:
    ref, problem = random_problem(seed)
    d2 = problem.individual()
    expected = np.array([[ref.d2([(i, j)]) for j in range(ref.n)] for i in range(len(ref.z))])
    np.testing.assert_allclose(d2, expected, rtol=1e-5)


def test_gate_is_the_chi2_quantile() -> None:
    assert gate(2, 0.99) == pytest.approx(-2 * math.log(0.01), rel=1e-12)  # 9.2103
    for dof in (2, 4, 6, 8):
        for p in (0.9, 0.99, 0.9999):
            assert gate(dof, p) == pytest.approx(chi2_quantile(dof, p), rel=1e-9)


def test_a_sighting_pairs_just_inside_the_gate_and_not_just_outside() -> None:
    """D² by hand from an explicit covariance: S = P_ll + P_pp - 2 P_pl + R."""
    model = Linear()
    pose, landmark = np.array([1.0, 2.0]), np.array([[4.0, 3.0]])
    cov = np.array([[0.30, 0.05, 0.10, 0.00],
                    [0.05, 0.20, 0.00, 0.08],
                    [0.10, 0.00, 0.50, 0.10],
                    [0.00, 0.08, 0.10, 0.40]])
    noise = np.array([[[0.25, 0.0], [0.0, 0.25]]])
    s = cov[2:, 2:] + cov[:2, :2] - cov[:2, 2:] - cov[2:, :2] + noise[0]
    np.testing.assert_allclose(s, [[0.85, 0.15], [0.15, 0.69]])  # 0.5 + 0.3 - 0.2 + 0.25, ...
    det = 0.85 * 0.69 - 0.15 * 0.15
    inverse = np.array([[0.69, -0.15], [-0.15, 0.85]]) / det
    direction = np.array([0.6, -0.8])
    unit_d2 = direction @ inverse @ direction
    limit = -2 * math.log(0.01)
    for factor, paired in ((0.999, True), (1.001, False)):
        nu = direction * math.sqrt(limit / unit_d2 * factor)
        z = (landmark[0] - pose + nu)[None]
        problem = Linearized.build(model, pose, landmark, cov, z, noise)
        assert problem.individual()[0, 0] == pytest.approx(limit * factor, rel=1e-12)
        decision = associate(Linearized.build(model, pose, landmark, cov, z, noise))
        assert decision.pairs == ((0,) if paired else (None,))


def _known(n: int, pose_var: float, landmark_var: float, pose_dim: int = 2) -> np.ndarray:
    cov = np.eye(pose_dim + 2 * n) * landmark_var
    cov[:pose_dim, :pose_dim] = np.eye(pose_dim) * pose_var
    return cov


def test_twin_landmarks_two_sightings_nearest_neighbour_loses_one() -> None:
    """Twins 2.5 σ apart: z0 is nearer B, but only z0 → A, z1 → B pairs both."""
    model = Linear()
    pose = np.zeros(2)
    landmarks = np.array([[10.0, 0.0], [12.5, 0.0]])
    cov = _known(2, 1e-6, 1e-6)
    z = np.array([[11.5, 0.0], [14.5, 0.0]])
    noise = np.tile(np.eye(2), (2, 1, 1))
    joint = associate(Linearized.build(model, pose, landmarks, cov, z, noise))
    assert joint.pairs == (0, 1)
    assert joint.distance == pytest.approx(1.5**2 + 2.0**2, rel=1e-5)
    greedy = associate(Linearized.build(model, pose, landmarks, cov, z, noise), joint=False)
    assert greedy.pairs == (1, None)


def test_twin_landmarks_under_a_pose_error_joint_compatibility_keeps_them_apart() -> None:
    """A shared pose error moves both sightings one way: each is individually compatible with
    both twins, the nearest-neighbour pairing swaps them, the joint one does not."""
    model = Linear()
    pose = np.zeros(2)
    landmarks = np.array([[10.0, 0.0], [11.0, 0.0]])
    cov = _known(2, 9.0, 1e-4)
    offset = np.array([0.9, 0.0])
    z = landmarks - pose + offset + np.array([[0.0, 0.01], [0.0, -0.01]])
    noise = np.tile(np.eye(2) * 0.01, (2, 1, 1))
    problem = Linearized.build(model, pose, landmarks, cov, z, noise)
    assert (problem.individual() <= gate(2, 0.99)).all()
    assert jcbb(problem).pairs == (0, 1)
    assert nearest_neighbour(problem).pairs == (1, 0)


def test_bearings_around_pi_pair_with_the_landmark_behind() -> None:
    """Behind the robot a bearing of π - ε and one of -π + ε are 2ε apart: a gate that compared
    the raw numbers would see 2π and make a duplicate landmark."""
    model = RangeBearing()
    pose = np.array([0.0, 0.0, 0.0])
    landmarks = np.array([[-10.0, 0.02], [-10.0, 5.0]])  # the first at bearing π - 0.002
    cov = _known(2, 1e-4, 1e-4, 3)
    noise = np.tile(np.diag([0.1**2, 0.01**2]), (1, 1, 1))
    z = np.array([[10.0, -math.pi + 0.003]])
    h, _, _ = model.predict(pose, landmarks)
    assert h[0, 1] > 3.1 and z[0, 1] < -3.1
    decision = associate(Linearized.build(model, pose, landmarks, cov, z, noise))
    assert decision.pairs == (0,)
    ref = Reference(True, np.concatenate([pose, landmarks.ravel()]), 2, cov, z, noise)
    assert decision.distance == pytest.approx(ref.d2([(0, 0)]), rel=1e-6)
    raw = np.array([z[0, 0] - h[0, 0], z[0, 1] - h[0, 1]])  # the trap: no wrap
    s = noise[0] + np.diag([1e-4, 1e-4 / 100])  # at least R: the unwrapped distance is far past any gate
    assert raw @ np.linalg.solve(s, raw) > 1e4


def test_mutual_exclusion_two_sightings_one_landmark() -> None:
    model = Linear()
    pose, landmarks = np.zeros(2), np.array([[5.0, 5.0]])
    cov = _known(1, 0.01, 0.01)
    z = np.array([[5.05, 5.0], [4.98, 5.01]])
    noise = np.tile(np.eye(2) * 0.04, (2, 1, 1))
    problem = Linearized.build(model, pose, landmarks, cov, z, noise)
    decision = associate(problem, confidence=0.5)
    assert decision.pairs == (None, 0)  # the nearer one
    assert decision.aside == (True, False)  # the other: which of the two is the landmark is uncertain
    decision = associate(problem)  # and either is nearly as likely the landmark: neither is paired
    assert decision.pairs == (None, None) and decision.aside == (True, True)


def test_too_near_to_be_new_is_kept_aside() -> None:
    """Beyond the pairing gate χ²₂(0.99) = 9.21 but within χ²₂(0.9999) = 18.42 of a known landmark:
    aside, also when another sighting took that landmark; beyond that: new."""
    model = Linear()
    pose, landmarks = np.zeros(2), np.array([[0.0, 10.0], [30.0, 0.0]])
    cov = _known(2, 0.0, 0.0)
    noise = np.tile(np.eye(2), (3, 1, 1))
    z = np.array([[0.0, 10.0 + math.sqrt(12.0)],   # D² 12 to the first: aside
                  [0.0, -20.0],                    # far from both: new
                  [30.0, 0.2]])                    # paired with the second
    decision = associate(Linearized.build(model, pose, landmarks, cov + 1e-12 * np.eye(6), z, noise))
    assert decision.pairs == (None, None, 1)
    assert decision.aside == (True, False, False)
    assert decision.new == (False, True, False)
    # the same sighting when the landmark near it is taken by a better one: aside still
    z2 = np.array([[0.0, 10.0 + math.sqrt(12.0)], [0.0, 10.1]])
    d2 = associate(Linearized.build(model, pose, landmarks, cov + 1e-12 * np.eye(6), z2, noise[:2]))
    assert d2.pairs == (None, 0) and d2.aside == (True, False)
    # and beyond the looser gate: new
    z3 = np.array([[0.0, 10.0 + math.sqrt(19.0)]])
    far = Linearized.build(model, pose, landmarks, cov + 1e-12 * np.eye(6), z3, noise[:1])
    assert associate(far).new == (True,)


def test_no_candidates_every_sighting_is_new() -> None:
    noise = np.tile(np.eye(2), (2, 1, 1))
    decision = associate(Linearized.build(Linear(), np.zeros(2), np.empty((0, 2)), np.eye(2), np.ones((2, 2)), noise))
    assert decision.pairs == (None, None) and decision.new == (True, True)


def test_probabilities_out_of_order_are_refused() -> None:
    problem = Linearized.build(Linear(), np.zeros(2), np.empty((0, 2)), np.eye(2), np.ones((1, 2)), np.eye(2)[None])
    with pytest.raises(ValueError, match="new_probability"):
        associate(problem, probability=0.99, new_probability=0.9)


@settings(max_examples=200, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_candidates_hold_every_landmark_that_can_pass_the_loose_gate(seed: int) -> None:
    """For the point model the Euclidean bound is exact (slack 1): none that passes is left out."""
    rng = np.random.default_rng(seed)
    n, m = int(rng.integers(1, 30)), int(rng.integers(1, 5))
    landmarks = rng.uniform(-20, 20, (n, 2))
    a = rng.normal(0, 1, (2 + 2 * n, 2 + 2 * n)) * rng.uniform(0.05, 0.6)
    cov = a @ a.T + 1e-3 * np.eye(2 + 2 * n)
    pose = rng.normal(0, 1, 2)
    z = rng.uniform(-20, 20, (m, 2))
    noise = np.tile(np.eye(2) * rng.uniform(0.01, 1.0), (m, 1, 1))
    sd = np.sqrt(np.array([np.linalg.eigvalsh(cov[2 + 2 * j:4 + 2 * j, 2 + 2 * j:4 + 2 * j])[-1] for j in range(n)]))
    picked = set(candidates(Linear(), pose, cov[:2, :2], landmarks, sd, z, noise, 0.9999, slack=1.0).tolist())
    d2 = Linearized.build(Linear(), pose, landmarks, cov, z, noise).individual()
    passing = set(np.flatnonzero((d2 <= chi2_quantile(2, 0.9999)).any(axis=0)).tolist())
    assert passing <= picked


@settings(max_examples=100, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_range_bearing_candidates_hold_every_landmark_that_can_pass(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n, m = int(rng.integers(1, 30)), int(rng.integers(1, 5))
    pose = np.array([*rng.normal(0, 1, 2), rng.uniform(-math.pi, math.pi)])
    landmarks = pose[:2] + rng.uniform(-25, 25, (n, 2))
    cov = np.eye(3 + 2 * n) * rng.uniform(0.001, 0.3)
    cov[2, 2] = rng.uniform(1e-5, 1e-2)
    z = np.stack([rng.uniform(1, 30, m), rng.uniform(-math.pi, math.pi, m)], axis=1)
    noise = np.tile(np.diag([rng.uniform(0.1, 0.7) ** 2, rng.uniform(0.01, 0.1) ** 2]), (m, 1, 1))
    sd = np.sqrt(np.full(n, cov[3, 3]))
    picked = set(candidates(RangeBearing(), pose, cov[:3, :3], landmarks, sd, z, noise).tolist())
    d2 = Linearized.build(RangeBearing(), pose, landmarks, cov, z, noise).individual()
    passing = set(np.flatnonzero((d2 <= chi2_quantile(2, 0.9999)).any(axis=0)).tolist())
    assert passing <= picked


def test_the_same_step_gives_the_same_decision() -> None:
    first = associate(random_problem(7)[1])
    assert all(associate(random_problem(7)[1]) == first for _ in range(3))


@given(st.integers(0, 10_000))
@settings(max_examples=40, deadline=None)
def test_the_spatial_index_finds_every_point_a_brute_force_finds(seed: int) -> None:
    """Every j with |x_i - p_j| ≤ r_i + g s_j for some i (brute force over all pairs) is in the index's
    answer, with spreads over several orders of magnitude (several classes) and queries inside and outside."""
    rng = np.random.default_rng(seed)
    n = int(rng.integers(0, 300))
    points = rng.uniform(-100, 100, (n, 2))
    spread = np.exp(rng.uniform(-4, 3, n)) * (rng.uniform(size=n) > 0.05)  # some exactly 0
    index = SpatialIndex(points, spread, float(rng.uniform(0.1, 10)))
    centres = rng.uniform(-130, 130, (int(rng.integers(1, 6)), 2))
    radii = rng.uniform(0, 15, len(centres))
    factor = float(rng.uniform(0, 8))
    found = index.near(centres, radii, factor)
    gap = np.hypot(*(centres[:, None, :] - points[None, :, :]).transpose(2, 0, 1)).reshape(len(centres), n)
    wanted = np.flatnonzero((gap <= radii[:, None] + factor * spread[None, :]).any(axis=0))
    assert set(wanted.tolist()) <= set(found.tolist())
    assert found.tolist() == sorted(set(found.tolist())) and (found < n).all()


@pytest.mark.parametrize("bearing", [False, True], ids=["point", "range-bearing"])
@given(seed=st.integers(0, 10_000))
@settings(max_examples=30, deadline=None)
def test_gated_keeps_exactly_the_landmarks_within_the_bounded_gate_written_out(bearing: bool, seed: int) -> None:
    """``gated`` (its 2x2 solves only for the landmarks its first-coordinate test keeps) against the bound it
    states, written out here for every pair: S'_ij = 2 H_r P_rr H_rᵀ + 2 σ_j² H_j H_jᵀ + R_i from
    finite-difference Jacobians, kept when ν_ijᵀ S'_ij⁻¹ ν_ij ≤ χ²₂(p) (bisection) for some sighting."""
    rng = np.random.default_rng(seed)
    n, m, r = int(rng.integers(1, 40)), int(rng.integers(1, 5)), 3 if bearing else 2
    pose = np.array([*rng.uniform(-5, 5, 2), rng.uniform(-math.pi, math.pi)][:r])
    landmarks = pose[:2] + rng.uniform(-20, 20, (n, 2))
    a = rng.normal(0, 0.3, (r, r))
    pose_cov = a @ a.T + 1e-3 * np.eye(r)
    sd = rng.uniform(0.05, 1.5, n)
    noise = np.array([np.diag([rng.uniform(0.05, 1.0), rng.uniform(1e-3, 0.05) if bearing else rng.uniform(0.05, 1.0)])
                      for _ in range(m)])
    x = np.concatenate([pose, landmarks.ravel()])
    seen = rng.choice(n, m)
    h = h_range_bearing if bearing else h_point
    z = np.array([h(x, int(j)) + rng.normal(0, 0.5, 2) * np.sqrt(np.diag(noise[i])) * 4 for i, j in enumerate(seen)])
    p = float(rng.choice([0.5, 0.99, 0.9999]))
    limit = chi2_quantile(2, p)

    def passes(j: int, gate: float) -> bool:
        """Whether some sighting of the step lies within ``gate`` of landmark j, the bound written out."""
        jac = numeric_jacobian(h, x, j)
        hr, hj = jac[:, :r], jac[:, r + 2 * j:r + 2 * j + 2]
        for i in range(m):
            nu = z[i] - h(x, j)
            if bearing:
                nu[1] = angle(nu[1])
            s = 2 * hr @ pose_cov @ hr.T + 2 * sd[j] ** 2 * hj @ hj.T + noise[i]
            if nu @ np.linalg.solve(s, nu) <= gate:
                return True
        return False

    kept = {j for j in range(n) if passes(j, limit * (1 - 1e-6))}
    model = RangeBearing() if bearing else Linear()
    found = set(gated(model, pose, pose_cov, landmarks, sd, z, noise, p).tolist())
    assert kept <= found
    # the reference with a slightly larger gate: whatever gated keeps is within it
    assert found == {j for j in found if passes(j, limit * (1 + 1e-6))}
