"""The interface every model has: settings and steps parsed once, typed, normalized, round-tripped."""

from __future__ import annotations

from typing import Any, cast

import pytest

from slam_service.engine import Bounds, InvalidInput, create, parse_settings
from slam_service.engine.point.settings import Step as PointStep
from slam_service.engine.validation import MAX_LANDMARK_ID

POINT = parse_settings({"world_size": 100.0, "motion_noise": 2.0, "measurement_noise": 2.0})


def test_ids_become_text_and_numbers_floats() -> None:
    a = POINT.parse_step({"measurements": [[5, 1, 2], ["x", 1.5, -2, 3]], "motion": [3, 4], "motion_noise": 1})
    b = POINT.parse_step({"measurements": [["5", 1.0, 2.0], ["x", 1.5, -2.0, 3.0]], "motion": (3.0, 4.0),
                          "motion_noise": 1.0})
    assert a == b and a.landmarks == {"5", "x"}
    assert all(type(v) is float for m in cast(PointStep, a).measurements for v in (m.dx, m.dy))


def test_a_stored_step_decodes_to_the_very_step() -> None:
    step = POINT.parse_step({"measurements": [[1, 0.1 + 0.2, 1e-300, 2.5]], "motion": [1 / 3, -0.0]})
    assert POINT.decode_step(step.to_json()) == step


def test_settings_round_trip_and_name_the_model() -> None:
    settings = POINT.to_dict()
    assert settings["model"] == "point" and parse_settings(settings) == POINT
    assert parse_settings({k: v for k, v in settings.items() if k != "model"}) == POINT  # files made before models


@pytest.mark.parametrize("raw, words", [
    ({"model": "polar"}, "model must be one of"),
    ({"world_size": 100, "heading": 1}, "heading is not a field of the point model's settings"),
    ({"motion_noise": None}, "motion_noise"),
    ([1, 2], "settings must be an object"),
])
def test_bad_settings_name_the_field(raw: dict[str, Any], words: str) -> None:
    with pytest.raises(InvalidInput, match=words):
        parse_settings(raw)


def test_ids_longer_than_the_limit_are_refused() -> None:
    POINT.parse_step({"measurements": [["x" * MAX_LANDMARK_ID, 1.0, 1.0]], "motion": [0.0, 0.0]})
    for long in ("x" * (MAX_LANDMARK_ID + 1), 10 ** MAX_LANDMARK_ID):
        with pytest.raises(InvalidInput, match=r"measurements\[0\]\[0\]"):
            POINT.parse_step({"measurements": [[long, 1.0, 1.0]], "motion": [0.0, 0.0]})


def test_bounds_are_checked_in_the_one_parse_and_named() -> None:
    bounds = Bounds(10.0, 0.5, 5.0, " (A)", " (B)")
    POINT.parse_step({"measurements": [[1, 10.0, -10.0, 0.5]], "motion": [10.0, 0.0], "motion_noise": 5.0}, bounds)
    for raw, words in [
        ({"measurements": [[1, 10.5, 0.0]], "motion": [0.0, 0.0]},
         "measurements[0][1] (dx) must be at most 10 in magnitude (A)"),
        ({"measurements": [], "motion": [0.0, -11.0]}, "motion[1]"),
        ({"measurements": [[1, 0.0, 0.0, 0.1]], "motion": [0.0, 0.0]},
         "measurements[0][3] (noise) must be between 0.5 and 5 (B)"),
        ({"measurements": [], "motion": [0.0, 0.0], "motion_noise": 6.0}, "motion_noise"),
        ({"measurements": [], "motion": [0.0, 0.0], "heading": 1.0}, "heading is not a field of a step"),
        ({"measurements": []}, "motion is required"),
    ]:
        with pytest.raises(InvalidInput) as error:
            POINT.parse_step(cast(dict[str, Any], raw), bounds)
        assert words in str(error.value)


def test_the_step_answer_and_the_trajectory_agree_to_the_bit() -> None:
    slam = create({"world_size": 100.0})
    for k in range(40):
        pose = slam.step({"measurements": [[k % 7, 3.0 + k % 3, -2.0], [k % 5 + 10, -1.5, 4.0]], "motion": [1.5, -0.5]})
        assert tuple(slam.poses()[-1].tolist()) == pose


@pytest.mark.parametrize("settings", [{"world_size": 100.0}, {"model": "se2"}])
def test_the_landmark_count_and_membership_agree_with_the_ids(settings: dict[str, Any]) -> None:
    slam = create(settings)
    sighting = [4.0, 0.5] if settings.get("model") == "se2" else [3.0, -2.0]
    motion = [1.0, 0.0, 0.1] if settings.get("model") == "se2" else [1.5, -0.5]
    for k in range(12):
        slam.step({"measurements": [[f"t{k % 5}", *sighting], [f"u{k}", *sighting]], "motion": motion})
        ids = list(slam.landmark_ids)
        assert slam.landmark_count == len(ids) == min(k + 1, 5) + k + 1
        assert all(slam.knows(i) for i in ids)
        assert not slam.knows(f"u{k + 1}") and not slam.knows("t5")
