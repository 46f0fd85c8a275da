"""The store in one SQLite file, in WAL mode.

A commit in WAL mode has reached the operating system before it returns, so a
``kill -9`` of the service loses nothing acknowledged. ``sync="full"`` also
fsyncs the WAL on every commit (synchronous=FULL), so that a power cut does not
either; ``"normal"`` leaves that to checkpoints.
"""

from __future__ import annotations

import sqlite3
import threading
from pathlib import Path
from typing import Iterator, Sequence
from contextlib import contextmanager

from .base import SeqTaken, SessionRecord, Store, StoreBusy, StoreError

SYNC_MODES = {"normal": "NORMAL", "full": "FULL"}
BUSY_TIMEOUT_MS = 5000  # how long a write waits for another process's lock: sqlite3.connect's default

SCHEMA = """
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
"""
# Files made before sessions had a tenant: theirs become the open service's ("").
MIGRATION = "ALTER TABLE sessions ADD COLUMN tenant TEXT NOT NULL DEFAULT ''"
INDEXES = "CREATE INDEX IF NOT EXISTS sessions_by_tenant ON sessions (tenant, created_at, id)"
COLUMNS = "id, name, settings, created_at, tenant"


class SQLiteStore(Store):
    """One connection shared by the service's threads, one statement at a time.

    SQLite lets one writer in at a time anyway; a lock around a single
    connection makes that explicit and keeps every commit short.
    """

    def __init__(self, path: str | Path, sync: str = "normal") -> None:
        if sync not in SYNC_MODES:
            raise ValueError(f"sync must be one of {', '.join(SYNC_MODES)}, got {sync!r}")
        self.path = Path(path)
        self.sync = sync
        self.quick_commits = sync == "normal"  # a WAL commit without fsync is a write() or two
        self._lock = threading.Lock()
        try:
            self._db = sqlite3.connect(self.path, isolation_level=None, check_same_thread=False)
            self._db.execute("PRAGMA journal_mode=WAL")
            self._db.execute(f"PRAGMA synchronous={SYNC_MODES[sync]}")
            self._db.execute("PRAGMA foreign_keys=ON")
            self._db.executescript(SCHEMA)
            if "tenant" not in {row[1] for row in self._db.execute("PRAGMA table_info(sessions)")}:
                self._db.execute(MIGRATION)
            self._db.execute(INDEXES)
        except sqlite3.Error as error:
            raise StoreError(f"cannot open {self.path}: {error}") from error

    @contextmanager
    def _transaction(self, wait: bool = True) -> Iterator[sqlite3.Connection]:
        if not self._lock.acquire(blocking=wait):
            raise StoreBusy(f"{self.path}: another commit is under way")
        try:
            try:
                self._begin(wait)
                try:
                    yield self._db
                except BaseException:
                    self._db.execute("ROLLBACK")
                    raise
                self._db.execute("COMMIT")
            except sqlite3.IntegrityError:
                raise
            except sqlite3.Error as error:
                raise StoreError(f"{self.path}: {error}") from error
        finally:
            self._lock.release()

    def _begin(self, wait: bool) -> None:
        if wait:
            self._db.execute("BEGIN IMMEDIATE")
            return
        # On the event loop: a database locked by another process (a backup, an
        # operator's sqlite3) must not hold up every request for BUSY_TIMEOUT_MS.
        self._db.execute("PRAGMA busy_timeout=0")
        try:
            self._db.execute("BEGIN IMMEDIATE")
        except sqlite3.OperationalError as error:
            if error.sqlite_errorcode & 0xFF == sqlite3.SQLITE_BUSY:
                raise StoreBusy(f"{self.path}: {error}") from error
            raise
        finally:
            self._db.execute(f"PRAGMA busy_timeout={BUSY_TIMEOUT_MS}")

    def _query(self, sql: str, params: tuple = ()) -> list[tuple]:
        with self._lock:
            try:
                return self._db.execute(sql, params).fetchall()
            except sqlite3.Error as error:
                raise StoreError(f"{self.path}: {error}") from error

    def create_session(self, record: SessionRecord) -> None:
        with self._transaction() as db:
            db.execute(
                f"INSERT INTO sessions ({COLUMNS}) VALUES (?, ?, ?, ?, ?)",
                (record.id, record.name, record.settings, record.created_at, record.tenant),
            )

    def get_session(self, session_id: str) -> SessionRecord | None:
        rows = self._query(f"SELECT {COLUMNS} FROM sessions WHERE id = ?", (session_id,))
        return SessionRecord(*rows[0]) if rows else None

    def list_sessions(self, tenant: str) -> list[SessionRecord]:
        rows = self._query(
            f"SELECT {COLUMNS} FROM sessions WHERE tenant = ? ORDER BY created_at, id", (tenant,)
        )
        return [SessionRecord(*row) for row in rows]

    def count_sessions(self, tenant: str | None = None) -> int:
        if tenant is None:
            return self._query("SELECT count(*) FROM sessions")[0][0]
        return self._query("SELECT count(*) FROM sessions WHERE tenant = ?", (tenant,))[0][0]

    def delete_session(self, session_id: str) -> bool:
        with self._transaction() as db:
            return db.execute("DELETE FROM sessions WHERE id = ?", (session_id,)).rowcount > 0

    def append_steps(self, session_id: str, first_seq: int, steps: Sequence[str], *, wait: bool = True) -> None:
        rows = [(session_id, first_seq + i, body) for i, body in enumerate(steps)]
        try:
            with self._transaction(wait) as db:
                db.executemany("INSERT INTO steps (session_id, seq, body) VALUES (?, ?, ?)", rows)
        except sqlite3.IntegrityError as error:
            if "FOREIGN KEY" in str(error):
                raise StoreError(f"session {session_id} does not exist") from error
            raise SeqTaken(session_id, first_seq) from error

    def get_step(self, session_id: str, seq: int) -> str | None:
        rows = self._query("SELECT body FROM steps WHERE session_id = ? AND seq = ?", (session_id, seq))
        return rows[0][0] if rows else None

    def load_steps(self, session_id: str, stop: int | None = None) -> list[str]:
        limit = -1 if stop is None else stop  # LIMIT -1: no limit
        rows = self._query(
            "SELECT body FROM steps WHERE session_id = ? ORDER BY seq LIMIT ?", (session_id, limit)
        )
        return [row[0] for row in rows]

    def close(self) -> None:
        with self._lock:
            self._db.close()
