"""Sightings without ids in the point model: the resolve phase against references built apart from the engine.

The references: Σ and μ from a dense inverse of Ω (``information()``), and a brute-force search over every
hypothesis (each sighting paired with any known landmark or with none, none twice) with the gates written out
here: the most pairings, ties by the smallest joint D², every prefix jointly compatible (JCBB's answer).
"""

from __future__ import annotations

import itertools
from collections.abc import Hashable, Sequence
from typing import Any, cast

import numpy as np
import pytest
from scipy.stats import chi2

from slam_service.engine import parse_settings
from slam_service.engine.point import PointModel, PointSLAM
from slam_service.engine.point.graph_slam import GraphSLAM
from slam_service.errors import InvalidInput

SIGMA = 0.3  # a sighting's σ
SETTINGS = {"world_size": 40.0, "motion_noise": 0.2, "measurement_noise": SIGMA, "noise_model": "gaussian",
            "initial_pose": [0.0, 0.0]}


def dense(slam: GraphSLAM | PointSLAM) -> tuple[np.ndarray, np.ndarray]:
    """μ and Σ of the whole problem from a dense inverse of Ω."""
    omega, xi = slam.information()
    sigma = np.linalg.inv(omega.toarray())
    return sigma @ xi, sigma


def blocks(slam: GraphSLAM | PointSLAM, sigma: np.ndarray, ids: Sequence[Hashable]) -> list[int]:
    """Rows of Σ (x of each) of the newest pose, then of ``ids``."""
    n = slam.steps + 1
    order: Sequence[Hashable] = slam.landmark_ids
    return [2 * (n - 1)] + [2 * (n + order.index(i)) for i in ids]


def engine(model: PointModel, sparse_above: int) -> PointSLAM:
    """The model's engine over a small active set, its prior sparse past ``sparse_above`` landmarks."""
    slam, s = model.new(), model.settings
    slam.graph = GraphSLAM(s.world_size, s.motion_noise, s.measurement_noise, initial_pose=s.initial_pose,
                           noise_model=s.noise_model, active_limit=6, sparse_above=sparse_above)
    return slam


def walk(rng: np.random.Generator, truth: np.ndarray, steps: int) -> list[dict[str, Any]]:
    """Steps of a random walk that sights 3 of the landmarks ``truth`` each step, every id null."""
    pose, raws = np.zeros(2), []
    for _ in range(steps):
        seen = rng.choice(len(truth), 3, replace=False)
        motion = rng.normal(0, 0.5, 2)
        raws.append({"measurements": [[None, *map(float, truth[j] - pose + rng.normal(0, SIGMA, 2))] for j in seen],
                     "motion": list(map(float, motion))})
        pose = pose + motion
    return raws


@pytest.mark.parametrize("sparse_above", [10**6, 0], ids=["dense prior", "sparse prior"])
def test_the_joint_covariance_is_the_dense_inverse_block_and_reading_it_changes_nothing(sparse_above: int) -> None:
    rng = np.random.default_rng(3)
    truth = rng.uniform(-20, 20, (12, 2))
    asked = GraphSLAM(40.0, 0.5, 0.4, noise_model="gaussian", active_limit=5, sparse_above=sparse_above)
    quiet = GraphSLAM(40.0, 0.5, 0.4, noise_model="gaussian", active_limit=5, sparse_above=sparse_above)
    pose = np.array([20.0, 20.0])
    for k in range(30):
        seen = rng.choice(12, 3, replace=False)
        sightings = [(int(j), *(truth[j] - pose + rng.normal(0, 0.4, 2))) for j in seen]
        motion = tuple(rng.normal(0, 2.0, 2))
        asked.step(sightings, motion)
        quiet.step(sightings, motion)
        pose = pose + motion
        ids = asked.landmark_ids
        wanted = [ids[i] for i in rng.choice(len(ids), min(4, len(ids)), replace=False)]
        _, sigma = dense(asked)
        rows = [r + a for r in blocks(asked, sigma, wanted) for a in (0, 1)]
        assert np.abs(asked.joint_covariance(wanted) - sigma[np.ix_(rows, rows)]).max() < 1e-10, k
    assert asked.sparse == (sparse_above == 0)
    assert (asked.mu() == quiet.mu()).all()  # read only: the same floats as an engine never asked
    with pytest.raises(KeyError, match="never sighted"):
        asked.joint_covariance([99])


