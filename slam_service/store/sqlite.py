"""The store in one SQLite file, in WAL mode.

A commit in WAL mode has reached the operating system before it returns, so a
``kill -9`` of the service loses nothing acknowledged. ``sync="full"`` also
fsyncs the WAL on every commit (synchronous=FULL), so that a power cut does not
either; ``"normal"`` leaves that to checkpoints.
"""

from __future__ import annotations

import sqlite3
import threading
import time
from pathlib import Path
from typing import Callable, Sequence, TypeVar

from .base import SeqTaken, SessionRecord, Store, StoreBusy, StoreError

SYNC_MODES = {"normal": "NORMAL", "full": "FULL"}
# How long a call waits for another process's lock (a backup, an operator's
# sqlite3): sqlite3.connect's default. The wait is ours rather than SQLite's
# busy_timeout, so that a call on the event loop can decline to wait at all.
BUSY_TIMEOUT = 5.0
BUSY_PAUSES = (0.001, 0.002, 0.005, 0.01, 0.02, 0.05)  # seconds; the last repeats, as SQLite's own handler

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
T = TypeVar("T")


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
            self._db.execute("PRAGMA busy_timeout=0")  # see BUSY_TIMEOUT
            self._db.executescript(SCHEMA)
            if "tenant" not in {row[1] for row in self._db.execute("PRAGMA table_info(sessions)")}:
                self._db.execute(MIGRATION)
            self._db.execute(INDEXES)
        except sqlite3.Error as error:
            raise StoreError(f"cannot open {self.path}: {error}") from error

    def _run(self, work: Callable[[sqlite3.Connection], T], wait: bool = True) -> T:
        """``work(db)`` under the connection's lock, again while another process holds the database's.

        Without ``wait`` (on the event loop) it waits for neither lock: StoreBusy.
        """
        if not self._lock.acquire(blocking=wait):
            raise StoreBusy(f"{self.path}: another commit is under way")
        try:
            deadline = time.monotonic() + BUSY_TIMEOUT
            attempt = 0
            while True:
                try:
                    return work(self._db)
                except sqlite3.IntegrityError:
                    raise
                except sqlite3.OperationalError as error:
                    if error.sqlite_errorcode & 0xFF != sqlite3.SQLITE_BUSY:
                        raise StoreError(f"{self.path}: {error}") from error
                    if not wait:
                        raise StoreBusy(f"{self.path}: {error}") from error
                    pause = BUSY_PAUSES[min(attempt, len(BUSY_PAUSES) - 1)]
                    if time.monotonic() + pause > deadline:
                        raise StoreError(f"{self.path}: {error} for {BUSY_TIMEOUT:g} s") from error
                    time.sleep(pause)
                    attempt += 1
                except sqlite3.Error as error:
                    raise StoreError(f"{self.path}: {error}") from error
        finally:
            self._lock.release()

    def _write(self, sql: str, rows: Sequence[tuple], wait: bool = True) -> int:
        """Run ``sql`` for every row, all or none; the number of rows it changed."""

        def write(db: sqlite3.Connection) -> int:
            if len(rows) == 1:  # one statement is a transaction of its own: no BEGIN and COMMIT to pay for
                return db.execute(sql, rows[0]).rowcount
            db.execute("BEGIN IMMEDIATE")
            try:
                changed = db.executemany(sql, rows).rowcount
                db.execute("COMMIT")
            except BaseException:
                if db.in_transaction:  # SQLite may have rolled it back itself (a full disk)
                    db.execute("ROLLBACK")
                raise
            return changed

        return self._run(write, wait)

    def _query(self, sql: str, params: tuple = ()) -> list[tuple]:
        return self._run(lambda db: db.execute(sql, params).fetchall())

    def create_session(self, record: SessionRecord) -> None:
        row = (record.id, record.name, record.settings, record.created_at, record.tenant)
        self._write(f"INSERT INTO sessions ({COLUMNS}) VALUES (?, ?, ?, ?, ?)", [row])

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
        return self._write("DELETE FROM sessions WHERE id = ?", [(session_id,)]) > 0  # its steps by cascade

    def append_steps(self, session_id: str, first_seq: int, steps: Sequence[str], *, wait: bool = True) -> None:
        rows = [(session_id, first_seq + i, body) for i, body in enumerate(steps)]
        try:
            self._write("INSERT INTO steps (session_id, seq, body) VALUES (?, ?, ?)", rows, wait)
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
