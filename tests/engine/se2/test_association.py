"""Sightings without ids in the SE(2) model: the resolve phase against references built apart from the engine.

The references: the covariance from a dense inverse of JᵀJ of reference.py's own graph (its residuals, central
differences) at the engine's linearization point; range and bearing written again here, differentiated by
central differences; and a brute force over every hypothesis of a step (each sighting paired with any known
landmark or with none, none twice) with the gates written out here: the most pairings, ties by the smallest
joint D², every prefix jointly compatible (JCBB's answer), an unpaired sighting within χ²₂(p_new) of any known
landmark kept aside.
"""

from __future__ import annotations

import copy
import itertools
import json
import math
from collections.abc import Sequence
from typing import Any, cast

import numpy as np
import pytest
from scipy.stats import chi2

from slam_service import snapshots
from slam_service.engine import parse_settings
from slam_service.engine.association import Linearized, RangeBearing, gated
from slam_service.engine.se2 import SE2SLAM
from slam_service.engine.se2.model import SE2Model
from slam_service.engine.se2.variables import LandmarkKey, PoseKey
from slam_service.errors import InvalidInput

from .reference import Graph
from .test_covariance import dense_covariance, estimate, linearization_point

SIGMA = (0.1, 0.02)  # a sighting's σ: range (m), bearing (rad)
SETTINGS = {"model": "se2", "motion_noise": [0.05, 0.05, 0.01], "measurement_noise": list(SIGMA)}
R = np.diag(np.square(SIGMA))


def model_of(settings: dict[str, Any] = SETTINGS) -> SE2Model:
    return cast(SE2Model, parse_settings(settings))


def range_bearing(x: np.ndarray) -> np.ndarray:
    """(‖l - t‖, atan2(l - t) - θ) of x = (t_x, t_y, θ, l_x, l_y)."""
    d = x[3:5] - x[:2]
    return np.array([math.hypot(d[0], d[1]), math.atan2(d[1], d[0]) - x[2]])


def angle(a: float) -> float:
    return math.atan2(math.sin(a), math.cos(a))


def jacobian(x: np.ndarray, h: float = 1e-6) -> np.ndarray:
    cols = []
    for i in range(len(x)):
        e = np.zeros(len(x))
        e[i] = h
        diff = range_bearing(x + e) - range_bearing(x - e)
        diff[1] = angle(diff[1])
        cols.append(diff / (2 * h))
    return np.stack(cols, axis=1)


