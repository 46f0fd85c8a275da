"""The simulator against docs/notebook.md (the notebook's robot)."""

from __future__ import annotations

import math
import random
from typing import Any

import numpy as np
import pytest

from clients.robot import Robot, make_data, make_se2_data

from .se2_reference import relative


class FixedRandom(random.Random):
    """random() always returns ``value``, so rand() is always 2*value - 1."""

    def __init__(self, value: float) -> None:
        super().__init__()
        self.value = value

    def random(self) -> float:
        return self.value


def robot(noise_draw: float = 0.5, **kwargs: Any) -> Robot:
    """A robot at (50, 50) whose every rand() is 2*noise_draw - 1 (0 by default)."""
    return Robot(rng=FixedRandom(noise_draw), **kwargs)


def test_rand_is_uniform_in_minus_one_to_one_half_open() -> None:
    assert robot(0.0).rand() == -1.0
    assert robot(0.5).rand() == 0.0
    assert robot(math.nextafter(1.0, 0.0)).rand() < 1.0


def test_measurement_is_landmark_minus_robot() -> None:
    r = robot(measurement_range=50.0)
    r.landmarks = [[70, 20], [45, 58]]
    assert r.sense() == [[0, 20.0, -30.0], [1, -5.0, 8.0]]


def test_noise_is_added_to_the_measurement() -> None:
    r = robot(0.75, measurement_range=50.0, measurement_noise=2.0)  # rand() = 0.5 -> +1.0
    r.landmarks = [[60, 40]]
    assert r.sense() == [[0, 11.0, -9.0]]


def test_window_is_square_not_round() -> None:
    r = robot(measurement_range=10.0)
    r.landmarks = [[59, 59], [50, 61], [61, 50]]  # the corner is 12.7 away, yet inside
    assert [m[0] for m in r.sense()] == [0]


def test_window_is_tested_after_the_noise() -> None:
    # rand() = +0.5, noise 2 -> +1 on both axes
    r = robot(0.75, measurement_range=10.0, measurement_noise=2.0)
    r.landmarks = [[59.5, 50], [40.5, 50]]  # type: ignore[list-item]  # true dx 9.5 -> 10.5 (out); -9.5 -> -8.5 (in)
    assert [m[0] for m in r.sense()] == [1]


def test_move_adds_noise_and_returns_true_inside() -> None:
    r = robot(1.0 - 0.25, motion_noise=2.0)  # rand() = +0.5 -> +1
    assert r.move(10.0, -20.0) is True
    assert (r.x, r.y) == (61.0, 31.0)


@pytest.mark.parametrize("dx, dy", [(50.5, 0.0), (-50.5, 0.0), (0.0, 51.0), (0.0, -60.0)])
def test_move_out_of_the_world_is_refused_and_the_robot_stays(dx: float, dy: float) -> None:
    r = robot()
    assert r.move(dx, dy) is False
    assert (r.x, r.y) == (50.0, 50.0)


def test_move_onto_the_wall_is_allowed() -> None:
    r = robot()
    assert r.move(50.0, -50.0) is True
    assert (r.x, r.y) == (100.0, 0.0)


def test_landmarks_are_integers_inside_the_world() -> None:
    r = Robot(world_size=30.0, rng=random.Random(1))
    r.make_landmarks(50)
    assert len(r.landmarks) == 50
    assert all(isinstance(c, int) and 0 <= c <= 30 for lm in r.landmarks for c in lm)


@pytest.mark.parametrize("N", [2, 20, 101])
def test_n_poses_take_n_minus_one_steps(N: int) -> None:
    world = make_data(N, 3, seed=N)
    assert len(world.data) == N - 1
    assert len(world.poses) == N
    assert world.poses[0] == (50.0, 50.0)