def brute_force(
    mu: np.ndarray, sigma: np.ndarray, rows: list[int], z: list[np.ndarray], variance: list[float], p: float,
    p_new: float, taken: Sequence[int] = (), confidence: float = 0.9
) -> list[int | str | None]:
    """Per sighting: the index (into the landmarks of ``rows[1:]``) it is, None aside, or "new"; never one of
    ``taken`` (named by another sighting of the step), which still counts for the aside rule. A pairing of the
    best that a hypothesis with as many pairings within 2 ln(c / (1 - c)) of its D² pairs otherwise: aside."""
    m, n = len(z), len(rows) - 1
    pose = mu[rows[0]:rows[0] + 2]
    means = [mu[r:r + 2] for r in rows[1:]]

    def joint(pairs: list[tuple[int, int]]) -> float:
        # D² of a hypothesis: ν = z_i - (l_j - p), S = H Σ Hᵀ + R, H written out
        h = np.zeros((2 * len(pairs), len(mu)))
        nu = np.empty(2 * len(pairs))
        for a, (i, j) in enumerate(pairs):
            for axis in (0, 1):
                h[2 * a + axis, rows[0] + axis] = -1.0
                h[2 * a + axis, rows[1 + j] + axis] = 1.0
            nu[2 * a:2 * a + 2] = z[i] - (means[j] - pose)
        s = h @ sigma @ h.T + np.diag(np.repeat([variance[i] for i, _ in pairs], 2))
        return float(nu @ np.linalg.solve(s, nu))

    single = np.array([[joint([(i, j)]) for j in range(n)] for i in range(m)]).reshape(m, n)
    admissible = []
    for hyp in itertools.product([None, *range(n)], repeat=m):
        pairs = [(i, j) for i, j in enumerate(hyp) if j is not None]
        if len({j for _, j in pairs}) < len(pairs) or any(single[i, j] > chi2.ppf(p, 2) or j in taken
                                                          for i, j in pairs):
            continue
        if any(joint(pairs[:t]) > chi2.ppf(p, 2 * t) for t in range(1, len(pairs) + 1)):
            continue
        admissible.append((-len(pairs), joint(pairs), hyp))
    key, distance, best = min(admissible, key=lambda t: t[:2])
    margin = 2 * np.log(confidence / (1 - confidence))
    rivals = [hyp for k, d, hyp in admissible if k == key and d < distance + margin]
    kept = [j if all(r[i] == j for r in rivals) else None for i, j in enumerate(best)]
    near = (single <= chi2.ppf(p_new, 2)).any(axis=1) if n else np.zeros(m, bool)
    return [j if j is not None else (None if near[i] else "new") for i, j in enumerate(kept)]


def check_step(model: PointModel, slam: PointSLAM, raw: dict[str, Any]) -> tuple[str | None, ...]:
    """The model's decision for ``raw`` against the brute force over its unnamed sightings and the landmarks
    it does not name; then ``raw`` applied."""
    step = model.parse_step(raw)
    [resolved] = model.resolve(slam, [step])
    named = {str(m[0]) for m in raw["measurements"] if m[0] is not None}
    unnamed = [i for i, m in enumerate(raw["measurements"]) if m[0] is None]
    known = slam.landmark_ids
    z = [np.array(raw["measurements"][i][1:3]) for i in unnamed]
    if known:
        mu, sigma = dense(slam)
        taken = [j for j, i in enumerate(known) if i in named]
        want = brute_force(mu, sigma, blocks(slam, sigma, known), z, [SIGMA**2] * len(z), 0.99, 0.9999, taken,
                           model.settings.association_confidence)
    else:
        want = ["new"] * len(z)
    expected = [None if m[0] is None else str(m[0]) for m in raw["measurements"]]
    for i, w in zip(unnamed, want, strict=True):
        expected[i] = f"~{slam.steps}.{i}" if w == "new" else None if w is None else known[cast(int, w)]
    assert resolved.ids == tuple(expected), slam.steps
    slam.apply(step)
    assert slam.associations()[-1] == expected
    return tuple(expected)


