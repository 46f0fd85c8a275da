"""The store's interface, the same on both backends (see conftest: each test runs on SQLite and PostgreSQL)."""

from __future__ import annotations

import os
import threading
from collections.abc import Callable
from pathlib import Path
from typing import cast

import pytest

from slam_service.store import (
    KeyedRequest,
    SeqTaken,
    SessionMissing,
    SessionRecord,
    Snapshot,
    Store,
    StoredStep,
    StoreError,
    open_store,
)
from tests.store import rows


def record(session_id: str, created_at: float = 1.0, tenant: str = "") -> SessionRecord:
    return SessionRecord(session_id, f"name {session_id}", '{"world_size": 100.0}', created_at, tenant)


def test_sessions_are_created_listed_and_deleted_with_their_steps(store: Store) -> None:
    store.create_session(record("b", 2.0))
    store.create_session(record("a", 3.0))
    store.append_steps("b", 0, rows("s0", "s1"))
    assert store.get_session("b") == record("b", 2.0)
    assert [r.id for r in store.list_sessions("")] == ["b", "a"]  # oldest first
    assert store.delete_session("b") is True
    assert store.delete_session("b") is False
    assert store.get_session("b") is None
    with pytest.raises(SessionMissing):
        store.load_steps("b")


def test_a_store_that_works_answers_its_ping(store: Store) -> None:
    store.ping()
    store.close()
    with pytest.raises(StoreError):
        store.ping()
    store.close()  # twice is harmless


def test_a_session_record_comes_back_exactly(store: Store) -> None:
    exact = SessionRecord("x", None, '{"a": "ü ∑ \\u0000"}', 1765876543.123456789, "alice")
    store.create_session(exact)
    assert store.get_session("x") == exact  # the float to the last bit, the text to the last character


def test_steps_come_back_in_order_by_index_and_by_range(store: Store) -> None:
    store.create_session(record("s"))
    assert store.count_steps("s") == 0 and store.load_steps("s") == []
    store.append_steps("s", 0, rows("s0"))
    store.append_steps("s", 1, rows("s1", "s2", "s3"))
    assert store.load_steps("s") == rows("s0", "s1", "s2", "s3")
    assert store.load_steps("s", stop=2) == rows("s0", "s1")
    assert store.load_steps("s", start=2) == rows("s2", "s3")  # a tail after a snapshot
    assert store.load_steps("s", 1, 3) == rows("s1", "s2")
    assert store.load_steps("s", start=4) == []
    assert store.get_step("s", 2) == StoredStep("s2") and store.get_step("s", 4) is None
    assert store.count_steps("s") == 4


def test_what_was_decided_comes_back_beside_what_was_sent_one_step_or_many(store: Store) -> None:
    store.create_session(record("s"))
    decided = [StoredStep("s0", '{"ids":["7"]}'), StoredStep("s1"), StoredStep("s2", '{"ids":[null,"x"]}')]
    store.append_steps("s", 0, decided[:1])  # one step: the backends' single-row statement
    store.append_steps("s", 1, decided[1:])  # many, NULL among them
    assert store.load_steps("s") == decided
    assert store.get_step("s", 0) == decided[0] and cast(StoredStep, store.get_step("s", 1)).resolved is None


def test_an_append_over_a_stored_index_stores_none_of_its_steps(store: Store) -> None:
    store.create_session(record("s"))
    store.append_steps("s", 0, rows("s0", "s1"))
    with pytest.raises(SeqTaken) as error:
        store.append_steps("s", 1, rows("x1", "x2", "x3"))  # x2, x3 are new, but all or none
    assert error.value.seq == 1
    assert store.load_steps("s") == rows("s0", "s1") and store.count_steps("s") == 2


def test_an_append_past_a_gap_is_refused_and_stores_nothing(store: Store) -> None:
    store.create_session(record("s"))
    store.append_steps("s", 0, rows("s0"))
    for first, steps in ((2, rows("s2")), (3, rows("s3", "s4"))):
        with pytest.raises(ValueError, match=r"step [12] is not stored"):
            store.append_steps("s", first, steps)
    with pytest.raises(ValueError, match="first_seq"):
        store.append_steps("s", 1, [])
    assert store.load_steps("s") == rows("s0")


