"""The live sessions over a real SQLite file: commit, then apply, and rebuild by replay."""

from __future__ import annotations

from pathlib import Path
from typing import Any, cast

import numpy as np
import pytest

from clients.robot import make_data
from slam_service.engine import parse_settings
from slam_service.engine.point import PointSLAM
from slam_service.errors import QuotaExceeded, SeqConflict, SessionNotFound
from slam_service.limits import Limits
from slam_service.sessions import Registry
from slam_service.store import Snapshot, SQLiteStore, StoredStep, StoreError

SETTINGS = parse_settings({"world_size": 100.0, "motion_noise": 2.0, "measurement_noise": 2.0})


def bodies(n: int, seed: int = 4) -> list[Any]:
    data = make_data(N=n + 1, num_landmarks=5, seed=seed).data
    return [SETTINGS.parse_step({"measurements": measurements, "motion": motion}) for measurements, motion in data]


class FailingStore(SQLiteStore):
    """A real SQLite store whose next append fails, as a full disk would."""

    fail_next = False

    def append_steps(self, session_id: str, first_seq: int, steps: Any, idempotency_key: str | None = None) -> Any:
        if self.fail_next:
            self.fail_next = False
            raise StoreError("disk full")
        return super().append_steps(session_id, first_seq, steps, idempotency_key)


class CountingStore(SQLiteStore):
    """A real SQLite store that counts the reads of a session's steps (each replay reads them), and where from."""

    def __init__(self, path: Path) -> None:
        super().__init__(path)
        self.loaded: list[int] = []

    @property
    def loads(self) -> int:
        return len(self.loaded)

    def load_steps(self, session_id: str, start: int=0, stop: int | None = None) -> list[StoredStep]:
        self.loaded.append(start)
        return super().load_steps(session_id, start, stop)


def test_a_failed_commit_applies_nothing(tmp_path: Path) -> None:
    store = FailingStore(tmp_path / "slam.db")
    live = Registry(store).create(SETTINGS)
    steps = bodies(3)
    live.step(0, steps[0])
    before = live.estimate()
    store.fail_next = True
    with pytest.raises(StoreError):
        live.step(1, steps[1])
    after = live.estimate()
    assert after.steps == 1 and (after.poses == before.poses).all() and after.landmarks == before.landmarks
    assert live.step(1, steps[1]).seq == 1  # the same seq goes through once the store works


