"""The simulator against ../shared/SEED-NOTES.md (the notebook's robot)."""

from __future__ import annotations

import math
import random

import pytest

from clients.robot import Robot, make_data


class FixedRandom(random.Random):
    """random() always returns ``value``, so rand() is always 2*value - 1."""

    def __init__(self, value: float) -> None:
        super().__init__()
        self.value = value

    def random(self) -> float:
        return self.value


def robot(noise_draw: float = 0.5, **kwargs) -> Robot:
    """A robot at (50, 50) whose every rand() is 2*noise_draw - 1 (0 by default)."""
    return Robot(rng=FixedRandom(noise_draw), **kwargs)


def test_rand_is_uniform_in_minus_one_to_one_half_open():
    assert robot(0.0).rand() == -1.0
    assert robot(0.5).rand() == 0.0
    assert robot(math.nextafter(1.0, 0.0)).rand() < 1.0


def test_measurement_is_landmark_minus_robot():
    r = robot(measurement_range=50.0)
    r.landmarks = [[70, 20], [45, 58]]
    assert r.sense() == [[0, 20.0, -30.0], [1, -5.0, 8.0]]


def test_noise_is_added_to_the_measurement():
    r = robot(0.75, measurement_range=50.0, measurement_noise=2.0)  # rand() = 0.5 -> +1.0
    r.landmarks = [[60, 40]]
    assert r.sense() == [[0, 11.0, -9.0]]


def test_window_is_square_not_round():
    r = robot(measurement_range=10.0)
    r.landmarks = [[59, 59], [50, 61], [61, 50]]  # the corner is 12.7 away, yet inside
    assert [m[0] for m in r.sense()] == [0]


def test_window_is_tested_after_the_noise():
    # rand() = +0.5, noise 2 -> +1 on both axes
    r = robot(0.75, measurement_range=10.0, measurement_noise=2.0)
    r.landmarks = [[59.5, 50], [40.5, 50]]  # true dx 9.5 -> 10.5 (out); -9.5 -> -8.5 (in)
    assert [m[0] for m in r.sense()] == [1]


def test_move_adds_noise_and_returns_true_inside():
    r = robot(1.0 - 0.25, motion_noise=2.0)  # rand() = +0.5 -> +1
    assert r.move(10.0, -20.0) is True
    assert (r.x, r.y) == (61.0, 31.0)


@pytest.mark.parametrize("dx, dy", [(50.5, 0.0), (-50.5, 0.0), (0.0, 51.0), (0.0, -60.0)])
def test_move_out_of_the_world_is_refused_and_the_robot_stays(dx, dy):
    r = robot()
    assert r.move(dx, dy) is False
    assert (r.x, r.y) == (50.0, 50.0)


def test_move_onto_the_wall_is_allowed():
    r = robot()
    assert r.move(50.0, -50.0) is True
    assert (r.x, r.y) == (100.0, 0.0)


def test_landmarks_are_integers_inside_the_world():
    r = Robot(world_size=30.0, rng=random.Random(1))
    r.make_landmarks(50)
    assert len(r.landmarks) == 50
    assert all(isinstance(c, int) and 0 <= c <= 30 for lm in r.landmarks for c in lm)


@pytest.mark.parametrize("N", [2, 20, 101])
def test_n_poses_take_n_minus_one_steps(N):
    world = make_data(N, 3, seed=N)
    assert len(world.data) == N - 1
    assert len(world.poses) == N
    assert world.poses[0] == (50.0, 50.0)


@pytest.mark.parametrize("seed", range(5))
def test_data_agrees_with_the_ground_truth(seed):
    noise, rng = 2.0, 50.0
    world = make_data(60, 6, 100.0, rng, noise, noise, 20.0, seed=seed)
    seen = set()
    for (measurements, (dx, dy)), (x, y), (nx, ny) in zip(world.data, world.poses, world.poses[1:]):
        assert math.isclose(math.hypot(dx, dy), 20.0)  # the commanded move, without noise
        assert abs(nx - x - dx) <= noise and abs(ny - y - dy) <= noise
        assert 0.0 <= nx <= 100.0 and 0.0 <= ny <= 100.0
        for i, mx, my in measurements:
            lx, ly = world.landmarks[i]
            assert abs(mx - (lx - x)) <= noise and abs(my - (ly - y)) <= noise
            assert abs(mx) < rng and abs(my) < rng
            seen.add(i)
    assert seen == set(range(6))


def test_reproducible_with_a_seed():
    a, b, c = make_data(seed=7), make_data(seed=7), make_data(seed=8)
    assert a == b
    assert a.data != c.data


def test_impossible_worlds_are_refused_not_looped_on():
    with pytest.raises(ValueError, match="every landmark"):
        make_data(1, 3, seed=0, max_tries=5)  # no step, so no landmark is ever seen
    with pytest.raises(ValueError, match="distance"):
        make_data(20, 3, world_size=10.0, distance=7.5)
