"""The resolve phase: what a model decides before the commit is applied, answered, limited, stored beside
what the client sent, and never decided again by a replay or a catch-up.

No model decides anything yet (data association will), so a test double decides here: each sighting of
landmark i is landmark "d<i>", and a sighting of "aside" is kept aside. The reference is an engine fed,
by hand, the steps as the decisions make them.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from slam_service.engine import SLAM, parse_settings
from slam_service.engine.interface import Resolved
from slam_service.engine.point.model import PointModel
from slam_service.errors import QuotaExceeded, SeqConflict
from slam_service.limits import Limits
from slam_service.sessions import Registry
from slam_service.store import SQLiteStore, StoredStep

SETTINGS = {"world_size": 100.0, "motion_noise": 2.0, "measurement_noise": 2.0}
MODEL = parse_settings(SETTINGS)
RAW = [{"measurements": [[i % 3, 10.0 - i, 5.0 + i], ["aside", 1.0, 1.0], [7, -3.0, 2.0 * i]], "motion": [1.5, -0.5]}
       for i in range(6)]


def decided_raw(raw: dict[str, Any]) -> dict[str, Any]:
    """The step as the test double's decisions make it, written out by hand."""
    return {**raw, "measurements": [[f"d{m[0]}", *m[1:]] for m in raw["measurements"] if m[0] != "aside"]}


def decisions(raw: dict[str, Any]) -> str:
    return json.dumps({"ids": [None if m[0] == "aside" else f"d{m[0]}" for m in raw["measurements"]]},
                      separators=(",", ":"))


@pytest.fixture
def resolves(monkeypatch: pytest.MonkeyPatch) -> list[int]:
    """PointModel.resolve replaced by one that decides; the list it returns counts the steps it was asked."""
    asked: list[int] = []

    def resolve(self: object, slam: Any, steps: Any) -> list[Resolved[Any]]:
        asked.append(len(steps))
        out: list[Resolved[Any]] = []
        for step in steps:
            ids = tuple(None if m.landmark == "aside" else f"d{m.landmark}" for m in step.measurements)
            kept = tuple(m._replace(landmark=i) for m, i in zip(step.measurements, ids, strict=True) if i)
            out.append(Resolved(step, step._replace(measurements=kept), ids))
        return out

    monkeypatch.setattr(PointModel, "resolve", resolve)
    return asked


def reference(raws: list[dict[str, Any]]) -> SLAM:
    slam = MODEL.new()
    for raw in raws:
        slam.step(decided_raw(raw))
    return slam


def test_what_resolve_decides_is_applied_answered_and_stored_beside_what_was_sent(
    tmp_path: Path, resolves: list[int]
) -> None:
    store = SQLiteStore(tmp_path / "slam.db")
    live = Registry(store).create(MODEL)
    answers = [live.step(seq, MODEL.parse_step(raw), landmarks="sighted") for seq, raw in enumerate(RAW)]
    assert resolves == [1] * len(RAW)
    want = reference(RAW)
    assert (live.estimate().poses == want.poses()).all() and live.estimate().landmarks == want.landmarks()
    assert answers[1].landmarks is not None
    assert set(answers[1].landmarks) == {"d1", "d7"}  # the sighted landmarks are those decided
    assert store.load_steps(live.id) == [StoredStep(MODEL.parse_step(raw).to_json(), decisions(raw)) for raw in RAW]


def test_a_retry_is_what_the_client_sent_and_is_answered_as_decided_without_deciding_again(
    tmp_path: Path, resolves: list[int]
) -> None:
    live = Registry(SQLiteStore(tmp_path / "slam.db")).create(MODEL)
    answers = [live.step(seq, MODEL.parse_step(raw), include_poses=True, landmarks="sighted")
               for seq, raw in enumerate(RAW)]
    asked = len(resolves)
    for seq in (2, len(RAW) - 1):  # an older step (answered by a replay) and the newest
        retry = live.step(seq, MODEL.parse_step(RAW[seq]), include_poses=True, landmarks="sighted")
        assert retry.pose == answers[seq].pose and retry.landmarks == answers[seq].landmarks
        assert retry.poses is not None and (retry.poses == answers[seq].poses).all()
    with pytest.raises(SeqConflict, match="taken by a different step"):  # the step as decided is not what was sent
        live.step(1, MODEL.parse_step(decided_raw(RAW[1])))
    assert len(resolves) == asked


def test_a_reopened_store_replays_the_decisions_and_decides_nothing(tmp_path: Path, resolves: list[int]) -> None:
    path = tmp_path / "slam.db"
    live = Registry(SQLiteStore(path)).create(MODEL)
    live.append([MODEL.parse_step(raw) for raw in RAW])  # one run: resolve asked once for all of it
    assert resolves == [len(RAW)]
    again = Registry(SQLiteStore(path)).get(live.id)
    want = reference(RAW)
    assert (again.estimate().poses == want.poses()).all() and again.estimate().landmarks == want.landmarks()
    assert resolves == [len(RAW)]


class SharedSQLiteStore(SQLiteStore):
    """A SQLite store that, like PostgreSQL, does not keep the database to itself: engines catch up."""

    exclusive = False


def test_an_engine_catches_up_with_another_writers_decisions(tmp_path: Path, resolves: list[int]) -> None:
    path = tmp_path / "slam.db"
    writer = Registry(SharedSQLiteStore(path)).create(MODEL)
    reader = Registry(SharedSQLiteStore(path)).get(writer.id)
    writer.step(0, MODEL.parse_step(RAW[0]))
    assert reader.counts().steps == 1  # loaded now, with step 0
    for seq, raw in enumerate(RAW[1:], 1):
        writer.step(seq, MODEL.parse_step(raw))
    asked = len(resolves)
    want = reference(RAW)
    assert (reader.estimate().poses == want.poses()).all() and reader.estimate().landmarks == want.landmarks()
    assert len(resolves) == asked  # caught up from what was stored, not decided again


def test_the_limits_count_the_landmarks_as_decided(tmp_path: Path, resolves: list[int]) -> None:
    raw = RAW[0]  # sights 0, "aside" and 7: two landmarks once "aside" is kept aside
    live = Registry(SQLiteStore(tmp_path / "slam.db"), Limits(max_landmarks=2)).create(MODEL)
    live.step(0, MODEL.parse_step(raw))
    assert live.counts().landmarks == 2


def test_without_decisions_the_same_step_is_over_the_landmark_quota(tmp_path: Path) -> None:
    live = Registry(SQLiteStore(tmp_path / "slam.db"), Limits(max_landmarks=2)).create(MODEL)
    with pytest.raises(QuotaExceeded, match="3 landmarks"):
        live.step(0, MODEL.parse_step(RAW[0]))


def test_a_follower_is_told_the_landmarks_as_decided(tmp_path: Path, resolves: list[int]) -> None:
    live = Registry(SQLiteStore(tmp_path / "slam.db")).create(MODEL)
    told: list[dict[str, Any]] = []
    live.follow(told.append)
    live.step(0, MODEL.parse_step(RAW[0]))
    assert sorted(told[0]["landmarks"]) == ["d0", "d7"] and told[0]["loop_closures"] == []