def test_each_decision_is_the_brute_force_over_every_hypothesis_and_every_landmark() -> None:
    model = cast(PointModel, parse_settings(SETTINGS))
    slam = model.new()
    rng = np.random.default_rng(11)
    truth = rng.uniform(-6, 6, (7, 2))  # dense enough for ambiguous steps: spacing a few σ
    pose = np.zeros(2)
    kinds = set()
    for _ in range(40):
        seen = rng.choice(7, 3, replace=False)
        z = [truth[j] - pose + rng.normal(0, SIGMA, 2) for j in seen]
        if rng.random() < 0.3:
            z[0] = rng.uniform(-8, 8, 2) - pose  # a spurious sighting
        motion = rng.normal(0, 0.5, 2)
        ids = check_step(model, slam, {"measurements": [[None, *map(float, v)] for v in z],
                                       "motion": list(map(float, motion))})
        kinds |= {"aside" if i is None else "new" if i.startswith(f"~{slam.steps - 1}.") else "paired" for i in ids}
        pose = pose + motion
    assert kinds == {"aside", "new", "paired"}  # the run met every kind of decision


def test_two_sightings_of_twin_landmarks_in_one_step_are_both_twins_never_one_twice() -> None:
    # rivals not contesting (c = 0.5): the swap is a rival within the default margin, which keeps both aside
    model = cast(PointModel, parse_settings({**SETTINGS, "association_confidence": 0.5}))
    slam = model.new()
    twins = np.array([[3.0, 1.0], [3.0 + 2.5 * SIGMA, 1.0]])  # 2.5 σ apart
    rng = np.random.default_rng(5)
    for _ in range(6):  # both named, until the map knows them well
        slam.step({"measurements": [["a", *(twins[0] + rng.normal(0, SIGMA, 2))],
                                    ["b", *(twins[1] + rng.normal(0, SIGMA, 2))]], "motion": [0.0, 0.0]})
    pose = np.array(slam.graph.pose())
    # each sighting alone would be ambiguous; jointly, the pair is the two twins in this order
    z = [twins[1] - pose + [-0.25, 0.05], twins[0] - pose + [0.25, -0.05]]
    ids = check_step(model, slam, {"measurements": [[None, *map(float, v)] for v in z], "motion": [0.0, 0.0]})
    assert ids == ("b", "a")
    z = [twins[0] - pose + [0.05, 0.0], twins[0] - pose + [-0.05, 0.02]]  # one twin seen twice: not both "a"
    ids = check_step(model, slam, {"measurements": [[None, *map(float, v)] for v in z], "motion": [0.0, 0.0]})
    assert ids.count("a") <= 1


def test_a_landmark_re_seen_after_a_loop_is_the_one_first_seen() -> None:
    model = cast(PointModel, parse_settings({**SETTINGS, "motion_noise": 0.05}))
    slam = model.new()
    rng = np.random.default_rng(2)
    ring = 10.0 * np.stack([np.cos(np.linspace(0, 2 * np.pi, 16, endpoint=False)),
                            np.sin(np.linspace(0, 2 * np.pi, 16, endpoint=False))], axis=1)
    truth = np.concatenate([ring * 1.3, ring * 0.7])  # two rings of trees around the robot's circle
    given: dict[int, set[str]]
    pose, given = ring[0].copy(), {}
    path = [*ring[1:], *ring[:4]]  # once around, then on past the start
    for target in path:
        seen = [j for j in range(len(truth)) if np.linalg.norm(truth[j] - pose) < 5.0]
        raw = {"measurements": [[None, *map(float, truth[j] - pose + rng.normal(0, SIGMA / 3, 2))] for j in seen],
               "motion": list(map(float, target - pose))}
        slam.step(raw)  # too many sightings a step for the brute force: checked against the truth
        ids = slam.associations()[-1]
        for j, i in zip(seen, ids, strict=True):
            if i is not None:
                given.setdefault(j, set()).add(i)
        pose = target
    assert all(len(ids) == 1 for ids in given.values())  # each tree one landmark: no duplicate after the loop
    assert len(slam.landmark_ids) == len(given)  # and each landmark one tree
    first = [j for j in range(len(truth)) if np.linalg.norm(truth[j] - ring[0]) < 5.0]
    assert {next(iter(given[j])) for j in first} <= {i for i in slam.landmark_ids if i.startswith("~0.")}


