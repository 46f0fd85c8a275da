"""What only the SQLite store does: WAL and sync modes, old files migrated, one process per file."""

from __future__ import annotations

import os
import signal
import sqlite3
import subprocess
import sys
import textwrap
from pathlib import Path
from typing import IO, cast

import pytest

from slam_service.store import SessionMissing, SessionRecord, SQLiteStore, StoredStep, StoreError
from tests.store import rows

# The schemas of files made before versions, written out as those versions' code wrote them.
BEFORE_TENANTS = """
CREATE TABLE sessions (id TEXT PRIMARY KEY, name TEXT, settings TEXT NOT NULL, created_at REAL NOT NULL);
CREATE TABLE steps (
    session_id TEXT NOT NULL REFERENCES sessions(id) ON DELETE CASCADE,
    seq INTEGER NOT NULL,
    body TEXT NOT NULL,
    PRIMARY KEY (session_id, seq)
) WITHOUT ROWID;
INSERT INTO sessions VALUES ('s', 'old', '{}', 1.0);
INSERT INTO steps VALUES ('s', 0, 'a'), ('s', 1, 'b');
"""
WITH_TENANTS = """
CREATE TABLE IF NOT EXISTS sessions (
    id TEXT PRIMARY KEY,
    name TEXT,
    settings TEXT NOT NULL,
    created_at REAL NOT NULL,
    tenant TEXT NOT NULL DEFAULT ''
);
CREATE TABLE IF NOT EXISTS steps (
    session_id TEXT NOT NULL REFERENCES sessions(id) ON DELETE CASCADE,
    seq INTEGER NOT NULL,
    body TEXT NOT NULL,
    PRIMARY KEY (session_id, seq)
) WITHOUT ROWID;
CREATE INDEX IF NOT EXISTS sessions_by_tenant ON sessions (tenant, created_at, id);
INSERT INTO sessions VALUES ('s', 'old', '{}', 1.0, ''), ('t', NULL, '{"a": 1}', 2.0, 'alice');
INSERT INTO steps VALUES ('s', 0, 'a'), ('s', 1, 'b'), ('t', 0, 'c');
"""


def old_file(path: Path, script: str) -> Path:
    db = sqlite3.connect(path)
    db.executescript(script)
    db.close()
    return path


def test_what_was_committed_is_in_the_file_for_a_plain_sqlite_connection(tmp_path: Path) -> None:
    path = tmp_path / "slam.db"
    writer = SQLiteStore(path)
    writer.create_session(SessionRecord("s", None, "{}", 1.0))
    writer.append_steps("s", 0, rows("s0"))
    # No close: a crash does not close either. A fresh connection sees the commit.
    assert sqlite3.connect(path).execute("SELECT body FROM steps").fetchall() == [("s0",)]
    writer.close()


@pytest.mark.parametrize("sync,level", [("normal", 1), ("full", 2)])
def test_sync_modes_set_wal_and_the_synchronous_level(tmp_path: Path, sync: str, level: str) -> None:
    store = SQLiteStore(tmp_path / "slam.db", sync)
    # WAL is a property of the file: another connection sees it
    assert sqlite3.connect(tmp_path / "slam.db").execute("PRAGMA journal_mode").fetchone() == ("wal",)
    # synchronous is the connection's own: no public way to read it yet (a seam asked of the store)
    assert store._db.execute("PRAGMA synchronous").fetchone() == (level,)
    store.close()


def test_bad_sync_and_unopenable_files_are_errors(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="sync"):
        SQLiteStore(tmp_path / "slam.db", "sometimes")
    with pytest.raises(StoreError, match="cannot open"):
        SQLiteStore(tmp_path / "no" / "such" / "dir" / "slam.db")
    (tmp_path / "garbage.db").write_bytes(b"not a database at all, " * 100)
    with pytest.raises(StoreError, match="cannot open"):
        SQLiteStore(tmp_path / "garbage.db")
    SQLiteStore(tmp_path / "slam.db").close()  # a refused open leaves no lock behind


@pytest.mark.parametrize("script", [BEFORE_TENANTS, WITH_TENANTS], ids=["before tenants", "with tenants"])
def test_a_file_from_before_schema_versions_opens_reads_unchanged_and_takes_the_new_tables(
    tmp_path: Path, script: str
) -> None:
    path = old_file(tmp_path / "old.db", script)
    store = SQLiteStore(path)
    try:
        assert store.list_sessions("") == [SessionRecord("s", "old", "{}", 1.0, "")]
        assert store.load_steps("s") == rows("a", "b") and store.count_steps("s") == 2
        if script is WITH_TENANTS:
            assert store.list_sessions("alice") == [SessionRecord("t", None, '{"a": 1}', 2.0, "alice")]
            assert store.load_steps("t") == rows("c")
        store.append_steps("s", 2, rows("c"), idempotency_key="k")  # keys and snapshots, new in version 2
        assert store.get_step("s", 2) == StoredStep("c", None)  # nothing decided: resolved NULL, new in 3
        store.put_snapshot("s", 3, "v1", b"x")
        store.delete_session("s")
        with pytest.raises(SessionMissing):
            store.load_steps("s")
    finally:
        store.close()
    version = sqlite3.connect(path).execute("PRAGMA user_version").fetchone()[0]
    assert version == 3
    SQLiteStore(path).close()  # opening a migrated file again changes nothing
    assert sqlite3.connect(path).execute("PRAGMA user_version").fetchone()[0] == version


def test_a_file_from_a_newer_version_is_refused_and_left_alone(tmp_path: Path) -> None:
    path = old_file(tmp_path / "new.db", WITH_TENANTS + "PRAGMA user_version = 99;")
    with pytest.raises(StoreError, match="version 99, made by a newer slam-service"):
        SQLiteStore(path)
    assert sqlite3.connect(path).execute("SELECT count(*) FROM sessions").fetchone() == (2,)


HOLDER = textwrap.dedent(
    """
    import sys, time
    from slam_service.store import SQLiteStore
    store = SQLiteStore(sys.argv[1])
    print("open", flush=True)
    time.sleep(120)
    """
)


def test_a_second_process_is_refused_naming_the_first_until_the_first_dies(tmp_path: Path) -> None:
    path = tmp_path / "slam.db"
    holder = subprocess.Popen([sys.executable, "-c", HOLDER, str(path)], stdout=subprocess.PIPE, text=True)
    try:
        assert cast(IO[str], holder.stdout).readline() == "open\n"
        with pytest.raises(StoreError) as refused:
            SQLiteStore(path)
        message = str(refused.value)
        assert f"pid {holder.pid}" in message and str(path) in message and "PostgreSQL" in message
    finally:
        os.kill(holder.pid, signal.SIGKILL)  # a crash: nothing released by the holder itself
        holder.wait()
    store = SQLiteStore(path)  # the kernel dropped the dead process's lock
    store.create_session(SessionRecord("s", None, "{}", 1.0))
    store.close()


def test_stores_of_one_process_share_its_lock_and_release_it_with_the_last(tmp_path: Path) -> None:
    path = tmp_path / "slam.db"
    first, second = SQLiteStore(path), SQLiteStore(path)
    first.close()
    probe = [sys.executable, "-c", f"from slam_service.store import SQLiteStore; SQLiteStore({str(path)!r})"]
    assert subprocess.run(probe, capture_output=True, check=False).returncode != 0  # still held by the second
    second.close()
    done = subprocess.run(probe, capture_output=True, text=True, check=False)
    assert done.returncode == 0, done.stderr
