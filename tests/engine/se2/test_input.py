"""Settings and steps: canonical forms, defaults, and bad input named by field with nothing changed."""

import math
from typing import Any

import numpy as np
import pytest

from slam_service.engine.se2 import SE2SLAM, SE2Settings, SE2Step
from slam_service.errors import InvalidInput

GOOD = {"model": "se2", "motion_noise": [0.1, 0.1, 0.02], "measurement_noise": [0.5, 0.05]}


def test_settings_round_trip_and_defaults() -> None:
    s = SE2Settings.parse(GOOD)
    d = s.to_dict()
    assert d["model"] == "se2" and d["initial_pose"] == [0.0, 0.0, 0.0] and d["prior_noise"] == [1e-3] * 3
    assert d["loop_closure_noise"] == [0.1, 0.1, 0.02] and d["robust"] is None
    assert SE2Settings.parse(d) == s
    robust = SE2Settings.parse({**GOOD, "robust": {"kernel": "cauchy", "scale": 2}, "world_size": 50,
                                "initial_pose": [1, 2, 7.0]})
    assert SE2Settings.parse(robust.to_dict()) == robust
    assert robust.initial_pose[2] == pytest.approx(7.0 - 2 * math.pi)


def test_step_round_trip_wraps_angles_and_normalizes_ids() -> None:
    s = SE2Settings.parse(GOOD)
    step = s.parse_step({"measurements": [[7, 12.1, 0.42], ["7", 3, 4.0, 0.2, 0.01]],
                         "loop_closures": [[0, 1, 2, -4.0, 1, 1, 1]], "motion": [1.0, 0.0, 2 * math.pi + 0.05],
                         "motion_noise": [1, 1, 1]})
    assert isinstance(step, SE2Step)
    assert [m.landmark for m in step.measurements] == ["7", "7"]
    assert step.measurements[1].bearing == pytest.approx(4.0 - 2 * math.pi)
    assert step.motion[2] == pytest.approx(0.05)
    assert s.parse_step(step.to_dict()) == step
    assert s.parse_step({"motion": [1, 0, 0]}) == s.parse_step({"measurements": [], "loop_closures": [],
                                                                 "motion": [1, 0, 0]})


@pytest.mark.parametrize("raw,words", [
    ({"motion_noise": [0.1, 0.1]}, "motion_noise must have 3 elements"),
    ({"motion_noise": [0.1, 0.1, 0.0]}, "motion_noise[2] (σθ) must be positive"),
    ({"measurement_noise": [float("nan"), 0.1]}, "measurement_noise[0] (σrange) must be finite"),
    ({"loop_closure_noise": [1, 1, float("inf")]}, "loop_closure_noise[2] (σθ) must be finite"),
    ({"prior_noise": "x"}, "prior_noise must be a list"),
    ({"initial_pose": [0, 0, None]}, "initial_pose[2] (θ) must be a number"),
    ({"robust": {"kernel": "tukey", "scale": 1}}, "robust.kernel must be one of"),
    ({"robust": {"kernel": "huber", "scale": -1}}, "robust.scale must be positive"),
    ({"robust": {"kernel": "huber"}}, "robust.scale is required"),
    ({"robust": {"kernel": "huber", "scale": 1, "x": 2}}, "x is not a field of robust"),
    ({"robust": {"kernel": "tls", "probability": 1.0}}, "robust.probability must be between 0 and 1"),
    ({"robust": {"kernel": "tls", "probability": 0}}, "robust.probability must be between 0 and 1"),
    ({"robust": {"kernel": "tls", "probability": "high"}}, "robust.probability must be a number"),
    ({"robust": {"kernel": "tls", "probability": float("nan")}}, "robust.probability must be finite"),
    ({"robust": {"kernel": "tls", "scale": 1}}, "scale is not a field of robust (with kernel 'tls')"),
    ({"world_size": 0}, "world_size must be positive"),
    ({"model": "point"}, "model must be 'se2'"),
    ({"speed": 3}, "speed is not a field of the se2 model's settings"),
])
def test_bad_settings_name_the_field(raw: dict[str, Any], words: str) -> None:
    with pytest.raises(InvalidInput) as e:
        SE2Settings.parse(raw)
    assert words in str(e.value)