@pytest.mark.parametrize("seed", range(5))
def test_data_agrees_with_the_ground_truth(seed: int) -> None:
    noise, rng = 2.0, 50.0
    world = make_data(60, 6, 100.0, rng, noise, noise, 20.0, seed=seed)
    seen = set()
    for (measurements, (dx, dy)), (x, y), (nx, ny) in zip(world.data, world.poses, world.poses[1:], strict=False):
        assert math.isclose(math.hypot(dx, dy), 20.0)  # the commanded move, without noise
        assert abs(nx - x - dx) <= noise and abs(ny - y - dy) <= noise
        assert 0.0 <= nx <= 100.0 and 0.0 <= ny <= 100.0
        for i, mx, my in measurements:
            lx, ly = world.landmarks[i]
            assert abs(mx - (lx - x)) <= noise and abs(my - (ly - y)) <= noise
            assert abs(mx) < rng and abs(my) < rng
            seen.add(i)
    assert seen == set(range(6))


def test_reproducible_with_a_seed() -> None:
    a, b, c = make_data(seed=7), make_data(seed=7), make_data(seed=8)
    assert a == b
    assert a.data != c.data


def test_impossible_worlds_are_refused_not_looped_on() -> None:
    with pytest.raises(ValueError, match="every landmark"):
        make_data(1, 3, seed=0, max_tries=5)  # no step, so no landmark is ever seen
    with pytest.raises(ValueError, match="distance"):
        make_data(20, 3, world_size=10.0, distance=7.5)


# --- the SE(2) robot ---------------------------------------------------------------

def angle_difference(a: float, b: float) -> float:
    return math.atan2(math.sin(a - b), math.cos(a - b))


def residuals(pairs: Any) -> np.ndarray:
    """Rows of measured - true, the angle (last column) wrapped."""
    rows = np.array([np.subtract(m, t) for m, t in pairs])
    rows[:, -1] = [angle_difference(m[-1], t[-1]) for m, t in pairs]
    return rows


def test_se2_run_is_a_pure_function_of_its_arguments() -> None:
    a, b = make_se2_data(300, seed=4), make_se2_data(300, seed=4)
    assert a == b
    assert make_se2_data(300, seed=5).steps != a.steps
    assert len(a.steps) == 300 and len(a.poses) == 301


@pytest.mark.parametrize("seed", range(10))
def test_se2_robot_stays_in_the_world_and_turns_no_sharper_than_told(seed: int) -> None:
    world = make_se2_data(1500, 0, 60.0, speed=1.5, max_turn=0.25, seed=seed)
    assert all(0.0 <= x <= 60.0 and 0.0 <= y <= 60.0 for x, y, _ in world.poses)
    for a, b in zip(world.poses, world.poses[1:], strict=False):
        assert abs(angle_difference(b[2], a[2])) <= 0.25 + 1e-12
        assert math.dist(a[:2], b[:2]) <= 1.5 + 1e-12  # an arc's chord is no longer than the arc


def test_se2_world_too_small_to_turn_in_is_refused() -> None:
    with pytest.raises(ValueError, match="wider"):
        make_se2_data(10, 0, 10.0, speed=2.0, max_turn=0.3)


def test_se2_odometry_is_the_true_relative_pose_plus_noise_of_the_told_sigmas() -> None:
    sigmas = (0.05, 0.03, 0.01)
    world = make_se2_data(6000, 0, motion_noise=sigmas, seed=1)
    pairs = zip(world.steps, world.poses, world.poses[1:], strict=False)
    errors = residuals([(s["motion"], relative(a, b)) for s, a, b in pairs])
    np.testing.assert_allclose(errors.mean(axis=0), 0.0, atol=3 * max(sigmas) / math.sqrt(6000) * 1.5)
    np.testing.assert_allclose(errors.std(axis=0), sigmas, rtol=0.05)
    assert world.settings["motion_noise"] == list(sigmas) and world.settings["model"] == "se2"
    assert world.settings["initial_pose"] == list(world.poses[0])