class Problem:
    """Step k's association problem over every known landmark, from the reference's dense covariance of
    (p_k, l_0 .. l_n-1) at the engine's linearization point and the estimate's means."""

    def __init__(self, settings: dict[str, Any], applied: list[dict[str, Any]], slam: SE2SLAM,
                 z: list[np.ndarray]) -> None:
        graph = Graph(settings, applied)
        self.known = list(graph.ids)
        assert self.known == slam.landmark_ids
        keys = [PoseKey(slam.steps), *(LandmarkKey(i) for i in self.known)]
        self.sigma = dense_covariance(graph, linearization_point(slam), keys)  # type: ignore[arg-type]
        x = estimate(slam)
        self.pose = x[3 * slam.steps:3 * slam.steps + 3]
        self.means = x[3 * (slam.steps + 1):].reshape(-1, 2)
        self.z = z

    def rows(self, i: int, j: int) -> tuple[np.ndarray, np.ndarray]:
        """ν_ij and H_ij over the joint state (p_k, l_0, ...)."""
        x = np.concatenate([self.pose, self.means[j]])
        h = np.zeros((2, len(self.sigma)))
        local = jacobian(x)
        h[:, :3], h[:, 3 + 2 * j:5 + 2 * j] = local[:, :3], local[:, 3:]
        nu = self.z[i] - range_bearing(x)
        return np.array([nu[0], angle(nu[1])]), h

    def joint(self, pairs: Sequence[tuple[int, int]]) -> float:
        """D²_H = νᵀ (H Σ Hᵀ + diag R)⁻¹ ν of the stacked pairs."""
        if not pairs:
            return 0.0
        nus, hs = zip(*(self.rows(i, j) for i, j in pairs), strict=True)
        nu, h = np.concatenate(nus), np.concatenate(hs)
        s = h @ self.sigma @ h.T + np.kron(np.eye(len(pairs)), R)
        return float(nu @ np.linalg.solve(s, nu))

    def brute_force(self, p: float, p_new: float, taken: Sequence[int], confidence: float) -> list[int | str | None]:
        """Per sighting: the landmark (index) it is, None aside, or "new"; never one of ``taken``. A pairing
        of the best that a hypothesis with as many pairings within 2 ln(c / (1 - c)) of its D² pairs
        otherwise is aside."""
        m, n = len(self.z), len(self.known)
        single = np.array([[self.joint([(i, j)]) for j in range(n)] for i in range(m)]).reshape(m, n)
        admissible = []
        for hyp in itertools.product([None, *range(n)], repeat=m):
            pairs = [(i, j) for i, j in enumerate(hyp) if j is not None]
            if len({j for _, j in pairs}) < len(pairs) or any(
                    single[i, j] > chi2.ppf(p, 2) or j in taken for i, j in pairs):
                continue
            if any(self.joint(pairs[:t]) > chi2.ppf(p, 2 * t) for t in range(1, len(pairs) + 1)):
                continue
            admissible.append((-len(pairs), self.joint(pairs), hyp))
        key, distance, best = min(admissible, key=lambda t: t[:2])
        margin = 2 * np.log(confidence / (1 - confidence))
        rivals = [hyp for k, d, hyp in admissible if k == key and d < distance + margin]
        kept = [j if all(r[i] == j for r in rivals) else None for i, j in enumerate(best)]
        near = (single <= chi2.ppf(p_new, 2)).any(axis=1) if n else np.zeros(m, bool)
        return [j if j is not None else (None if near[i] else "new") for i, j in enumerate(kept)]


class Session:
    """An engine fed steps with ids null or not, and the steps as decided (ids in) for the reference."""

    def __init__(self, settings: dict[str, Any] = SETTINGS) -> None:
        self.settings = settings
        self.model = model_of(settings)
        self.slam = self.model.new()
        self.applied: list[dict[str, Any]] = []

    def step(self, raw: dict[str, Any], check: bool = True) -> tuple[str | None, ...]:
        """Apply ``raw``; with ``check``, its decision first compared with the brute force."""
        slam, model = self.slam, self.model
        step = model.parse_step(raw)
        [resolved] = model.resolve(slam, [step])
        assert slam.steps == len(self.applied)  # resolve is read only
        ids = cast(tuple[str | None, ...], resolved.ids or tuple(str(m[0]) for m in raw["measurements"]))
        if check:
            unnamed = [i for i, m in enumerate(raw["measurements"]) if m[0] is None]
            named = {str(m[0]) for m in raw["measurements"] if m[0] is not None}
            expected: list[str | None] = [None if m[0] is None else str(m[0]) for m in raw["measurements"]]
            want: list[int | str | None] = ["new"] * len(unnamed)
            if slam.landmark_ids and unnamed:
                problem = Problem(self.settings, self.applied, slam,
                                  [np.array(raw["measurements"][i][1:3], float) for i in unnamed])
                taken = [j for j, i in enumerate(problem.known) if i in named]
                want = problem.brute_force(0.99, 0.9999, taken, self.model.settings.association_confidence)
            for i, w in zip(unnamed, want, strict=True):
                expected[i] = f"~{slam.steps}.{i}" if w == "new" else None if w is None else slam.landmark_ids[
                    cast(int, w)]
            assert ids == tuple(expected), (slam.steps, ids, expected)
        slam.apply(step)
        assert slam.associations()[-1] == list(ids)
        self.applied.append({**raw, "measurements": [[i, *m[1:]] for i, m in zip(ids, raw["measurements"],
                                                                                   strict=True) if i is not None]})
        return ids


def sighting(pose: np.ndarray, point: np.ndarray, rng: np.random.Generator | None = None,
             scale: float = 1.0) -> list[float]:
    """[range, bearing] of ``point`` from ``pose``, with the sighting's noise times ``scale``."""
    d = point - pose[:2]
    noise = np.zeros(2) if rng is None else rng.normal(0, 1, 2) * np.array(SIGMA) * scale
    return [float(math.hypot(*d) + noise[0]), angle(math.atan2(d[1], d[0]) - pose[2] + noise[1])]


