"""Sightings without ids through a session: the decisions are final and durable.

A reopened store, a snapshot and another replica all give the ids first decided, from what was stored, and a
retry of a step without ids is recognised. The reference for the ids: an engine fed the steps directly (the
engine's own decisions, checked against a brute force in tests/engine/test_association_point.py); for the
estimate, an engine fed the steps with the decided ids written in by hand.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, cast

import numpy as np
import pytest

from slam_service.engine import SLAM, parse_settings
from slam_service.engine.point import PointSLAM
from slam_service.errors import InvalidInput, SeqConflict
from slam_service.sessions import Registry
from slam_service.store import SQLiteStore

SETTINGS = {"world_size": 40.0, "motion_noise": 0.2, "measurement_noise": 0.3, "noise_model": "gaussian",
            "initial_pose": [0.0, 0.0]}
MODEL = parse_settings(SETTINGS)


def raws(n: int = 24) -> list[dict[str, Any]]:
    rng = np.random.default_rng(7)
    truth = rng.uniform(-5, 5, (6, 2))
    out: list[dict[str, Any]]
    pose, out = np.zeros(2), []
    for _ in range(n):
        seen = rng.choice(6, 3, replace=False)
        measurements: list[list[str | float | None]] = [
            [None, *map(float, truth[j] - pose + rng.normal(0, 0.3, 2))] for j in seen
        ]
        measurements[0][0] = f"t{seen[0]}" if rng.random() < 0.2 else None  # now and then a named one
        if len(out) % 4 == 3:  # a sighting off a landmark by about 3.5 σ: kept aside, or new
            measurements.append([None, *map(float, truth[seen[1]] - pose + (1.1, 0.0))])
        motion = rng.normal(0, 0.4, 2)
        out.append({"measurements": measurements, "motion": list(map(float, motion))})
        pose = pose + motion
    return out


RAWS = raws()


def direct() -> list[list[str | None]]:
    slam = cast(PointSLAM, MODEL.new())
    for raw in RAWS:
        slam.step(raw)
    return slam.associations()


def client_id(i: str) -> str:
    return "made-up " + i[1:] if i.startswith("~") else i  # a client may not name a landmark ~k.i


def by_hand(associations: list[list[str | None]]) -> SLAM:
    """An engine fed the steps with the ids written in (as a client may name them), those kept aside left out."""
    slam = MODEL.new()
    for raw, ids in zip(RAWS, associations, strict=True):
        kept = [[client_id(i), *m[1:]] for m, i in zip(raw["measurements"], ids, strict=True) if i is not None]
        slam.step({**raw, "measurements": kept})
    return slam


def test_a_session_answers_the_ids_it_decided_and_the_estimate_is_the_steps_with_them(tmp_path: Path) -> None:
    live = Registry(SQLiteStore(tmp_path / "slam.db")).create(MODEL)
    answers = [live.step(seq, MODEL.parse_step(raw), landmarks="sighted") for seq, raw in enumerate(RAWS)]
    want = direct()
    assert [list(a.associations or ()) for a in answers] == want
    assert any(None in ids for ids in want) and any(i.startswith("~") for ids in want for i in ids if i)
    hand = by_hand(want)
    landmarks = {client_id(i): xy for i, xy in (live.estimate().landmarks or {}).items()}
    assert (live.estimate().poses == hand.poses()).all() and landmarks == hand.landmarks()
    assert set(answers[-1].landmarks or {}) == {i for i in want[-1] if i is not None}


def test_a_step_with_every_id_named_answers_no_associations(tmp_path: Path) -> None:
    live = Registry(SQLiteStore(tmp_path / "slam.db")).create(MODEL)
    answer = live.step(0, MODEL.parse_step({"measurements": [["a", 1.0, 1.0]], "motion": [0.0, 0.0]}))
    assert answer.associations is None


@pytest.mark.parametrize("snapshot_every", [1000, 5], ids=["replayed from the log", "from a snapshot"])
def test_a_reopened_store_gives_the_same_ids_and_floats(tmp_path: Path, snapshot_every: int) -> None:
    path = tmp_path / "slam.db"
    live = Registry(SQLiteStore(path), snapshot_every=snapshot_every).create(MODEL)
    for seq, raw in enumerate(RAWS):
        live.step(seq, MODEL.parse_step(raw))
    first = live.estimate()
    again = Registry(SQLiteStore(path), snapshot_every=snapshot_every).get(live.id)
    est = again.estimate()
    assert (est.poses == first.poses).all() and est.landmarks == first.landmarks
    _, steps = again.history()
    assert [s.associations() for s in steps] == direct()


class SharedSQLiteStore(SQLiteStore):
    """A SQLite store that, like PostgreSQL, does not keep the database to itself: engines catch up."""

    exclusive = False


def test_another_replica_catches_up_with_the_same_ids(tmp_path: Path) -> None:
    path = tmp_path / "slam.db"
    writer = Registry(SharedSQLiteStore(path)).create(MODEL)
    reader = Registry(SharedSQLiteStore(path)).get(writer.id)
    writer.step(0, MODEL.parse_step(RAWS[0]))
    assert reader.counts().steps == 1
    for seq, raw in enumerate(RAWS[1:], 1):
        writer.step(seq, MODEL.parse_step(raw))
    assert reader.estimate().landmarks == writer.estimate().landmarks
    _, steps = reader.history()
    assert [s.associations() for s in steps] == direct()
    # the reader appends next: it decides from the engine it caught up, as the writer would have
    nxt = {"measurements": [[None, 0.5, 0.5]], "motion": [0.0, 0.0]}
    mirror = cast(PointSLAM, MODEL.new())
    for raw in RAWS:
        mirror.step(raw)
    mirror.step(nxt)
    assert list(reader.step(len(RAWS), MODEL.parse_step(nxt)).associations or ()) == mirror.associations()[-1]


def test_a_retry_of_a_step_without_ids_is_recognised_and_answered_as_decided(tmp_path: Path) -> None:
    live = Registry(SQLiteStore(tmp_path / "slam.db")).create(MODEL)
    answers = [live.step(seq, MODEL.parse_step(raw), landmarks="sighted") for seq, raw in enumerate(RAWS)]
    for seq in (3, len(RAWS) - 1):  # an older step (a replay answers it) and the newest
        retry = live.step(seq, MODEL.parse_step(RAWS[seq]), landmarks="sighted")
        assert retry == answers[seq]
    given = answers[3].associations or ()
    decided = [[client_id(i), *m[1:]] for m, i in zip(RAWS[3]["measurements"], given, strict=True) if i is not None]
    with pytest.raises(SeqConflict, match="taken by a different step"):  # what was decided is not what was sent
        live.step(3, MODEL.parse_step({**RAWS[3], "measurements": decided}))
    assert live.counts().steps == len(RAWS)


def test_a_batch_of_steps_without_ids_is_decided_in_order(tmp_path: Path) -> None:
    live = Registry(SQLiteStore(tmp_path / "slam.db")).create(MODEL)
    live.append([MODEL.parse_step(raw) for raw in RAWS])
    _, steps = live.history()
    assert [s.associations() for s in steps] == direct()


def test_a_bad_sighting_changes_nothing(tmp_path: Path) -> None:
    live = Registry(SQLiteStore(tmp_path / "slam.db")).create(MODEL)
    live.step(0, MODEL.parse_step(RAWS[0]))
    before = live.estimate()
    with pytest.raises(InvalidInput, match=r"measurements\[1\]\[0\] \(landmark id\): landmark ids starting with ~"):
        live.step(1, MODEL.parse_step({"measurements": [[None, 1.0, 1.0], ["~0.1", 1.0, 2.0]], "motion": [0, 0]}))
    assert live.counts().steps == 1 and live.estimate().landmarks == before.landmarks