def test_several_steps_at_once_are_decided_each_after_the_ones_before() -> None:
    model = cast(PointModel, parse_settings(SETTINGS))
    raws = [{"measurements": [[None, 2.0, 1.0], ["k", -1.0, 0.0]], "motion": [0.5, 0.0]},
            {"measurements": [[None, 1.5, 1.02], [None, 5.0, 5.0]], "motion": [0.5, 0.0]},
            {"measurements": [[None, 1.0, 0.98], ["k", -2.0, 0.0], [None, 4.5, 5.0]], "motion": [0.0, 0.0]}]
    one_by_one = model.new()
    for raw in raws:
        check_step(model, one_by_one, raw)
    slam = model.new()
    resolved = model.resolve(slam, [model.parse_step(raw) for raw in raws])
    assert [list(cast(tuple[str | None, ...], r.ids)) for r in resolved] == one_by_one.associations()
    assert slam.steps == 0  # read only
    assert one_by_one.associations()[1:] == [["~0.0", "~1.1"], ["~0.0", "k", "~1.1"]]


def test_named_and_unnamed_sightings_mix_and_a_named_landmark_is_never_paired_again() -> None:
    model = cast(PointModel, parse_settings(SETTINGS))
    slam = model.new()
    slam.step({"measurements": [["a", 1.0, 1.0]], "motion": [0.0, 0.0]})
    check_step(model, slam, {"measurements": [["a", 1.0, 1.0], [None, 1.01, 1.0]], "motion": [0.0, 0.0]})
    check_step(model, slam, {"measurements": [[None, 1.01, 1.0], ["a", 1.0, 1.0]], "motion": [0.0, 0.0]})
    assert slam.associations() == [["a"], ["a", None], [None, "a"]]  # a cannot be seen twice; too near to be new


@pytest.mark.parametrize("raw, field", [
    ({"measurements": [["~0.0", 1.0, 1.0]], "motion": [0.0, 0.0]}, r"measurements\[0\]\[0\].*service's own"),
    ({"measurements": [[1, 1.0, 1.0], [True, 1.0, 1.0]], "motion": [0.0, 0.0]}, r"measurements\[1\]\[0\]"),
    ({"measurements": [[None, 1.0, "x"]], "motion": [0.0, 0.0]}, r"measurements\[0\]\[2\]"),
])
def test_a_bad_sighting_is_refused_naming_the_field_and_changes_nothing(raw: dict[str, Any], field: str) -> None:
    model = cast(PointModel, parse_settings(SETTINGS))
    slam = model.new()
    slam.step({"measurements": [[None, 1.0, 1.0]], "motion": [0.0, 0.0]})
    before = slam.graph.mu()
    with pytest.raises(InvalidInput, match=field):
        slam.step(raw)
    assert slam.steps == 1 and (slam.graph.mu() == before).all() and slam.associations() == [["~0.0"]]


def test_graph_slam_s_own_steps_still_name_every_landmark() -> None:
    with pytest.raises(InvalidInput, match=r"measurements\[0\]\[0\]"):
        GraphSLAM().step([(None, 1.0, 1.0)], (0.0, 0.0))


@pytest.mark.parametrize("settings, field", [
    ({"association_probability": 1.0}, "association_probability must be between 0 and 1"),
    ({"association_probability": "high"}, "association_probability must be a number"),
    ({"new_landmark_probability": 0.0}, "new_landmark_probability must be between 0 and 1"),
    ({"association_probability": 0.999, "new_landmark_probability": 0.99},
     "new_landmark_probability must be at least association_probability"),
    ({"association_confidence": 1.0}, "association_confidence must be between 0 and 1"),
    ({"association_confidence": [0.9]}, "association_confidence must be a number"),
])
def test_bad_association_settings_are_refused_naming_the_field(settings: dict[str, Any], field: str) -> None:
    with pytest.raises(InvalidInput, match=field):
        parse_settings({**SETTINGS, **settings})