@pytest.mark.parametrize("raw,words", [
    ({}, "motion is required"),
    ({"motion": [1, 0]}, "motion must have 3 elements"),
    ({"motion": [1, 0, "a"]}, "motion[2] (dθ) must be a number"),
    ({"motion": [1, 0, 0], "motion_noise": [1, 1, -1]}, "motion_noise[2] (σθ) must be positive"),
    ({"motion": [1, 0, 0], "measurements": {}}, "measurements must be a list"),
    ({"motion": [1, 0, 0], "measurements": [[1, 2]]}, "measurements[0] must be [id, range, bearing]"),
    ({"motion": [1, 0, 0], "measurements": [[1, 2, 0], [1, -1.0, 0]]}, "measurements[1][1] (range) must be positive"),
    ({"motion": [1, 0, 0], "measurements": [[True, 2, 0]]}, "measurements[0][0] (landmark id) must be an int"),
    ({"motion": [1, 0, 0], "measurements": [["", 2, 0]]}, "measurements[0][0] (landmark id) must not be empty"),
    ({"motion": [1, 0, 0], "measurements": [["x" * 129, 2, 0]]}, "at most 128 characters"),
    ({"motion": [1, 0, 0], "measurements": [[1, 2, float("inf")]]}, "measurements[0][2] (bearing) must be finite"),
    ({"motion": [1, 0, 0], "measurements": [[1, 2, 0, 0.1, 0]]}, "measurements[0][4] (σbearing) must be positive"),
    ({"motion": [1, 0, 0], "loop_closures": [[0, 1, 2]]}, "loop_closures[0] must be [j, dx, dy, dθ]"),
    ({"motion": [1, 0, 0], "loop_closures": [[-1, 1, 2, 0]]}, "loop_closures[0][0] (pose) must be at least 0"),
    ({"motion": [1, 0, 0], "loop_closures": [[0.5, 1, 2, 0]]}, "loop_closures[0][0] (pose) must be an integer"),
    ({"motion": [1, 0, 0], "loop_closures": [[0, 1, None, 0]]}, "loop_closures[0][2] (dy) must be a number"),
    ({"motion": [1, 0, 0], "loop_closures": [[0, 1, 2, 0, 1, 0, 1]]}, "loop_closures[0][5] (σy) must be positive"),
    ({"motion": [1, 0, 0], "seq": 3}, "seq is not a field of a step"),
])
def test_bad_steps_name_the_field_and_change_nothing(raw: dict[str, Any], words: str) -> None:
    slam = SE2SLAM(SE2Settings.parse(GOOD))
    slam.step({"measurements": [[1, 3.0, 0.2]], "motion": [1, 0, 0.1]})
    before = (slam.poses(), slam.landmarks(), slam.error(), slam.steps)
    with pytest.raises(InvalidInput) as e:
        slam.step(raw)
    assert words in str(e.value)
    after = (slam.poses(), slam.landmarks(), slam.error(), slam.steps)
    assert before[0].tobytes() == after[0].tobytes() and before[1:] == after[1:]


def test_a_loop_closure_to_the_present_or_future_is_refused_before_anything_changes() -> None:
    slam = SE2SLAM(SE2Settings.parse(GOOD))
    for _ in range(3):
        slam.step({"motion": [1, 0, 0]})
    before = slam.poses()
    words = r"loop_closures\[1\]\[0\] \(pose\) must name an earlier pose \(0\.\.2\), got 3"
    with pytest.raises(InvalidInput, match=words):
        slam.step({"measurements": [["new", 1.0, 0.0]], "loop_closures": [[0, 3, 0, 0], [3, 0, 0, 0]],
                   "motion": [1, 0, 0]})
    assert slam.steps == 3 and slam.landmark_ids == [] and slam.loop_closures() == []
    np.testing.assert_array_equal(slam.poses(), before)
    slam.step({"loop_closures": [[0, 3, 0, 0]], "motion": [1, 0, 0]})
    assert slam.loop_closures() == [(0, 3)]
