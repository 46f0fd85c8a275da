"""Each model's resolve phase and what the service reads of a model through the interface."""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import pytest

from slam_service.engine import parse_settings
from slam_service.engine.interface import Resolved
from slam_service.errors import UnsupportedByModel

POINT = parse_settings({"world_size": 100.0, "motion_noise": 2.0, "measurement_noise": 2.0})
SE2 = parse_settings({"model": "se2"})
POINT_RAW = {"measurements": [[1, 2.0, 3.0], ["b", -1.0, 0.5, 2.0]], "motion": [1.0, 0.0]}
SE2_RAW = {"measurements": [[1, 2.0, 0.3], ["b", 4.0, -0.2, 0.1, 0.01]], "motion": [1.0, 0.0, 0.1],
           "loop_closures": [[0, 0.5, 0.0, 0.1]]}
MODELS = [(POINT, POINT_RAW), (SE2, SE2_RAW)]


@pytest.mark.parametrize("model, raw", MODELS, ids=["point", "se2"])
def test_a_step_whose_sightings_name_their_landmarks_resolves_to_itself_with_nothing_to_store(
    model: Any, raw: dict[str, Any]
) -> None:
    slam = model.new()
    step = model.parse_step(raw)
    [resolved] = model.resolve(slam, [step])
    assert resolved == Resolved(step, step, None) and resolved.to_json() is None
    assert resolved.landmarks == {"1", "b"} and slam.steps == 0  # read-only on the engine
    assert model.decode_resolved(step.to_json(), None) == resolved


@pytest.mark.parametrize("model, raw", MODELS, ids=["point", "se2"])
def test_stored_decisions_rename_the_sightings_and_leave_out_those_kept_aside(model: Any, raw: dict[str, Any]) -> None:
    step = model.parse_step(raw)
    decided = model.decode_resolved(step.to_json(), '{"ids":["x7",null]}')
    renamed = {**raw, "measurements": [["x7", *raw["measurements"][0][1:]]]}  # by hand: the first, renamed
    want = model.parse_step(renamed)
    # a step keeps which sightings were kept aside, for its associations; an SE(2) step also that its ids
    # were decided (its landmarks' σ bounds are kept from then on)
    want = want._replace(aside=(1,)) if model is POINT else replace(want, aside=(1,), decided=True)
    assert decided.sent == step and decided.step == want and decided.ids == ("x7", None)
    assert decided.landmarks == {"x7"} and decided.to_json() == '{"ids":["x7",null]}'
    with pytest.raises(ValueError, match="zip"):  # one decision a sighting, or the stored text is not this step's
        model.decode_resolved(step.to_json(), '{"ids":["x7"]}')


def test_a_step_names_the_earlier_poses_its_loop_closures_reach() -> None:
    assert SE2.loop_closures(SE2.parse_step(SE2_RAW)) == (0,)
    assert SE2.loop_closures(SE2.parse_step({"motion": [1.0, 0.0, 0.0]})) == ()
    assert POINT.loop_closures(POINT.parse_step(POINT_RAW)) == ()


def test_the_point_model_is_linear_and_the_se2_model_says_it_is_not() -> None:
    slam = POINT.new()
    slam.step(POINT_RAW)
    omega, xi = POINT.linear(slam).information()
    assert omega.shape == (8, 8) and xi.shape == (8,)  # x and y of poses 0 and 1, then of two landmarks
    assert POINT.linear(slam) is slam
    with pytest.raises(UnsupportedByModel, match="no linear Ω and ξ") as refused:
        SE2.linear(SE2.new())
    assert refused.value.fields() == {"model": "se2"}
