"""PointSLAM's step as the service drives it: the memory bound asked before a batch, and the landmarks a step
made, against what the test itself counts."""

from __future__ import annotations

from typing import Any

from clients.robot import make_data
from slam_service.engine.point.model import PointModel


def steps_with_repeats(seed: int) -> list[dict[str, Any]]:
    """A world's steps as the service takes them; every fourth step sights its first landmark twice."""
    world = make_data(500, 60, 200.0, 40.0, 2.0, 2.0, 15.0, seed=seed)
    steps = []
    for k, (measurements, motion) in enumerate(world.data):
        sightings = [list(m) for m in measurements]
        if sightings and k % 4 == 0:
            sightings.append([sightings[0][0], sightings[0][1] + 0.5, sightings[0][2]])
        steps.append({"measurements": sightings, "motion": list(motion)})
    return steps


def test_the_bound_asked_before_one_step_or_a_batch_holds_after_it() -> None:
    model = PointModel.parse({"world_size": 200.0})
    slam = model.new()
    raw = steps_with_repeats(seed=3)
    k, repeated, single = 0, 0, 0
    while k < len(raw):
        batch = [model.parse_step(r) for r in raw[k : k + 1 + k % 3]]  # one, two or three steps at once
        repeated += any(len(s.landmarks) < len(s.measurements) for s in batch)
        single += len(batch) == 1 and all(len(s.landmarks) == len(s.measurements) for s in batch)
        bound = slam.nbytes(batch)
        for step in batch:
            slam.apply(step)
        assert slam.nbytes() <= bound, f"steps {k}..{k + len(batch) - 1}"
        k += len(batch)
    assert repeated > 10 and single > 10  # both kinds of batch were asked


def test_the_landmarks_a_step_made_are_the_ids_first_seen_in_it() -> None:
    model = PointModel.parse({"world_size": 200.0})
    slam = model.new()
    seen: list[str] = []
    for raw in steps_with_repeats(seed=5)[:200]:
        before = slam.landmark_count
        slam.step(raw)
        made = [str(m[0]) for m in raw["measurements"] if str(m[0]) not in seen]
        made = list(dict.fromkeys(made))
        seen += made
        assert slam.graph.landmark_ids_since(before) == made
    assert slam.landmark_ids == seen