def test_se2_sightings_are_range_and_counter_clockwise_bearing_within_range_and_field_of_view() -> None:
    noise = (0.2, 0.02)
    world = make_se2_data(3000, 40, sensor_range=15.0, field_of_view=math.radians(120),
                          measurement_noise=noise, seed=2)
    pairs, seen = [], 0
    for step, (x, y, heading) in zip(world.steps, world.poses, strict=False):
        visible = set()
        for ident, (lx, ly) in world.landmarks.items():
            distance = math.hypot(lx - x, ly - y)
            bearing = angle_difference(math.atan2(ly - y, lx - x), heading)  # counter-clockwise from the heading
            if distance <= 15.0 and abs(bearing) <= math.radians(60):
                visible.add(ident)
                truth = (distance, bearing)
                pairs += [(m[1:], truth) for m in step["measurements"] if m[0] == ident]
        assert {m[0] for m in step["measurements"]} == visible
        assert all(-math.pi < m[2] <= math.pi and m[1] > 0 for m in step["measurements"])
        seen += len(visible)
    assert seen > 1000
    errors = residuals(pairs)
    np.testing.assert_allclose(errors.std(axis=0), noise, rtol=0.06)
    np.testing.assert_allclose(errors.mean(axis=0), 0.0, atol=0.02)


def test_se2_loop_closures_are_to_the_nearest_earlier_pose_not_one_of_the_last_few() -> None:
    noise = (0.1, 0.08, 0.01)
    world = make_se2_data(1200, 0, loop_closure_noise=noise, loop_closure_radius=2.5, loop_closure_skip=15, seed=3)
    pairs = []
    for k, step in enumerate(world.steps):
        near = [(math.dist(world.poses[j][:2], world.poses[k][:2]), j) for j in range(k - 15 + 1)]
        near = [(d, j) for d, j in near if d <= 2.5]
        assert [lc[0] for lc in step["loop_closures"]] == ([min(near)[1]] if near else [])
        pairs += [(lc[1:], relative(world.poses[lc[0]], world.poses[k])) for lc in step["loop_closures"]]
    assert len(pairs) > 300
    np.testing.assert_allclose(residuals(pairs).std(axis=0), noise, rtol=0.12)
    assert world.false_loop_closures == []


def test_se2_false_loop_closures_are_the_asked_share_near_identity_and_leave_the_rest_alone() -> None:
    honest = make_se2_data(1500, 20, seed=6)
    world = make_se2_data(1500, 20, false_loop_closures=0.2, seed=6)
    assert world.poses == honest.poses
    true_pairs = {(lc[0], k) for k, s in enumerate(honest.steps) for lc in s["loop_closures"]}
    false = world.false_loop_closures
    assert len(false) == round(0.2 * len(true_pairs)) > 100  # added: a share of the true ones
    assert len(set(false)) == len(false) and not set(false) & true_pairs
    made = []
    for k, (ours, theirs) in enumerate(zip(world.steps, honest.steps, strict=True)):
        assert ours["motion"] == theirs["motion"] and ours["measurements"] == theirs["measurements"]
        assert ours["loop_closures"][: len(theirs["loop_closures"])] == theirs["loop_closures"]
        made += [(lc[0], k, lc[1:]) for lc in ours["loop_closures"][len(theirs["loop_closures"]):]]
    assert sorted((j, k) for j, k, _ in made) == false
    assert all(0 <= j <= k - 2 for j, k in false)  # older, not adjacent
    measured = np.array([m for *_, m in made])
    np.testing.assert_allclose(measured.mean(axis=0), 0.0, atol=0.05)  # near identity ...
    np.testing.assert_allclose(measured.std(axis=0), [0.3, 0.3, math.radians(10)], rtol=0.15)  # ... as vertigo's
    wrong_by = [math.dist(m[:2], relative(world.poses[j], world.poses[k])[:2]) for j, k, m in made]
    assert np.median(wrong_by) > 10.0  # metres off the truth: a loop closure that is not
    with pytest.raises(ValueError, match="share"):
        make_se2_data(10, false_loop_closures=-0.1)
    with pytest.raises(ValueError, match="room"):
        make_se2_data(3, loop_closure_skip=1, loop_closure_radius=100.0, false_loop_closures=5.0)
    with pytest.raises(ValueError, match="loop_closure_skip >= 1"):
        make_se2_data(10, loop_closure_skip=0)

