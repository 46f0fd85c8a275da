"""Normalizing a step: one spelling per step, validated before it is stored."""

from __future__ import annotations

import pytest

from slam_service.engine import InvalidInput, Settings
from slam_service.steps import MAX_LANDMARK_ID, StepBody

SETTINGS = Settings(100.0, 2.0, 2.0)


def test_ids_become_strings_and_numbers_floats():
    a = StepBody.parse(SETTINGS, [[5, 1, 2], ["x", 1.5, -2, 3]], [3, 4], 1)
    b = StepBody.parse(SETTINGS, [["5", 1.0, 2.0], ["x", 1.5, -2.0, 3.0]], (3.0, 4.0), 1.0)
    assert a == b
    assert a.measurements == (("5", 1.0, 2.0), ("x", 1.5, -2.0, 3.0)) and a.motion_noise == 1.0
    assert all(type(v) is float for m in a.measurements for v in m[1:])


def test_json_round_trip_is_exact():
    body = StepBody.parse(SETTINGS, [[1, 0.1 + 0.2, 1e-300]], [1 / 3, -0.0])
    assert StepBody.from_json(body.to_json()) == body


def test_ids_longer_than_the_limit_are_refused():
    StepBody.parse(SETTINGS, [["x" * MAX_LANDMARK_ID, 1.0, 1.0]], [0.0, 0.0])
    with pytest.raises(InvalidInput, match=r"measurements\[0\]\[0\]"):
        StepBody.parse(SETTINGS, [["x" * (MAX_LANDMARK_ID + 1), 1.0, 1.0]], [0.0, 0.0])