def drive(pose: np.ndarray, motion: Sequence[float]) -> np.ndarray:
    c, s = math.cos(pose[2]), math.sin(pose[2])
    return np.array([pose[0] + c * motion[0] - s * motion[1], pose[1] + s * motion[0] + c * motion[1],
                     angle(pose[2] + motion[2])])


def test_the_joint_block_is_the_dense_inverse_and_the_gates_are_the_chi_square_by_hand() -> None:
    session = Session()
    rng = np.random.default_rng(4)
    truth = rng.uniform(-4, 4, (5, 2))
    pose = np.zeros(3)
    for _ in range(8):
        seen = [j for j in range(5) if rng.random() < 0.7]
        motion = [0.4, 0.0, 0.15]
        session.step({"measurements": [[f"t{j}", *sighting(pose, truth[j], rng)] for j in seen], "motion": motion},
                     check=False)
        pose = drive(pose, motion)
    slam = session.slam
    z = [np.array(sighting(pose, truth[j], rng)) for j in (0, 3)]
    problem = Problem(SETTINGS, session.applied, slam, z)
    joint = slam.joint_covariance(slam.landmark_ids)
    np.testing.assert_allclose(joint, problem.sigma, rtol=1e-7, atol=1e-9 * np.abs(problem.sigma).max())
    means = np.array([slam.landmarks()[i] for i in slam.landmark_ids])
    engine = Linearized.build(RangeBearing(), slam.poses()[-1], means, joint, np.array(z), np.array([R, R]))
    by_hand = np.array([[problem.joint([(i, j)]) for j in range(len(means))] for i in range(2)])
    np.testing.assert_allclose(engine.individual(), by_hand, rtol=1e-5)
    pairs = [(0, slam.landmark_ids.index("t0")), (1, slam.landmark_ids.index("t3"))]
    np.testing.assert_allclose(engine.joint(pairs), problem.joint(pairs), rtol=1e-5)
    assert by_hand[0, pairs[0][1]] < chi2.ppf(0.99, 2) < by_hand[0].max()  # the gate cuts between them
    # the candidates: every landmark within the new-landmark gate by hand, from the means and σ bounds alone
    for p_new in (0.9999, 0.9, 0.5):
        near = set(np.flatnonzero((by_hand <= chi2.ppf(p_new, 2)).any(axis=0)).tolist())
        at = gated(RangeBearing(), slam.poses()[-1], slam.pose_covariance(), means, slam.landmark_sd(),
                   np.array(z), np.array([R, R]), p_new)
        assert near <= set(at.tolist()) and len(at) < len(means), (p_new, near, at)


def test_each_decision_is_the_brute_force_over_every_hypothesis_and_every_landmark() -> None:
    session = Session()
    rng = np.random.default_rng(11)
    truth = rng.uniform(-3, 3, (7, 2))  # dense enough for ambiguous steps: spacing a few σ across
    pose = np.array([0.0, -5.0, 0.0])
    kinds = set()
    for _ in range(40):
        seen = rng.choice(7, 3, replace=False)
        z = [sighting(pose, truth[j], rng) for j in seen]
        if rng.random() < 0.3:
            z[0] = sighting(pose, rng.uniform(-4, 4, 2))  # a spurious sighting
        motion = [float(rng.normal(0, 0.3)), float(rng.normal(0, 0.3)), float(rng.normal(0, 0.2))]
        ids = session.step({"measurements": [[None, *v] for v in z], "motion": motion})
        kinds |= {"aside" if i is None else "new" if i.startswith(f"~{session.slam.steps - 1}.") else "paired"
                  for i in ids}
        pose = drive(pose, motion)
    assert kinds == {"aside", "new", "paired"}  # the run met every kind of decision