def test_the_settings_change_the_gates() -> None:
    loose = cast(PointModel, parse_settings({**SETTINGS, "association_probability": 0.9999999,
                                            "new_landmark_probability": 0.9999999}))
    tight = cast(PointModel, parse_settings({**SETTINGS, "association_probability": 0.5,
                                            "new_landmark_probability": 0.5}))
    raws = [{"measurements": [[None, 1.0, 1.0]], "motion": [0.0, 0.0]},
            {"measurements": [[None, 1.0 + 4 * SIGMA, 1.0]], "motion": [0.0, 0.0]}]  # 4 σ off, √2-ish σ of S
    answers = []
    for model in (loose, tight):
        slam = model.new()
        for raw in raws:
            slam.step(raw)
        answers.append(slam.associations()[1])
    assert answers == [["~0.0"], ["~1.0"]]
    assert loose.to_dict()["association_probability"] == 0.9999999


def test_over_a_sparse_prior_the_decisions_are_the_dense_ones_without_reading_every_variance(
    monkeypatch: pytest.MonkeyPatch
) -> None:
    """Past SPARSE_ABOVE landmarks the candidates' σ is a bound (the variance as last known): a true bound
    lets through every landmark the exact one does, so the decisions are the same."""
    model = cast(PointModel, parse_settings(SETTINGS))
    dense_slam, sparse_slam = model.new(), engine(model, 0)
    rng = np.random.default_rng(11)
    raws = walk(rng, rng.uniform(-6, 6, (7, 2)), 40)
    for raw in raws:
        dense_slam.step(raw)
    calls = []
    original = type(sparse_slam).landmark_covariances

    def counted(self: PointSLAM) -> dict[str, np.ndarray]:
        calls.append(self.graph.sparse)
        return original(self)

    monkeypatch.setattr(type(sparse_slam), "landmark_covariances", counted)
    for raw in raws:
        sparse_slam.step(raw)
    assert sparse_slam.graph.sparse and sparse_slam.associations() == dense_slam.associations()
    assert True not in calls  # never the whole problem's variances over the sparse prior


@pytest.mark.parametrize("sparse_above", [10**6, 0], ids=["dense prior", "sparse prior"])
def test_the_variance_bounds_lie_above_the_dense_inverse_and_a_decided_candidates_are_exact(sparse_above: int) -> None:
    """The candidate bound's variances (as last known, made exact for the candidates of each decision) never
    fall below a landmark's marginal variance from a dense inverse of Ω, and equal it for the landmarks that
    were candidates of the last decision (read at the estimate before that step)."""
    model = cast(PointModel, parse_settings(SETTINGS))
    slam = engine(model, sparse_above)
    rng = np.random.default_rng(5)
    tightened = 0
    for raw in walk(rng, rng.uniform(-8, 8, (9, 2)), 40):
        ids = slam.landmark_ids
        before = dict(slam.variance_bounds())
        if ids:
            _, sigma = dense(slam)
            exact = {i: sigma[r, r] for i, r in zip(ids, blocks(slam, sigma, ids)[1:], strict=True)}
            assert all(before[i] >= exact[i] - 1e-9 for i in ids)
        slam.step(raw)
        after = slam.variance_bounds()
        for i in ids:
            if after[i] < before[i]:  # tightened by this decision: the exact variance before the step
                assert abs(after[i] - exact[i]) < 1e-9
                tightened += 1
    assert tightened > 10
    assert slam.graph.sparse == (sparse_above == 0)


@pytest.mark.parametrize("sparse_above", [10**6, 0], ids=["dense prior", "sparse prior"])
def test_an_engine_rebuilt_from_the_decided_steps_decides_the_next_ones_alike(sparse_above: int) -> None:
    """Replay decides nothing, so a rebuilt engine's variance bounds are looser (never tightened): it must
    still give the next steps the same ids and the same floats as the engine that decided the first ones."""
    model = cast(PointModel, parse_settings(SETTINGS))
    deciding, rebuilt = engine(model, sparse_above), engine(model, sparse_above)
    rng = np.random.default_rng(8)
    raws = walk(rng, rng.uniform(-8, 8, (10, 2)), 60)
    for raw in raws[:40]:
        [resolved] = model.resolve(deciding, [model.parse_step(raw)])
        deciding.apply(resolved.step)
        rebuilt.apply(resolved.step)  # as a replay applies a stored decision
    assert (rebuilt.variance_bound >= deciding.variance_bound).all()
    assert (rebuilt.variance_bound > deciding.variance_bound).any()  # looser: the case under test
    for raw in raws[40:]:
        deciding.step(raw)
        rebuilt.step(raw)
    assert rebuilt.associations()[40:] == deciding.associations()[40:]
    assert np.array_equal(rebuilt.poses(), deciding.poses())
    assert rebuilt.landmarks() == deciding.landmarks()


