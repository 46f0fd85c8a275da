"""A next step goes to the store without asking first whether another writer stored steps since (one
round trip to PostgreSQL); an engine that was behind learns it from the store's refusal, catches up, and
the step is judged again, answered as a process that saw every step would answer it.

The reference for every answer is an engine of the same model fed the same steps in one process.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import psycopg
import pytest

from slam_service.engine import parse_settings
from slam_service.errors import InvalidInput, SeqConflict
from slam_service.sessions import Registry
from slam_service.store import SQLiteStore, open_store

POINT = parse_settings({"world_size": 100.0, "motion_noise": 2.0, "measurement_noise": 2.0})
SE2 = parse_settings({"model": "se2"})
RAWS = [{"measurements": [[i % 4, 3.0 - i, 1.5 * i]], "motion": [1.0, 0.5 - 0.25 * i]} for i in range(6)]


class Shared(SQLiteStore):
    """A SQLite store that, like PostgreSQL, does not keep the database to itself; it counts its calls."""

    exclusive = False

    def __init__(self, path: Path) -> None:
        super().__init__(path)
        self.calls: list[str] = []

    def __getattribute__(self, name: str) -> Any:
        found = super().__getattribute__(name)
        if name in {"append_steps", "load_steps", "get_step", "count_steps", "latest_snapshot", "get_session"}:
            super().__getattribute__("calls").append(name)
        return found


def reference(raws: list[dict[str, Any]], model: Any = POINT) -> Any:
    slam = model.new()
    for raw in raws:
        slam.apply(model.parse_step(raw))
    return slam


@pytest.fixture
def pair(tmp_path: Path) -> Iterator[tuple[Any, Any, Shared]]:
    """Two writers on one database: the writer, and a reader whose engine is loaded at step 1."""
    path = tmp_path / "slam.db"
    writer_store, store = Shared(path), Shared(path)
    writer = Registry(writer_store).create(POINT)
    reader = Registry(store).get(writer.id)
    writer.step(0, POINT.parse_step(RAWS[0]))
    assert reader.counts().steps == 1
    for seq in (1, 2, 3):
        writer.step(seq, POINT.parse_step(RAWS[seq]))
    yield writer, reader, store
    writer_store.close()
    store.close()


def test_a_step_to_an_engine_that_is_current_costs_one_store_call(pair: tuple[Any, Any, Shared]) -> None:
    _, reader, store = pair
    reader.counts()  # caught up
    for seq in (4, 5):
        store.calls.clear()
        reader.step(seq, POINT.parse_step(RAWS[seq]))
        assert store.calls == ["append_steps"]


def test_an_engine_behind_appends_a_step_without_seq_after_the_steps_it_lacked(pair: tuple[Any, Any, Shared]) -> None:
    writer, reader, _ = pair
    answer = reader.step(None, POINT.parse_step(RAWS[4]))
    want = reference(RAWS[:5])
    assert answer.seq == 4 and answer.pose == want.graph.pose() and answer.landmarks == want.landmarks()
    assert writer.counts().steps == 5 and writer.estimate().landmarks == want.landmarks()


def test_an_engine_behind_answers_the_retry_of_a_step_it_lacked_as_the_writer_did(
    pair: tuple[Any, Any, Shared],
) -> None:
    writer, reader, _ = pair
    first = reader.step(1, POINT.parse_step(RAWS[1]))  # stored by the writer; the reader's engine has step 0
    want = reference(RAWS[:2])
    assert first.seq == 1 and first.pose == want.graph.pose() and first.landmarks == want.landmarks()
    with pytest.raises(SeqConflict, match="taken by a different step"):
        reader.step(2, POINT.parse_step(RAWS[5]))
    assert writer.counts().steps == 4


def test_an_engine_behind_takes_the_stores_next_seq_though_it_is_ahead_of_the_engine(
    pair: tuple[Any, Any, Shared],
) -> None:
    _, reader, _ = pair
    answer = reader.step(4, POINT.parse_step(RAWS[4]))
    assert answer.seq == 4 and answer.landmarks == reference(RAWS[:5]).landmarks()
    with pytest.raises(SeqConflict, match="ahead"):
        reader.step(6, POINT.parse_step(RAWS[5]))


def se2_step(loop_to: int | None = None) -> dict[str, Any]:
    closures = [] if loop_to is None else [[loop_to, -1.0, 0.0, 0.0]]
    return {"measurements": [[1, 5.0, 0.3]], "loop_closures": closures, "motion": [1.0, 0.0, 0.0]}


def test_a_check_an_engine_behind_fails_is_judged_again_once_caught_up(tmp_path: Path) -> None:
    path = tmp_path / "slam.db"
    writer = Registry(Shared(path)).create(SE2)
    reader = Registry(Shared(path)).get(writer.id)
    writer.step(0, SE2.parse_step(se2_step()))
    assert reader.counts().steps == 1
    for seq in (1, 2, 3):
        writer.step(seq, SE2.parse_step(se2_step()))
    # a loop closure to pose 3: after the reader's pose 1, but before the session's pose 4
    answer = reader.step(None, SE2.parse_step(se2_step(loop_to=3)))
    want = reference([se2_step()] * 4 + [se2_step(loop_to=3)], SE2)
    assert answer.seq == 4 and answer.pose == pytest.approx(want.poses()[-1], abs=1e-9)
    # and one that no engine may take is refused, and stores nothing
    with pytest.raises(InvalidInput):
        reader.step(None, SE2.parse_step(se2_step(loop_to=9)))
    assert writer.counts().steps == 5


@pytest.fixture
def executes(monkeypatch: pytest.MonkeyPatch) -> list[str]:
    """Every statement psycopg sends, as the store's connections send them, but a new connection's settings
    (``SET ...``): the pool opens connections in a thread of its own, whenever it grows, not for a step."""
    sent: list[str] = []
    execute = psycopg.Connection.execute

    def counted(self: psycopg.Connection[Any], query: Any, *args: Any, **kwargs: Any) -> Any:
        if not str(query).startswith("SET "):
            sent.append(str(query))
        return execute(self, query, *args, **kwargs)

    monkeypatch.setattr(psycopg.Connection, "execute", counted)
    return sent


def test_on_postgresql_a_step_is_one_statement_and_a_duplicate_seq_is_still_recognised(
    postgres_url: str, executes: list[str],
) -> None:
    writer_store, reader_store = open_store(postgres_url), open_store(postgres_url)
    try:
        writer = Registry(writer_store).create(POINT)
        reader = Registry(reader_store).get(writer.id)
        writer.step(0, POINT.parse_step(RAWS[0]))
        reader.counts()
        for seq in (1, 2):
            executes.clear()
            writer.step(seq, POINT.parse_step(RAWS[seq]))
            assert len(executes) == 1 and executes[0].lstrip().startswith("INSERT INTO steps")
        # the reader's engine is behind: its step 1 is refused by the store, caught up and found a retry
        assert reader.step(1, POINT.parse_step(RAWS[1])).landmarks == reference(RAWS[:2]).landmarks()
        with pytest.raises(SeqConflict, match="taken by a different step"):
            reader.step(2, POINT.parse_step(RAWS[4]))
        answer = reader.step(None, POINT.parse_step(RAWS[3]))
        assert answer.seq == 3 and answer.landmarks == reference(RAWS[:4]).landmarks()
        assert writer.counts().steps == 4
    finally:
        writer_store.close()
        reader_store.close()