def vector_relative(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Rows a_i^-1 b_i, written out: R(θa)ᵀ (tb - ta), θb - θa (wrapped)."""
    c, s = np.cos(a[:, 2]), np.sin(a[:, 2])
    dx, dy = b[:, 0] - a[:, 0], b[:, 1] - a[:, 1]
    return np.stack([c * dx + s * dy, -s * dx + c * dy, b[:, 2] - a[:, 2]], axis=1)


def wrapped_last(r: np.ndarray) -> np.ndarray:
    r = r.copy()
    r[:, -1] = np.arctan2(np.sin(r[:, -1]), np.cos(r[:, -1]))
    return r


def test_se2_data_fits_its_own_noise_model_under_an_independent_least_squares() -> None:
    """A batch solve written here (scipy's least_squares over every pose and landmark, with
    the true sigmas): at the optimum, chi2 per degree of freedom is about 1, and the
    trajectory is better than dead reckoning. Wrong frames or signs would not fit."""
    from scipy.optimize import least_squares

    world = make_se2_data(70, 20, 40.0, loop_closure_radius=4.0, seed=2)
    s = world.settings
    n = len(world.poses)
    ids = sorted({m[0] for st in world.steps for m in st["measurements"]})  # the landmarks seen
    m_sig, z_sig, l_sig, p_sig = (np.array(s[k]) for k in
                                  ("motion_noise", "measurement_noise", "loop_closure_noise", "prior_noise"))
    motion = np.array([st["motion"] for st in world.steps])
    closures = np.array([[j, k, *z] for k, st in enumerate(world.steps) for j, *z in st["loop_closures"]])
    sightings = np.array([[k, ids.index(i), r, b] for k, st in enumerate(world.steps)
                          for i, r, b in st["measurements"]])
    assert len(closures) > 5 and len(sightings) > 200
    cj, ck = closures[:, 0].astype(int), closures[:, 1].astype(int)
    sk, sl = sightings[:, 0].astype(int), sightings[:, 1].astype(int)

    def f(v: Any) -> np.ndarray:
        poses, marks = v[: 3 * n].reshape(n, 3), v[3 * n:].reshape(-1, 2)
        prior = wrapped_last((poses[0] - s["initial_pose"])[None]) / p_sig
        odometry = wrapped_last(vector_relative(poses[:-1], poses[1:]) - motion) / m_sig
        loops = wrapped_last(vector_relative(poses[cj], poses[ck]) - closures[:, 2:]) / l_sig
        d = marks[sl] - poses[sk, :2]
        seen = np.stack([np.hypot(d[:, 0], d[:, 1]) - sightings[:, 2],
                         np.arctan2(d[:, 1], d[:, 0]) - poses[sk, 2] - sightings[:, 3]], axis=1)
        return np.concatenate([prior.ravel(), odometry.ravel(), loops.ravel(), (wrapped_last(seen) / z_sig).ravel()])

    dead = [tuple(s["initial_pose"])]
    for dx, dy, dt in motion:  # dead reckoning, the start of the solve
        x, y, t = dead[-1]
        dead.append((x + math.cos(t) * dx - math.sin(t) * dy, y + math.sin(t) * dx + math.cos(t) * dy, t + dt))
    start = np.concatenate([np.ravel(dead), np.ravel([world.landmarks[i] for i in ids])])
    start[3 * n:] += 0.5  # landmarks start off their truth
    fit = least_squares(f, start, method="lm", xtol=1e-12, ftol=1e-12)
    dof = fit.fun.size - start.size
    assert 0.7 < 2 * fit.cost / dof < 1.3
    poses = fit.x[: 3 * n].reshape(n, 3)
    ate = math.sqrt(np.mean([math.dist(p[:2], t[:2]) ** 2 for p, t in zip(poses, world.poses, strict=False)]))
    dead_ate = math.sqrt(np.mean([math.dist(p[:2], t[:2]) ** 2 for p, t in zip(dead, world.poses, strict=False)]))
    assert ate < 0.75 * dead_ate