@pytest.mark.parametrize("sparse_above", [10**6, 0], ids=["dense prior", "sparse prior"])
def test_the_candidates_found_through_the_index_are_the_full_pass_over_the_dense_inverse_s_means(
    sparse_above: int
) -> None:
    """``PointSLAM.near`` (a spatial index over the prior's means, built once per fold) finds exactly the
    landmarks that the candidate bound |p + z_i - l_j| ≤ k (reach_i + σ_j), written out here, keeps over
    every landmark with its mean from a dense solve of Ω μ = ξ, step after step through folds and loops (the
    means move: a loop pulls the passive ones with the anchors); and it reads fewer than all of them."""
    model = cast(PointModel, parse_settings({**SETTINGS, "world_size": 200.0}))
    slam = engine(model, sparse_above)
    rng = np.random.default_rng(21)
    truth = rng.uniform(-40, 40, (70, 2))
    k = float(np.sqrt(chi2.ppf(model.settings.new_landmark_probability, 2)))
    pose, pruned, compared, tight = np.array([30.0, 0.0]), 0, 0, 0.0
    slam.graph = GraphSLAM(200.0, 0.2, SIGMA, initial_pose=(30.0, 0.0), noise_model="gaussian", active_limit=6,
                           sparse_above=sparse_above)
    for t in range(160):  # two laps of a circle of radius 30, seeing within 12 m
        angle = 2 * np.pi * (t + 1) / 80
        target = 30.0 * np.array([np.cos(angle), np.sin(angle)])
        seen = np.flatnonzero(np.hypot(*(truth - pose).T) <= 12.0)
        z = np.array([truth[j] - pose + rng.normal(0, SIGMA, 2) for j in seen]).reshape(-1, 2)
        if slam.landmark_ids and len(z):
            p, pose_cov = np.array(slam.graph.pose()), slam.graph.pose_covariance()
            noise = np.tile(SIGMA**2 * np.eye(2), (len(z), 1, 1))
            mu, _ = dense(slam)
            n = slam.steps + 1
            means = mu[2 * n:].reshape(-1, 2)
            sd = np.sqrt(slam.variance_bound)
            reach = SIGMA + np.sqrt(pose_cov[0, 0])
            gap = np.hypot(*((p + z)[:, None, :] - means[None, :, :]).transpose(2, 0, 1))
            expected = np.flatnonzero((gap <= k * (reach + sd[None, :]) + 1e-9).any(axis=0))
            found, found_means = slam.near(p, pose_cov, z, noise, model.settings.new_landmark_probability)
            assert found.tolist() == expected.tolist()
            assert np.allclose(found_means, means[found], atol=1e-8)
            compared += 1
            # the bound the index rests on, against the dense means: a passive landmark's mean within
            # √Σ₀_bb · drift of its prior mean
            frontier = slam.frontier
            active, _ = frontier.active_index()
            passive = np.setdiff1d(np.arange(frontier.prior_landmarks()), active)
            if len(passive):
                _, own = frontier.prior.block((passive + 1).tolist(), frontier.anchors)
                moved = np.hypot(*(means[passive] - frontier.prior.mean[passive + 1]).T)
                allowed = np.sqrt(np.diag(own)) * frontier.drift()
                assert (moved <= allowed * (1 + 1e-9) + 1e-9).all()
                tight = max(tight, float((moved / np.maximum(allowed, 1e-12)).max()))
            index = slam._index
            if index is not None and index.size:
                pruned += len(index.near(p + z, k * reach * np.ones(len(z)), k + slam.frontier.drift())) < index.size
        motion = target - pose
        slam.step({"measurements": [[f"t{j}", *map(float, zj)] for j, zj in zip(seen, z, strict=True)],
                   "motion": list(map(float, motion + rng.normal(0, 0.2, 2)))})
        pose = target
    assert compared > 100 and pruned > 50 and tight > 0.05
    assert slam.graph.sparse == (sparse_above == 0)