def test_two_sightings_of_twin_landmarks_in_one_step_are_both_twins_never_one_twice() -> None:
    # rivals not contesting (c = 0.5): the swap is a rival within the default margin, which keeps both aside
    session = Session({**SETTINGS, "association_confidence": 0.5})
    twins = np.array([[4.0, 1.0], [4.0, 1.0 + 0.25]])  # 2.5 σ of the range apart, across the ray
    rng = np.random.default_rng(5)
    pose = np.zeros(3)
    for _ in range(6):  # both named, until the map knows them well
        session.step({"measurements": [["a", *sighting(pose, twins[0], rng)], ["b", *sighting(pose, twins[1], rng)]],
                      "motion": [0.0, 0.0, 0.0]}, check=False)
    est = session.slam.poses()[-1]
    # each alone would be ambiguous; jointly the pair is the two twins in this order
    z = [sighting(est, twins[1] + [0.0, -0.08]), sighting(est, twins[0] + [0.0, 0.08])]
    assert session.step({"measurements": [[None, *v] for v in z], "motion": [0.0, 0.0, 0.0]}) == ("b", "a")
    z = [sighting(est, twins[0] + [0.0, 0.01]), sighting(est, twins[0] - [0.0, 0.01])]  # one twin seen twice
    ids = session.step({"measurements": [[None, *v] for v in z], "motion": [0.0, 0.0, 0.0]})
    assert ids.count("a") <= 1


def test_a_landmark_re_seen_after_a_loop_is_the_one_first_seen() -> None:
    pose = np.array([10.0, 0.0, math.pi / 2])
    session = Session({**SETTINGS, "motion_noise": [0.02, 0.02, 0.005], "initial_pose": list(pose)})
    rng = np.random.default_rng(2)
    n = 24
    ring = np.stack([np.cos(np.linspace(0, 2 * np.pi, 8, endpoint=False)),
                     np.sin(np.linspace(0, 2 * np.pi, 8, endpoint=False))], axis=1)
    truth = np.concatenate([ring * 13.0, ring * 7.0])  # two rings of trees around the robot's circle
    step = 2 * math.pi / n
    motion = [2 * 10.0 * math.sin(step / 2), 0.0, step]  # a chord of the circle of radius 10, turning by step
    given: dict[int, set[str]] = {}
    for _ in range(n + 6):  # once around, then on past the start
        seen = [j for j in range(len(truth)) if np.linalg.norm(truth[j] - pose[:2]) < 6.0]
        raw = {"measurements": [[None, *sighting(pose, truth[j], rng, 0.3)] for j in seen],
               "motion": [float(v + rng.normal(0, 0.005)) for v in motion]}
        ids = session.step(raw, check=False)  # too many sightings a step for the brute force: against the truth
        for j, i in zip(seen, ids, strict=True):
            if i is not None:
                given.setdefault(j, set()).add(i)
        pose = drive(pose, motion)
    assert all(len(ids) == 1 for ids in given.values()), given  # each tree one landmark: no duplicate
    assert len(session.slam.landmark_ids) == len(given)  # and each landmark one tree
    first = {j for j in range(len(truth)) if np.linalg.norm(truth[j] - [10.0, 0.0]) < 6.0}
    assert {next(iter(given[j])) for j in first} <= {i for i in session.slam.landmark_ids if i.startswith("~0.")}


def test_bearings_either_side_of_pi_are_one_landmark_behind_the_robot() -> None:
    session = Session()
    behind = np.array([-5.0, 0.0])  # straight behind a robot at the origin heading along x
    rng = np.random.default_rng(8)
    bearings = []
    for k in range(10):
        r, b = sighting(np.zeros(3), behind + np.array([0.0, 0.06 * (-1) ** k]), rng, 0.2)  # either side of the ray
        bearings.append(b)
        session.step({"measurements": [[None, r, b]], "motion": [0.0, 0.0, 0.0]})
    assert min(bearings) < -3.0 and max(bearings) > 3.0  # raw bearings 2π apart: a gate without the wrap splits
    assert session.slam.associations() == [["~0.0"]] * 10 and session.slam.landmark_ids == ["~0.0"]


