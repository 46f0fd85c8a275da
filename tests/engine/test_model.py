"""Bad input raises InvalidInput naming the field, and changes nothing."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from slam_service.engine import GraphSLAM, InvalidInput

GOOD_MOTION = (1.0, 2.0)

BAD_STEPS = [
    # (measurements, motion, motion_noise, words the message must contain)
    ([(1, math.nan, 0.0)], GOOD_MOTION, None, "measurements[0][1] (dx)"),
    ([(1, 0.0, math.inf)], GOOD_MOTION, None, "measurements[0][2] (dy)"),
    ([(1, 0.0)], GOOD_MOTION, None, "measurements[0] must have 3 or 4"),
    ([(1, 0.0, 0.0, 1.0, 5.0)], GOOD_MOTION, None, "measurements[0] must have 3 or 4"),
    ([(1, 0.0, 0.0, 0.0)], GOOD_MOTION, None, "measurements[0][3] (noise)"),
    ([(1, 0.0, 0.0, -2.0)], GOOD_MOTION, None, "measurements[0][3] (noise) must be positive"),
    ([(2, 1.0, 1.0), ("", 0.0, 0.0)], GOOD_MOTION, None, "measurements[1][0] (landmark id) must not be empty"),
    ([(1.5, 0.0, 0.0)], GOOD_MOTION, None, "measurements[0][0] (landmark id)"),
    ([(True, 0.0, 0.0)], GOOD_MOTION, None, "measurements[0][0] (landmark id)"),
    ([(1, "3", 0.0)], GOOD_MOTION, None, "measurements[0][1] (dx) must be a number"),
    ("abc", GOOD_MOTION, None, "measurements must be a list"),
    ([5], GOOD_MOTION, None, "measurements[0] must be"),
    ([], (1.0,), None, "motion must have 2 elements"),
    ([], (1.0, math.nan), None, "motion[1] must be finite"),
    ([], None, None, "motion must be a pair"),
    ([], GOOD_MOTION, 0.0, "motion_noise must be positive"),
    ([], GOOD_MOTION, math.nan, "motion_noise must be finite"),
]


def snapshot(slam: GraphSLAM) -> tuple[Any, ...]:
    return slam.steps, slam.landmark_ids, slam.mu().copy(), slam.information()[0].toarray()


@pytest.mark.parametrize("measurements, motion, motion_noise, words", BAD_STEPS)
def test_a_bad_step_is_refused_by_name_and_changes_nothing(
    measurements: Any, motion: Any, motion_noise: Any, words: str
) -> None:
    slam = GraphSLAM(world_size=100.0, motion_noise=2.0, measurement_noise=2.0, active_limit=3)
    slam.step([(1, 3.0, 4.0), (2, -1.0, 5.0)], (2.0, 2.0))
    slam.step([(1, 1.0, 2.0)], (2.0, 2.0))
    before = snapshot(slam)
    with pytest.raises(InvalidInput) as error:
        slam.step(measurements, motion, motion_noise=motion_noise)
    assert isinstance(error.value, ValueError)
    assert words in str(error.value)
    after = snapshot(slam)
    assert before[:2] == after[:2]
    np.testing.assert_array_equal(before[2], after[2])
    np.testing.assert_array_equal(before[3], after[3])
    # and it still takes a good step afterwards
    slam.step([(2, 0.0, 1.0)], GOOD_MOTION)
    assert slam.steps == 3


@pytest.mark.parametrize(
    "settings, words",
    [
        ({"motion_noise": 0.0}, "motion_noise must be positive"),
        ({"measurement_noise": -1.0}, "measurement_noise must be positive"),
        ({"world_size": math.inf}, "world_size must be finite"),
        ({"noise_model": "laplace"}, "noise_model must be one of seed, gaussian"),
        ({"initial_pose": (1.0, 2.0, 3.0)}, "initial_pose must have 2 elements"),
        ({"initial_pose": (1.0, math.nan)}, "initial_pose[1] must be finite"),
    ],
)
def test_bad_settings_are_refused_by_name(settings: dict[str, Any], words: str) -> None:
    with pytest.raises(InvalidInput, match=words.replace("[", r"\[").replace("]", r"\]")):
        GraphSLAM(**settings)


def test_defaults_pin_the_first_pose_at_the_centre_and_weigh_by_one_over_noise() -> None:
    slam = GraphSLAM(world_size=80.0, motion_noise=2.0, measurement_noise=4.0)
    slam.step([("a", 10.0, 0.0)], (5.0, 0.0))
    omega, _xi = slam.information()
    assert omega[0, 0] == pytest.approx(1.0 + 1 / 4.0 + 1 / 2.0)  # prior + sighting + motion
    assert omega[0, 2] == pytest.approx(-1 / 2.0)
    np.testing.assert_allclose(slam.poses()[0], (40.0, 40.0))
    gaussian = GraphSLAM(world_size=80.0, motion_noise=2.0, measurement_noise=4.0, noise_model="gaussian")
    gaussian.step([("a", 10.0, 0.0)], (5.0, 0.0))
    assert gaussian.information()[0][0, 0] == pytest.approx(1.0 + 1 / 16.0 + 1 / 4.0)


def test_string_and_int_ids_are_distinct_landmarks_in_the_engine() -> None:
    slam = GraphSLAM()
    slam.step([(5, 1.0, 1.0), ("5", 2.0, 2.0)], (0.0, 0.0))
    assert slam.landmark_ids == [5, "5"]


def test_a_session_with_no_step_has_its_first_pose_and_nothing_else() -> None:
    slam = GraphSLAM(world_size=10.0)
    np.testing.assert_array_equal(slam.poses(), [[5.0, 5.0]])
    assert slam.landmarks() == {}
    np.testing.assert_array_equal(slam.mu(), [5.0, 5.0])
    omega, xi = slam.information()
    np.testing.assert_array_equal(omega.toarray(), np.eye(2))
    np.testing.assert_array_equal(xi, [5.0, 5.0])
    np.testing.assert_array_equal(slam.pose_covariance(), np.eye(2))
    assert slam.step([], (1.0, 0.0)) == (6.0, 5.0)
