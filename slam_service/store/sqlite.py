"""The store in one SQLite file, in WAL mode, for one process.

A commit in WAL mode has reached the operating system before it returns, so a
``kill -9`` of the service loses nothing acknowledged. ``sync="full"`` also
fsyncs the WAL on every commit (synchronous=FULL), so that a power cut does not
either; ``"normal"`` leaves that to checkpoints.

One process at a time: a second service on the same file would keep engines
that miss the first one's steps and deletes. So the store holds an OS lock on a
file beside the database (``slam.db.lock``) for its life and a second process
is refused with the first one's pid; the kernel drops the lock when the holder
dies, even by ``kill -9``. Several replicas need PostgreSQL.
"""

from __future__ import annotations

import fcntl
import os
import sqlite3
import threading
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import ClassVar, TypeVar

from .base import (
    SYNC_MODES,
    KeyedRequest,
    SeqTaken,
    SessionMissing,
    SessionRecord,
    StoredStep,
    StoreError,
)
from .sql import COLUMNS, SQLStore

__all__ = ["SYNC_MODES", "SQLiteStore"]

SYNCHRONOUS = {"normal": "NORMAL", "full": "FULL"}
# How long a call waits for a lock held by a connection outside the service (a
# backup, an operator's sqlite3): sqlite3.connect's default.
BUSY_TIMEOUT_MS = 5000

T = TypeVar("T")


def _tenants(db: sqlite3.Connection) -> None:
    """Schema 1, the one main had before versions: sessions with a tenant, and steps.

    A file from before tenants gets the column: its sessions become the open
    service's (""). A file that has all of it is left as it is.
    """
    db.execute("CREATE TABLE IF NOT EXISTS sessions (id TEXT PRIMARY KEY, name TEXT, settings TEXT NOT NULL, "
               "created_at REAL NOT NULL, tenant TEXT NOT NULL DEFAULT '')")
    if "tenant" not in {row[1] for row in db.execute("PRAGMA table_info(sessions)")}:
        db.execute("ALTER TABLE sessions ADD COLUMN tenant TEXT NOT NULL DEFAULT ''")
    db.execute("CREATE TABLE IF NOT EXISTS steps (session_id TEXT NOT NULL REFERENCES sessions(id) ON DELETE CASCADE, "
               "seq INTEGER NOT NULL, body TEXT NOT NULL, PRIMARY KEY (session_id, seq)) WITHOUT ROWID")
    db.execute("CREATE INDEX IF NOT EXISTS sessions_by_tenant ON sessions (tenant, created_at, id)")


def _keys_and_snapshots(db: sqlite3.Connection) -> None:
    """Schema 2: idempotency keys and engine snapshots, both deleted with their session."""
    db.execute("CREATE TABLE requests (tenant TEXT NOT NULL, key TEXT NOT NULL, "
               "session_id TEXT NOT NULL REFERENCES sessions(id) ON DELETE CASCADE, first_seq INTEGER, "
               "count INTEGER NOT NULL, PRIMARY KEY (tenant, key)) WITHOUT ROWID")
    db.execute("CREATE INDEX requests_by_session ON requests (session_id)")  # for the cascade
    db.execute("CREATE TABLE snapshots (session_id TEXT PRIMARY KEY REFERENCES sessions(id) ON DELETE CASCADE, "
               "seq INTEGER NOT NULL, version TEXT NOT NULL, blob BLOB NOT NULL)")


def _resolved(db: sqlite3.Connection) -> None:
    """Schema 3: beside each step as sent, what the engine decided about it; NULL (every older step): nothing."""
    db.execute("ALTER TABLE steps ADD COLUMN resolved TEXT")


# MIGRATIONS[v] takes a file at schema version v to v + 1; PRAGMA user_version holds v.
MIGRATIONS: list[Callable[[sqlite3.Connection], None]] = [_tenants, _keys_and_snapshots, _resolved]
SCHEMA_VERSION = len(MIGRATIONS)


class _ProcessLock:
    """An exclusive ``flock`` on ``<db>.lock``, shared by the stores of this process on that file."""

    _held: ClassVar[dict[Path, tuple[int, int]]] = {}  # lock file -> (descriptor, stores holding it)
    _guard: ClassVar[threading.Lock] = threading.Lock()

    def __init__(self, database: Path) -> None:
        self.path = database.with_name(database.name + ".lock").resolve()
        with self._guard:
            fd, holders = self._held.get(self.path, (-1, 0))
            if not holders:
                fd = self._acquire()
            self._held[self.path] = (fd, holders + 1)

    def _acquire(self) -> int:
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 32, 0).decode(errors="replace").strip() or "unknown"
            os.close(fd)
            raise StoreError(
                f"{self.path.with_suffix('')} is in use by another slam-service (pid {holder}, "
                f"holding {self.path}); one process per SQLite file: stop it, or run replicas on PostgreSQL"
            ) from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        return fd

    def release(self) -> None:
        with self._guard:
            fd, holders = self._held.pop(self.path)
            if holders > 1:
                self._held[self.path] = (fd, holders - 1)
            else:
                os.close(fd)  # the kernel drops the flock with the last descriptor