def test_a_missing_session_is_session_missing_for_every_step_method_and_not_a_store_error(store: Store) -> None:
    store.create_session(record("other"))
    calls: dict[str, Callable[[], object]] = {
        "append at 0": lambda: store.append_steps("ghost", 0, rows("s0")),
        "append at 3": lambda: store.append_steps("ghost", 3, rows("s3", "s4")),
        "append with a key": lambda: store.append_steps("ghost", 0, rows("s0"), idempotency_key="k"),
        "load": lambda: store.load_steps("ghost"),
        "load a tail": lambda: store.load_steps("ghost", 5),
        "count": lambda: store.count_steps("ghost"),
        "get": lambda: store.get_step("ghost", 0),
        "snapshot": lambda: store.put_snapshot("ghost", 0, "v1", b""),
    }
    for name, call in calls.items():
        with pytest.raises(SessionMissing) as error:
            call()
        assert error.value.session_id == "ghost", name
        assert not isinstance(error.value, StoreError), name  # 404, never a 503 that asks for a retry
    assert store.latest_snapshot("ghost") is None
    assert store.count_sessions() == 1 and store.find_request("", "k") is None


def test_a_session_id_is_stored_once(store: Store) -> None:
    store.create_session(record("s"))
    with pytest.raises(ValueError, match="exists"):
        store.create_session(record("s", 5.0))
    assert store.get_session("s") == record("s")


def test_each_tenant_lists_and_counts_only_its_own_sessions(store: Store) -> None:
    store.create_session(record("a"))
    store.create_session(record("t1", 2.0, "alice"))
    store.create_session(record("t2", 3.0, "alice"))
    assert [r.id for r in store.list_sessions("alice")] == ["t1", "t2"]
    assert [r.id for r in store.list_sessions("")] == ["a"] and store.list_sessions("bob") == []
    assert cast(SessionRecord, store.get_session("t1")).tenant == "alice"
    assert (store.count_sessions("alice"), store.count_sessions("bob"), store.count_sessions()) == (2, 0, 3)


def test_what_was_committed_is_there_for_another_store_on_the_same_database(store: Store, target: str) -> None:
    store.create_session(record("s"))
    store.append_steps("s", 0, rows("s0"))
    store.put_snapshot("s", 1, "v1", b"\x00engine")
    again = open_store(target)  # no close of the first: a crash does not close either
    try:
        assert again.load_steps("s") == rows("s0") and again.get_session("s") == record("s")
        assert again.latest_snapshot("s") == Snapshot(1, "v1", b"\x00engine")
    finally:
        again.close()


def test_a_session_created_with_a_key_is_found_by_its_retry_and_nothing_more_is_made(store: Store) -> None:
    assert store.create_session(record("first", tenant="alice"), idempotency_key="k1") is None
    retry = store.create_session(record("second", 2.0, tenant="alice"), idempotency_key="k1")
    assert retry == KeyedRequest("first", None, 0)
    assert store.get_session("second") is None and store.count_sessions() == 1
    assert store.find_request("alice", "k1") == KeyedRequest("first", None, 0)
    # Keys are per tenant: bob's k1 is another request.
    assert store.create_session(record("bobs", tenant="bob"), idempotency_key="k1") is None
    assert store.find_request("bob", "k1") == KeyedRequest("bobs", None, 0)
    assert store.find_request("carol", "k1") is None and store.count_sessions() == 2


def test_steps_appended_with_a_key_are_found_by_its_retry_and_nothing_more_is_stored(store: Store) -> None:
    store.create_session(record("s", tenant="alice"))
    assert store.append_steps("s", 0, rows("s0", "s1"), idempotency_key="d1") is None
    assert store.append_steps("s", 2, rows("s2"), idempotency_key="d2") is None
    # The retry of d1 comes after d2: the key answers, not the index (which would be taken).
    assert store.append_steps("s", 3, rows("x", "y"), idempotency_key="d1") == KeyedRequest("s", 0, 2)
    assert store.append_steps("s", 0, rows("s0", "s1"), idempotency_key="d1") == KeyedRequest("s", 0, 2)
    assert store.load_steps("s") == rows("s0", "s1", "s2")
    assert store.find_request("alice", "d2") == KeyedRequest("s", 2, 1)
    assert store.find_request("", "d1") is None  # the session's tenant owns its keys