def raws(seed: int = 13, steps: int = 24) -> list[dict[str, Any]]:
    """Steps in a small world, every id null but for a named landmark now and then."""
    rng = np.random.default_rng(seed)
    truth = rng.uniform(-5, 5, (8, 2))
    pose = np.array([0.0, -7.0, 0.0])
    out = []
    for k in range(steps):
        seen = [j for j in range(8) if rng.random() < 0.4]
        measurements: list[list[Any]] = [[None, *sighting(pose, truth[j], rng)] for j in seen]
        if k % 5 == 2:
            measurements.append(["post", *sighting(pose, np.array([0.0, 0.0]), rng)])
        motion = [0.6, 0.0, 0.25]
        out.append({"measurements": measurements, "motion": motion})
        pose = drive(pose, motion)
    return out


def test_replay_a_copy_and_a_rebuilt_engine_give_the_same_ids_and_several_steps_decide_in_turn() -> None:
    model = model_of()
    steps = [model.parse_step(raw) for raw in raws()]
    live = model.new()
    stored = []
    for step in steps[:16]:  # as the service does: resolve, store both texts, apply the decided step
        [resolved] = model.resolve(live, [step])
        stored.append((resolved.sent.to_json(), resolved.to_json()))
        live.apply(resolved.step)
    rebuilt = model.new()
    for sent, decided in stored:  # the replay decides nothing again
        rebuilt.apply(model.decode_resolved(sent, decided).step)
    assert rebuilt.associations() == live.associations()
    assert (rebuilt.poses() == live.poses()).all() and rebuilt.landmarks() == live.landmarks()
    twin = copy.deepcopy(live)
    blob = snapshots.dump(live, None)
    restored = None if blob is None else cast(SE2SLAM, snapshots.load(blob)[0])  # CHOLMOD's factor does not pickle
    at = live.steps
    batch = model.resolve(live, steps[16:])  # several steps at once: each after those before it
    assert live.steps == at and live.associations() == rebuilt.associations()  # read only
    for engine in [live, rebuilt, twin, *([] if restored is None else [restored])]:
        for step in steps[16:]:
            engine.apply(step)
        assert engine.associations() == live.associations()
        assert (engine.poses() == live.poses()).all()
    assert [list(cast(tuple[str | None, ...], r.ids)) for r in batch] == live.associations()[16:]
    given = [i for ids in live.associations()[16:] for i in ids]
    assert any(i is not None and i.startswith("~") and not i.startswith(tuple(f"~{k}." for k in range(16, 24)))
               for i in given)  # the batch re-saw landmarks made before it


def test_named_and_unnamed_sightings_mix_and_a_named_landmark_is_never_paired_again() -> None:
    session = Session()
    pose = np.zeros(3)
    session.step({"measurements": [["a", *sighting(pose, np.array([3.0, 1.0]))]], "motion": [0.0, 0.0, 0.0]})
    z = sighting(pose, np.array([3.0, 1.01]))
    session.step({"measurements": [["a", *sighting(pose, np.array([3.0, 1.0]))], [None, *z]],
                  "motion": [0.0, 0.0, 0.0]})
    session.step({"measurements": [[None, *z], [7, *sighting(pose, np.array([-2.0, 4.0]))]],
                  "motion": [0.0, 0.0, 0.0]})
    session.step({"measurements": [[None, *z], [None, *sighting(pose, np.array([-2.0, 4.02]))]],
                  "motion": [0.0, 0.0, 0.0]})
    # a cannot be seen twice in a step, and its twin sighting is too near to be new: aside
    assert session.slam.associations() == [["a"], ["a", None], ["a", "7"], ["a", "7"]]


@pytest.mark.parametrize("measurements, loop_closures, field", [
    ([["~0.0", 3.0, 0.1]], [], r"measurements\[0\]\[0\] \(landmark id\).*service's own"),
    ([[None, 3.0, 0.1], [True, 3.0, 0.1]], [], r"measurements\[1\]\[0\] \(landmark id\)"),
    ([[1.5, 3.0, 0.1]], [], r"measurements\[0\]\[0\] \(landmark id\)"),
    ([[["x"], 3.0, 0.1]], [], r"measurements\[0\]\[0\] \(landmark id\)"),
    ([[None, None, 0.1]], [], r"measurements\[0\]\[1\] \(range\)"),
    ([[None, 3.0, None]], [], r"measurements\[0\]\[2\] \(bearing\)"),
    ([[None, 3.0, 0.1]], [[None, 0.0, 0.0, 0.0]], r"loop_closures\[0\]\[0\] \(pose\)"),
])
def test_a_bad_step_is_refused_naming_the_field_and_changes_nothing(
    measurements: list[Any], loop_closures: list[Any], field: str
) -> None:
    slam = model_of().new()
    slam.step({"measurements": [[None, 3.0, 0.1]], "motion": [0.5, 0.0, 0.0]})
    before = slam.poses(), slam.landmarks(), slam.associations()
    with pytest.raises(InvalidInput, match=field):
        slam.step({"measurements": measurements, "loop_closures": loop_closures, "motion": [0.5, 0.0, 0.0]})
    assert slam.steps == 1 and (slam.poses() == before[0]).all()
    assert (slam.landmarks(), slam.associations()) == before[1:]