def test_a_failure_after_the_commit_rebuilds_the_session_from_the_store(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    steps = bodies(4)
    reference = Registry(SQLiteStore(tmp_path / "reference.db")).create(SETTINGS)
    expected = [reference.step(seq, body) for seq, body in enumerate(steps)]

    live = Registry(SQLiteStore(tmp_path / "slam.db")).create(SETTINGS)
    live.step(0, steps[0])
    live.step(1, steps[1])
    apply = PointSLAM.apply

    def fail_once(self: object, step: dict[str, Any]) -> None:
        monkeypatch.setattr(PointSLAM, "apply", apply)
        raise MemoryError

    monkeypatch.setattr(PointSLAM, "apply", fail_once)
    with pytest.raises(MemoryError):
        live.step(2, steps[2])  # committed, then the engine failed
    assert live.counts().steps == 3  # the engine was rebuilt from the store, step 2 included
    assert live.step(2, steps[2]) == expected[2]  # so the client's retry is answered
    assert live.step(3, steps[3]) == expected[3]


def test_a_reopened_store_replays_to_the_same_floats_on_first_use(tmp_path: Path) -> None:
    path = tmp_path / "slam.db"
    first = Registry(SQLiteStore(path))
    live = first.create(SETTINGS)
    answers = [live.step(seq, body, include_poses=True) for seq, body in enumerate(bodies(30))]

    reopened = CountingStore(path)
    again = Registry(reopened).get(live.id)
    assert reopened.loads == 0  # nothing replayed until it is used
    estimate, expected = again.estimate(), live.estimate()
    assert reopened.loads == 1
    assert (estimate.poses == expected.poses).all() and estimate.landmarks == expected.landmarks
    for seq in (0, 17, 29):  # retries of old and newest steps, answered by replay
        retry = again.step(seq, bodies(30)[seq], include_poses=True)
        assert retry.pose == answers[seq].pose and retry.landmarks == answers[seq].landmarks
        assert np.all(retry.poses == answers[seq].poses)


def test_seq_rules(tmp_path: Path) -> None:
    live = Registry(SQLiteStore(tmp_path / "slam.db")).create(SETTINGS)
    one, two = bodies(2)
    live.step(None, one)
    with pytest.raises(SeqConflict) as ahead:
        live.step(2, two)
    with pytest.raises(SeqConflict) as taken:
        live.step(0, two)
    assert ahead.value.expected_seq == taken.value.expected_seq == 1
    assert live.step(None, two).seq == 1


def test_a_deleted_session_is_gone_for_everyone(tmp_path: Path) -> None:
    registry = Registry(SQLiteStore(tmp_path / "slam.db"))
    live = registry.create(SETTINGS)
    registry.delete(live.id)
    with pytest.raises(SessionNotFound):
        live.step(0, bodies(1)[0])  # a request that held the session before the delete
    with pytest.raises(SessionNotFound):
        registry.get(live.id)


def test_a_session_rebuilt_from_a_snapshot_answers_bit_for_bit_as_one_that_never_stopped(tmp_path: Path) -> None:
    settings, steps = SETTINGS, bodies(45)
    never = Registry(SQLiteStore(tmp_path / "never.db"), snapshot_every=10_000).create(settings)
    expected = [never.step(seq, step, include_poses=True) for seq, step in enumerate(steps)]

    path = tmp_path / "slam.db"
    live = Registry(SQLiteStore(path), snapshot_every=10).create(settings)
    for seq, step in enumerate(steps[:33]):
        live.step(seq, step)
    reopened = CountingStore(path)
    assert cast(Snapshot, reopened.latest_snapshot(live.id)).seq == 30  # the last multiple of 10 crossed
    again = Registry(reopened, snapshot_every=10).get(live.id)
    answers = [again.step(32, steps[32], include_poses=True)]  # the newest step's retry, from the snapshot and tail
    answers += [again.step(seq, step, include_poses=True) for seq, step in enumerate(steps[33:], 33)]
    for got, want in zip(answers, expected[32:], strict=True):
        assert got.pose == want.pose and got.landmarks == want.landmarks and np.all(got.poses == want.poses)
    assert reopened.loaded == [30]  # one load: the tail after the snapshot, never the whole log


def test_engines_past_the_memory_budget_are_dropped_least_recent_first_and_rebuilt_alike(tmp_path: Path) -> None:
    steps = bodies(20)
    reference = Registry(SQLiteStore(tmp_path / "reference.db")).create(SETTINGS)
    expected = [reference.step(seq, step) for seq, step in enumerate(steps)]
    one = Registry(SQLiteStore(tmp_path / "one.db")).create(SETTINGS)
    for seq, step in enumerate(steps[:10]):
        one.step(seq, step)
    registry = Registry(SQLiteStore(tmp_path / "slam.db"), engine_memory=2 * one.held + one.held // 2)  # room for two
    sessions = [registry.create(SETTINGS) for _ in range(3)]
    for live in sessions:
        for seq, step in enumerate(steps[:10]):
            live.step(seq, step)
    assert [live.loaded for live in sessions] == [False, True, True]  # the least recently used went
    assert registry.resident == 2 and registry.resident_bytes == sessions[1].held + sessions[2].held
    for seq, step in enumerate(steps[10:], 10):  # rebuilt from the store, it answers as if it never stopped
        assert sessions[0].step(seq, step) == expected[seq]
    assert [live.loaded for live in sessions] == [True, False, True]


def test_a_step_that_would_take_a_session_past_its_memory_quota_is_refused_and_changes_nothing(tmp_path: Path) -> None:
    live = Registry(SQLiteStore(tmp_path / "slam.db"), Limits(max_session_bytes=10**9)).create(SETTINGS)
    steps = bodies(6)
    for seq, step in enumerate(steps[:5]):
        live.step(seq, step)
    tight = Registry(SQLiteStore(tmp_path / "slam.db"), Limits(max_session_bytes=live.held)).get(live.id)
    with pytest.raises(QuotaExceeded) as refused:
        tight.step(5, steps[5])
    assert refused.value.variable == "SLAM_MAX_SESSION_BYTES" and tight.counts().steps == 5