def test_a_key_is_stored_with_its_steps_or_not_at_all(store: Store) -> None:
    store.create_session(record("s"))
    store.append_steps("s", 0, rows("s0"))
    with pytest.raises(SeqTaken):
        store.append_steps("s", 0, rows("x0", "x1"), idempotency_key="late")
    with pytest.raises(ValueError, match="not stored"):
        store.append_steps("s", 5, rows("x5"), idempotency_key="gap")
    assert store.find_request("", "late") is None and store.find_request("", "gap") is None
    assert store.append_steps("s", 1, rows("s1"), idempotency_key="late") is None  # the key is free to use
    assert store.load_steps("s") == rows("s0", "s1")


def test_keys_and_snapshots_go_with_their_session(store: Store) -> None:
    store.create_session(record("s"), idempotency_key="make")
    store.append_steps("s", 0, rows("s0"), idempotency_key="step")
    store.put_snapshot("s", 1, "v1", b"blob")
    store.delete_session("s")
    assert store.find_request("", "make") is None and store.find_request("", "step") is None
    assert store.latest_snapshot("s") is None
    store.create_session(record("s"))  # the id and the keys are free again, with nothing left over
    assert store.latest_snapshot("s") is None and store.load_steps("s") == []
    assert store.create_session(record("n"), idempotency_key="make") is None


def test_a_snapshot_comes_back_byte_for_byte_and_only_a_later_one_replaces_it(store: Store) -> None:
    store.create_session(record("s"))
    store.append_steps("s", 0, rows(*(f"s{i}" for i in range(10))))
    assert store.latest_snapshot("s") is None
    blob = os.urandom(100_000) + b"\x00" * 10  # any bytes, zeros included
    store.put_snapshot("s", 8, "v1", blob)
    assert store.latest_snapshot("s") == Snapshot(8, "v1", blob)
    store.put_snapshot("s", 5, "v1", b"older")  # a slower replica's: the later one stays
    assert store.latest_snapshot("s") == Snapshot(8, "v1", blob)
    store.put_snapshot("s", 10, "v1", b"newer")
    assert store.latest_snapshot("s") == (10, "v1", b"newer")  # unpacks as (seq, version, blob)
    store.put_snapshot("s", 3, "v2", b"another format")  # another version replaces whatever was kept
    assert store.latest_snapshot("s") == Snapshot(3, "v2", b"another format")


def test_threads_appending_at_once_each_store_their_own_and_one_wins_each_index(store: Store) -> None:
    store.create_session(record("shared"))
    for t in range(4):
        store.create_session(record(f"own{t}"))
    start = threading.Barrier(4)
    won: list[tuple[int, int]] = []
    taken: list[tuple[int, int]] = []

    def work(t: int) -> None:
        start.wait()
        for seq in range(25):
            store.append_steps(f"own{t}", seq, rows(f"{t}:{seq}"))
            while True:  # every thread tries every index of the shared session until it is stored
                try:
                    store.append_steps("shared", seq, rows(f"{t}:{seq}"))
                    won.append((t, seq))
                    break
                except SeqTaken:
                    taken.append((t, seq))
                    break
                except ValueError:  # seq - 1 not stored yet by whoever wins it: try again
                    continue

    threads = [threading.Thread(target=work, args=(t,)) for t in range(4)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    assert sorted(seq for _, seq in won) == list(range(25))  # exactly one winner an index
    assert len(won) + len(taken) == 4 * 25
    winners = {seq: t for t, seq in won}
    assert store.load_steps("shared") == rows(*(f"{winners[seq]}:{seq}" for seq in range(25)))
    for t in range(4):
        assert store.load_steps(f"own{t}") == rows(*(f"{t}:{seq}" for seq in range(25)))


def test_open_store_takes_a_postgresql_url_or_a_path(tmp_path: Path) -> None:
    from slam_service.store import SQLiteStore

    opened = open_store(tmp_path / "slam.db", "full")
    assert isinstance(opened, SQLiteStore) and opened.exclusive
    opened.close()
    with pytest.raises(ValueError, match="sync"):
        open_store(tmp_path / "other.db", "sometimes")
