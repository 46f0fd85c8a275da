"""Those who follow a session are told, of each step applied, the newest pose, the landmarks it sighted and
its loop closures (pose j to the step's pose k)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from slam_service.engine import parse_settings
from slam_service.sessions import Registry
from slam_service.store import SQLiteStore

SE2 = parse_settings({"model": "se2", "motion_noise": [0.1, 0.1, 0.02], "measurement_noise": [0.5, 0.05]})
STEPS: list[dict[str, Any]] = [{"measurements": [["a", 3.0, 0.5]], "motion": [1.0, 0.0, 1.5707963267948966]},
         {"measurements": [], "motion": [1.0, 0.0, 1.5707963267948966]},
         {"measurements": [["a", 2.5, -0.4]], "loop_closures": [[0, 0.1, 1.9, 3.1]], "motion": [1.0, 0.0, 0.0]}]


def test_a_follower_is_told_each_steps_pose_sightings_and_loop_closures_until_it_stops(tmp_path: Path) -> None:
    live = Registry(SQLiteStore(tmp_path / "slam.db")).create(SE2)
    told: list[dict[str, Any]] = []
    stop = live.follow(told.append)
    answers = [live.step(seq, SE2.parse_step(raw), landmarks="sighted") for seq, raw in enumerate(STEPS[:2])]
    stop()
    live.step(2, SE2.parse_step(STEPS[2]))
    assert [t["steps"] for t in told] == [1, 2]  # nothing after it stopped
    assert [t["pose"] for t in told] == [list(a.pose) for a in answers]
    assert told[0]["landmarks"] == answers[0].landmarks and told[1]["landmarks"] == {}
    assert [t["loop_closures"] for t in told] == [[], []]

    again: list[dict[str, Any]] = []
    live.follow(again.append)
    live.step(3, SE2.parse_step(STEPS[2]))  # step 3, taken at pose 3, closes a loop to pose 0
    assert again[0]["steps"] == 4 and again[0]["loop_closures"] == [[0, 3]] and set(again[0]["landmarks"]) == {"a"}