@pytest.mark.parametrize("gates", [
    {"association_probability": 1.0}, {"association_probability": "high"}, {"new_landmark_probability": 0.0},
    {"association_probability": 0.999, "new_landmark_probability": 0.99},
    {"association_confidence": 0.0}, {"association_confidence": None},
])
def test_bad_gates_are_refused_naming_the_field_in_the_point_model_s_words(gates: dict[str, Any]) -> None:
    with pytest.raises(InvalidInput) as se2:
        parse_settings({**SETTINGS, **gates})
    with pytest.raises(InvalidInput) as point:  # its messages are tested in tests/engine/test_association_point.py
        parse_settings({"model": "point", **gates})
    assert str(se2.value) == str(point.value) and str(se2.value).split()[0] in gates


def test_the_settings_change_the_gates_and_come_back() -> None:
    loose = model_of({**SETTINGS, "association_probability": 0.9999999, "new_landmark_probability": 0.9999999})
    tight = model_of({**SETTINGS, "association_probability": 0.5, "new_landmark_probability": 0.5})
    answers = []
    for model in (loose, tight):
        slam = model.new()
        slam.step({"measurements": [[None, 3.0, 0.0]], "motion": [0.0, 0.0, 0.0]})
        slam.step({"measurements": [[None, 3.0 + 4 * SIGMA[0], 0.0]], "motion": [0.0, 0.0, 0.0]})  # 4 σ off
        answers.append(slam.associations()[1])
    assert answers == [["~0.0"], ["~1.0"]]
    assert model_of(json.loads(json.dumps(loose.to_dict()))) == loose
    assert loose.to_dict()["association_probability"] == 0.9999999
    assert model_of().to_dict()["new_landmark_probability"] == 0.9999
    assert model_of().to_dict()["association_confidence"] == 0.9


def largest_sd(slam: SE2SLAM) -> np.ndarray:
    return np.array([math.sqrt(np.linalg.eigvalsh(c)[-1]) for c in slam.landmark_covariances().values()])


def test_the_candidates_sigma_is_exact_until_ids_are_decided_then_a_bound_kept_as_a_rebuilt_engine_keeps_it(
) -> None:
    model = model_of()
    slam = model.new()
    steps = raws(seed=21, steps=14)
    named = [{**r, "measurements": [[f"x{k}.{i}" if m[0] is None else m[0], *m[1:]]
                                    for i, m in enumerate(r["measurements"])]} for k, r in enumerate(steps)]
    for r in named[:8]:
        slam.step(r)
    np.testing.assert_allclose(slam.landmark_sd(), largest_sd(slam), rtol=1e-12)  # nothing decided: exact now
    resolved = []
    for r in steps[8:]:  # ids decided from here on: the σ as it was then, or the first sighting's reach
        [one] = model.resolve(slam, [model.parse_step(r)])
        resolved.append(one)
        slam.apply(one.step)
    kept = slam.landmark_sd()
    assert len(kept) == len(slam.landmark_ids) and (kept >= largest_sd(slam) - 1e-12).all()  # a bound above
    assert (kept > largest_sd(slam) * 1.01).any()  # and not the exact σ: it is not read again
    rebuilt = model.new()
    for r in named[:8]:
        rebuilt.step(r)
    for one in resolved:
        rebuilt.apply(model.decode_resolved(one.sent.to_json(), one.to_json()).step)
    assert (rebuilt.landmark_sd() == kept).all()  # the same bounds, so later decisions are the same
