"""The SQLite store on a real file."""

from __future__ import annotations

import sqlite3

import pytest

from slam_service.store import SeqTaken, SessionRecord, SQLiteStore, StoreError


def record(session_id: str, created_at: float = 1.0) -> SessionRecord:
    return SessionRecord(session_id, f"name {session_id}", '{"world_size": 100.0}', created_at)


@pytest.fixture
def store(tmp_path):
    opened = SQLiteStore(tmp_path / "slam.db")
    yield opened
    opened.close()


def test_sessions_are_created_listed_and_deleted_with_their_steps(store):
    store.create_session(record("b", 2.0))
    store.create_session(record("a", 3.0))
    store.append_steps("b", 0, ["s0", "s1"])
    assert store.get_session("b") == record("b", 2.0)
    assert [r.id for r in store.list_sessions("")] == ["b", "a"]  # oldest first
    assert store.delete_session("b") is True
    assert store.delete_session("b") is False
    assert store.get_session("b") is None and store.load_steps("b") == []


def test_steps_come_back_in_order_and_by_index(store):
    store.create_session(record("s"))
    store.append_steps("s", 0, ["s0"])
    store.append_steps("s", 1, ["s1", "s2", "s3"])
    assert store.load_steps("s") == ["s0", "s1", "s2", "s3"]
    assert store.load_steps("s", stop=2) == ["s0", "s1"]
    assert store.get_step("s", 2) == "s2" and store.get_step("s", 4) is None


def test_an_append_over_a_stored_index_stores_none_of_its_steps(store):
    store.create_session(record("s"))
    store.append_steps("s", 0, ["s0", "s1"])
    with pytest.raises(SeqTaken) as error:
        store.append_steps("s", 1, ["x1", "x2", "x3"])  # x2, x3 are new, but all or none
    assert error.value.seq == 1
    assert store.load_steps("s") == ["s0", "s1"]


def test_steps_of_a_missing_session_are_refused(store):
    with pytest.raises(StoreError):
        store.append_steps("ghost", 0, ["s0"])


def test_what_was_committed_is_in_the_file_for_another_connection(tmp_path):
    path = tmp_path / "slam.db"
    writer = SQLiteStore(path)
    writer.create_session(record("s"))
    writer.append_steps("s", 0, ["s0"])
    # No close: a crash does not close either. A fresh connection sees the commit.
    assert sqlite3.connect(path).execute("SELECT body FROM steps").fetchall() == [("s0",)]
    assert SQLiteStore(path).load_steps("s") == ["s0"]
    writer.close()


@pytest.mark.parametrize("sync,level", [("normal", 1), ("full", 2)])
def test_sync_modes_set_wal_and_the_synchronous_level(tmp_path, sync, level):
    store = SQLiteStore(tmp_path / "slam.db", sync)
    # WAL is a property of the file: another connection sees it
    assert sqlite3.connect(tmp_path / "slam.db").execute("PRAGMA journal_mode").fetchone() == ("wal",)
    # synchronous is the connection's own: no public way to read it yet (a seam asked of the store)
    assert store._db.execute("PRAGMA synchronous").fetchone() == (level,)
    store.close()


def test_bad_sync_and_unopenable_files_are_errors(tmp_path):
    with pytest.raises(ValueError, match="sync"):
        SQLiteStore(tmp_path / "slam.db", "sometimes")
    with pytest.raises(StoreError, match="cannot open"):
        SQLiteStore(tmp_path / "no" / "such" / "dir" / "slam.db")


def test_each_tenant_lists_and_counts_only_its_own_sessions(store):
    store.create_session(record("a"))
    store.create_session(SessionRecord("t1", None, "{}", 2.0, tenant="alice"))
    store.create_session(SessionRecord("t2", None, "{}", 3.0, tenant="alice"))
    assert [r.id for r in store.list_sessions("alice")] == ["t1", "t2"]
    assert [r.id for r in store.list_sessions("")] == ["a"] and store.list_sessions("bob") == []
    assert store.get_session("t1").tenant == "alice"
    assert (store.count_sessions("alice"), store.count_sessions("bob"), store.count_sessions()) == (2, 0, 3)


def test_a_file_from_before_tenants_is_migrated_and_its_sessions_are_the_open_services(tmp_path):
    path = tmp_path / "old.db"
    old = sqlite3.connect(path)
    old.executescript(
        "CREATE TABLE sessions (id TEXT PRIMARY KEY, name TEXT, settings TEXT NOT NULL, created_at REAL NOT NULL);"
        "INSERT INTO sessions VALUES ('s', 'old', '{}', 1.0);"
    )
    old.close()
    store = SQLiteStore(path)
    try:
        assert store.list_sessions("") == [SessionRecord("s", "old", "{}", 1.0, "")]
        store.create_session(SessionRecord("n", None, "{}", 2.0, tenant="alice"))
        assert [r.id for r in store.list_sessions("alice")] == ["n"]
    finally:
        store.close()
    SQLiteStore(path).close()  # opening a migrated file again changes nothing