class SQLiteStore(SQLStore):
    """One connection shared by the service's threads, one statement at a time.

    SQLite lets one writer in at a time anyway; a lock around a single
    connection makes that explicit and keeps every commit short.
    """

    MISSING_SESSION = sqlite3.IntegrityError

    exclusive = True

    def __init__(self, path: str | Path, sync: str = "normal") -> None:
        if sync not in SYNC_MODES:
            raise ValueError(f"sync must be one of {', '.join(SYNC_MODES)}, got {sync!r}")
        self.path = Path(path)
        self.sync = sync
        self._lock = threading.Lock()
        self._closed = False
        try:
            self._process_lock = _ProcessLock(self.path)
        except OSError as error:
            raise StoreError(f"cannot open {self.path}: {error}") from error
        try:
            self._db = sqlite3.connect(self.path, isolation_level=None, check_same_thread=False)
            self._db.execute("PRAGMA journal_mode=WAL")
            self._db.execute(f"PRAGMA synchronous={SYNCHRONOUS[sync]}")
            self._db.execute("PRAGMA foreign_keys=ON")
            self._db.execute(f"PRAGMA busy_timeout={BUSY_TIMEOUT_MS}")
            self._migrate()
        except sqlite3.Error as error:
            self._process_lock.release()
            raise StoreError(f"cannot open {self.path}: {error}") from error
        except StoreError:
            self._process_lock.release()
            raise

    def _migrate(self) -> None:
        version = self._db.execute("PRAGMA user_version").fetchone()[0]
        if version > SCHEMA_VERSION:
            raise StoreError(
                f"cannot open {self.path}: its schema is version {version}, made by a newer slam-service "
                f"(this one knows up to {SCHEMA_VERSION})"
            )
        if version == SCHEMA_VERSION:
            return
        self._db.execute("BEGIN IMMEDIATE")  # DDL is transactional in SQLite: all the steps or none
        try:
            for migrate in MIGRATIONS[version:]:
                migrate(self._db)
            self._db.execute(f"PRAGMA user_version={SCHEMA_VERSION}")
            self._db.execute("COMMIT")
        except BaseException:
            if self._db.in_transaction:
                self._db.execute("ROLLBACK")
            raise

    def _run(self, work: Callable[[sqlite3.Connection], T]) -> T:
        """``work(db)`` under the connection's lock; SQLite's errors as StoreError, IntegrityError as is."""
        with self._lock:
            try:
                return work(self._db)
            except sqlite3.IntegrityError:
                raise
            except sqlite3.Error as error:
                raise StoreError(f"{self.path}: {error}") from error

    def _transaction(self, work: Callable[[sqlite3.Connection], T]) -> T:
        """``work(db)`` in one write transaction: all of it or none."""

        def atomically(db: sqlite3.Connection) -> T:
            db.execute("BEGIN IMMEDIATE")
            try:
                result = work(db)
                db.execute("COMMIT")
            except BaseException:
                if db.in_transaction:  # SQLite may have rolled it back itself (a full disk)
                    db.execute("ROLLBACK")
                raise
            return result

        return self._run(atomically)

    def create_session(self, record: SessionRecord, idempotency_key: str | None = None) -> KeyedRequest | None:
        row = (record.id, record.name, record.settings, record.created_at, record.tenant)
        insert = f"INSERT INTO sessions ({COLUMNS}) VALUES (?, ?, ?, ?, ?)"
        key = idempotency_key

        def create(db: sqlite3.Connection) -> KeyedRequest | None:
            earlier = self._find(db, record.tenant, key) if key is not None else None
            if earlier is None:
                db.execute(insert, row)
                if key is not None:
                    db.execute(
                        "INSERT INTO requests (tenant, key, session_id, first_seq, count) VALUES (?, ?, ?, NULL, 0)",
                        (record.tenant, key, record.id),
                    )
            return earlier

        try:
            return (self._run if key is None else self._transaction)(create)
        except sqlite3.IntegrityError:
            raise ValueError(f"a session {record.id!r} exists already") from None

    def append_steps(
        self, session_id: str, first_seq: int, steps: Sequence[StoredStep], idempotency_key: str | None = None
    ) -> KeyedRequest | None:
        if first_seq < 0 or not steps:
            raise ValueError(f"append_steps needs first_seq >= 0 and a step, got {first_seq} and {len(steps)}")
        rows = [(session_id, first_seq + i, body, resolved) for i, (body, resolved) in enumerate(steps)]
        key = idempotency_key

        def insert(db: sqlite3.Connection) -> None:
            # The first step only after step first_seq - 1 (no gap), and only into a session (the foreign key).
            try:
                placed = db.execute(INSERT_AFTER, (*rows[0], first_seq, session_id, first_seq - 1)).rowcount
                db.executemany("INSERT INTO steps (session_id, seq, body, resolved) VALUES (?, ?, ?, ?)", rows[1:])
            except sqlite3.IntegrityError as error:
                if "FOREIGN KEY" in str(error):
                    raise SessionMissing(session_id) from None
                raise SeqTaken(session_id, first_seq) from None
            if not placed:
                self._require(db, session_id)
                raise ValueError(f"session {session_id}: step {first_seq - 1} is not stored, so {first_seq} cannot be")

        def append_keyed(db: sqlite3.Connection) -> KeyedRequest | None:
            tenant = self._require(db, session_id)
            earlier = self._find(db, tenant, key) if key is not None else None
            if earlier is None:
                insert(db)
                db.execute(
                    "INSERT INTO requests (tenant, key, session_id, first_seq, count) VALUES (?, ?, ?, ?, ?)",
                    (tenant, key, session_id, first_seq, len(steps)),
                )
            return earlier

        if key is not None:
            return self._transaction(append_keyed)
        # One step is one statement, a transaction of its own: no BEGIN and COMMIT to pay for.
        (self._run if len(rows) == 1 else self._transaction)(insert)
        return None

    def close(self) -> None:
        with self._lock:
            if self._closed:
                return
            self._closed = True
            self._db.close()
        self._process_lock.release()


INSERT_AFTER = (
    "INSERT INTO steps (session_id, seq, body, resolved) SELECT ?, ?, ?, ? "
    "WHERE ? = 0 OR EXISTS (SELECT 1 FROM steps WHERE session_id = ? AND seq = ?)"
)
