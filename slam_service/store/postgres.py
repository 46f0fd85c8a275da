"""The store in PostgreSQL, for any number of replicas of the service on one database.

Replicas share nothing but the database, so the database arbitrates: the
primary key (session, seq) lets exactly one writer store a step at an index and
the others get :class:`SeqTaken`; the foreign key from steps, keys and
snapshots to their session makes a step for a session deleted by another
replica a :class:`SessionMissing`, and the delete cascade removes them with it.

Every commit waits for the server's WAL flush (``synchronous_commit=on``,
whatever the server's default), so a crash of the server loses nothing
acknowledged; ``sync`` changes nothing here, as the server's own ``fsync``
settings decide about power cuts.

A lost connection or a server that is down is a :class:`StoreError` (the service
answers 503): every wait is bounded (connecting, waiting for a pooled
connection, a statement, an unanswered TCP send, and a whole call by
:mod:`.deadline` for a peer that acknowledges but never answers); while the server is found
down, calls fail at once, and the first connection that succeeds again brings a
fresh pool, so the store works again a moment after the server is back.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Sequence
from typing import Any, TypeVar

import psycopg
from psycopg import errors
from psycopg_pool import ConnectionPool, PoolTimeout

from .base import (
    SYNC_MODES,
    KeyedRequest,
    SeqTaken,
    SessionMissing,
    SessionRecord,
    StoredStep,
    StoreError,
)
from .deadline import Deadlines
from .sql import COLUMNS, SQLStore

T = TypeVar("T")

# The schema, one entry a version: SCHEMA[v] takes a database at version v to v + 1.
SCHEMA = [
    """
    CREATE TABLE sessions (
        id text PRIMARY KEY,
        name text,
        settings text NOT NULL,
        created_at double precision NOT NULL,
        tenant text NOT NULL DEFAULT ''
    );
    CREATE INDEX sessions_by_tenant ON sessions (tenant, created_at, id);
    CREATE TABLE steps (
        session_id text NOT NULL REFERENCES sessions (id) ON DELETE CASCADE,
        seq integer NOT NULL,
        body text NOT NULL,
        PRIMARY KEY (session_id, seq)
    );
    CREATE TABLE requests (
        tenant text NOT NULL,
        key text NOT NULL,
        session_id text NOT NULL REFERENCES sessions (id) ON DELETE CASCADE,
        first_seq integer,
        count integer NOT NULL,
        PRIMARY KEY (tenant, key)
    );
    CREATE INDEX requests_by_session ON requests (session_id);
    CREATE TABLE snapshots (
        session_id text PRIMARY KEY REFERENCES sessions (id) ON DELETE CASCADE,
        seq integer NOT NULL,
        version text NOT NULL,
        blob bytea NOT NULL
    );
    """,
    # beside each step as sent, what the engine decided about it; NULL (every older step): nothing
    "ALTER TABLE steps ADD COLUMN resolved text;",
]
SCHEMA_VERSION = len(SCHEMA)
# Replicas starting together take turns at the schema (any constant both agree on).
MIGRATION_LOCK = 0x534C414D  # "SLAM"

# Steps are stored by one statement, a transaction of its own (one round trip), in one of four forms:
# one step (a POST .../steps) or many, with an idempotency key or without. The first step goes only
# after step first_seq - 1 (no gap); the foreign key refuses a missing session.
AFTER_PREVIOUS = (
    "(%(first)s::integer = 0"
    " OR EXISTS (SELECT 1 FROM steps WHERE session_id = %(session)s AND seq = %(first)s::integer - 1))"
)
ROWS = {
    True: "SELECT %(session)s, %(first)s, %(body)s, %(resolved)s",  # one step, without unnest's cost (a third)
    False: "SELECT %(session)s, %(first)s::integer + t.n - 1, t.body, t.resolved"
    " FROM unnest(%(bodies)s::text[], %(resolved)s::text[]) WITH ORDINALITY AS t (body, resolved, n)",
}
# With a key, the key is claimed first, in the same statement: a second replica with the same key
# waits for the first's commit, then claims nothing and stores nothing.
CLAIM = (
    "WITH claim AS (INSERT INTO requests (tenant, key, session_id, first_seq, count)"
    " SELECT tenant, %(key)s, id, %(first)s, %(count)s FROM sessions WHERE id = %(session)s AND "
    + AFTER_PREVIOUS
    + " ON CONFLICT (tenant, key) DO NOTHING RETURNING 1) "
)
INSERT_STEPS = {
    (one, keyed): (CLAIM if keyed else "")
    + f"INSERT INTO steps (session_id, seq, body, resolved) {rows} WHERE "
    + ("EXISTS (SELECT 1 FROM claim)" if keyed else AFTER_PREVIOUS)
    for one, rows in ROWS.items()
    for keyed in (False, True)
}
# Why a keyed insert stored nothing: no session (no row), the key's earlier request, or a gap.
WHY_NOT_STORED = (
    "SELECT r.session_id, r.first_seq, r.count, " + AFTER_PREVIOUS + " FROM sessions s"
    " LEFT JOIN requests r ON r.tenant = s.tenant AND r.key = %(key)s WHERE s.id = %(session)s"
)


class PostgresStore(SQLStore):
    PARAM = "%s"
    MISSING_SESSION = errors.ForeignKeyViolation

    """A pool of connections to one PostgreSQL database, shared by the service's threads."""

    exclusive = False

    def __init__(
        self,
        url: str,
        sync: str = "normal",
        *,
        pool_size: int = 8,
        timeout: float = 5.0,
        statement_timeout: float = 10.0,
    ) -> None:
        """``timeout``: seconds to connect or to wait for a pooled connection; ``statement_timeout``: a statement."""
        if sync not in SYNC_MODES:
            raise ValueError(f"sync must be one of {', '.join(SYNC_MODES)}, got {sync!r}")
        self.url = url
        self.sync = sync
        self._pool_size = pool_size
        self._timeout = timeout
        self._statement_ms = round(statement_timeout * 1000)
        self._connect_options: dict[str, Any] = {
            "autocommit": True,  # a statement is its own transaction unless we open one
            "connect_timeout": max(2, round(timeout)),  # libpq takes whole seconds, at least 2
            # An unacknowledged send (a cut cable) fails after this many ms rather than TCP's ~15 min,
            # and an idle connection is probed, so a dead peer is found.
            "tcp_user_timeout": self._statement_ms,
            "keepalives": 1,
            "keepalives_idle": 10,
            "keepalives_interval": 2,
            "keepalives_count": 3,
        }
        self._deadlines = Deadlines(2 * statement_timeout)  # a call is at most two statements
        self._probe = threading.Lock()
        self._down: psycopg.Error | None = None  # why the server is unreachable, while it is
        try:
            # One connection first, for the schema and for a precise error (the pool's would be a timeout).
            with psycopg.connect(url, **self._connect_options) as conn:
                self._configure(conn)
                self._migrate(conn)
        except psycopg.Error as error:
            self._deadlines.close()
            raise StoreError(f"cannot open {self._where()}: {error}") from error
        except BaseException:
            self._deadlines.close()
            raise
        self._pool = self._open_pool()

    def _open_pool(self) -> ConnectionPool:
        pool: ConnectionPool = ConnectionPool(
            self.url,
            min_size=1,
            max_size=self._pool_size,
            timeout=self._timeout,
            open=False,
            name="slam-store",
            configure=self._configure,
            kwargs=self._connect_options,
        )
        pool.open(wait=False)
        return pool

    def _where(self) -> str:
        """The database's address without a password."""
        info = psycopg.conninfo.conninfo_to_dict(self.url)
        where = f"{info.get('host', '')}:{info.get('port', '')}/{info.get('dbname', '')}"
        return f"postgresql://{info.get('user', '')}@{where}"

    def _configure(self, conn: psycopg.Connection) -> None:
        conn.execute(f"SET statement_timeout = {self._statement_ms}")
        conn.execute("SET synchronous_commit = on")

    def _migrate(self, conn: psycopg.Connection) -> None:
        with conn.transaction():
            conn.execute("SELECT pg_advisory_xact_lock(%s)", (MIGRATION_LOCK,))
            conn.execute("CREATE TABLE IF NOT EXISTS slam_schema (version integer NOT NULL)")
            row = conn.execute("SELECT version FROM slam_schema").fetchone()
            version = row[0] if row else 0
            if version > SCHEMA_VERSION:
                raise StoreError(
                    f"cannot open {self._where()}: its schema is version {version}, made by a newer "
                    f"slam-service (this one knows up to {SCHEMA_VERSION})"
                )
            for script in SCHEMA[version:]:
                conn.execute(script)
            if row is None:
                conn.execute("INSERT INTO slam_schema (version) VALUES (%s)", (SCHEMA_VERSION,))
            elif version < SCHEMA_VERSION:
                conn.execute("UPDATE slam_schema SET version = %s", (SCHEMA_VERSION,))

    def _run(self, work: Callable[[psycopg.Connection], T]) -> T:
        """``work(conn)`` on a pooled connection; the database's failures as StoreError.

        Integrity errors go to the caller, which knows what they mean.
        """
        pool = self._reachable_pool()
        try:
            with pool.connection() as conn:
                call = self._deadlines.start(conn.fileno())
                try:
                    return work(conn)
                finally:
                    self._deadlines.end(call)
        except psycopg.IntegrityError:
            raise
        except psycopg.Error as error:
            # No SQLSTATE: the connection itself failed, or none could be had (a statement
            # timeout, a full disk and the like have one, and leave the server reachable).
            # No connection while other calls hold theirs is a pool too small for the load, not an outage.
            if error.sqlstate is None and not (isinstance(error, PoolTimeout) and self._deadlines.in_flight()):
                self._down = error
            raise StoreError(f"{self._where()}: {error}") from error

    def _reachable_pool(self) -> ConnectionPool:
        """The pool, unless the server was found unreachable and is still.

        While it is, one caller at a time tries to connect and the others fail at
        once, rather than each wait for the pool's timeout. When a try succeeds, a new pool takes
        over: the old one holds connections to a server that went away, and its
        own reconnection backs off for ever longer after a long outage.
        """
        down = self._down
        if down is None:
            return self._pool
        if not self._probe.acquire(blocking=False):
            raise StoreError(f"{self._where()} is unreachable: {down}") from down
        try:
            if self._down is None:  # another caller's probe brought it back meanwhile
                return self._pool
            try:
                psycopg.connect(self.url, **self._connect_options).close()
            except psycopg.Error as error:
                self._down = error
                raise StoreError(f"{self._where()} is unreachable: {error}") from error
            old, self._pool = self._pool, self._open_pool()
            self._down = None
            threading.Thread(target=old.close, name="slam-store-old-pool", daemon=True).start()
            return self._pool
        finally:
            self._probe.release()

    def create_session(self, record: SessionRecord, idempotency_key: str | None = None) -> KeyedRequest | None:
        row: tuple[object, ...] = (record.id, record.name, record.settings, record.created_at, record.tenant)
        insert = f"INSERT INTO sessions ({COLUMNS}) VALUES (%s, %s, %s, %s, %s)"
        if idempotency_key is not None:  # the session and its key in one statement, so both or neither
            insert = (
                f"WITH made AS ({insert} RETURNING id) INSERT INTO requests (tenant, key, session_id, first_seq, count)"
                " SELECT %s, %s, id, NULL, 0 FROM made"
            )
            row = (*row, record.tenant, idempotency_key)
        try:
            self._run(lambda conn: conn.execute(insert, row))
            return None
        except errors.UniqueViolation as error:
            if idempotency_key is None or error.diag.constraint_name != "requests_pkey":
                raise ValueError(f"a session {record.id!r} exists already") from None
        # The key was used first, perhaps by another replica at this very moment (its insert held ours
        # until it committed); our statement was undone whole, so nothing of ours is stored.
        earlier = self.find_request(record.tenant, idempotency_key)
        if earlier is None:  # used, and its session deleted since: nobody holds the key now
            raise StoreError("an idempotency key's session was deleted during this request; send it again")
        return earlier

    def append_steps(
        self, session_id: str, first_seq: int, steps: Sequence[StoredStep], idempotency_key: str | None = None
    ) -> KeyedRequest | None:
        if first_seq < 0 or not steps:
            raise ValueError(f"append_steps needs first_seq >= 0 and a step, got {first_seq} and {len(steps)}")
        one = len(steps) == 1
        params: dict[str, object] = {"session": session_id, "first": first_seq, "key": idempotency_key,
                                     "count": len(steps)}
        if one:
            params.update(body=steps[0].body, resolved=steps[0].resolved)
        else:
            params.update(bodies=[s.body for s in steps], resolved=[s.resolved for s in steps])

        def append(conn: psycopg.Connection) -> KeyedRequest | None:
            if conn.execute(INSERT_STEPS[one, idempotency_key is not None], params).rowcount:
                return None
            row = conn.execute(WHY_NOT_STORED, params).fetchone()
            if row is None:
                raise SessionMissing(session_id)
            earlier_session, earlier_first, earlier_count, after_previous = row
            if earlier_session is not None:
                return KeyedRequest(earlier_session, earlier_first, earlier_count)
            if not after_previous:
                raise ValueError(f"session {session_id}: step {first_seq - 1} is not stored, so {first_seq} cannot be")
            # The key's holder was deleted between the claim and this look: nobody holds it now.
            raise StoreError("an idempotency key's session was deleted during this request; send it again")

        try:
            return self._run(append)
        except errors.UniqueViolation:
            raise SeqTaken(session_id, first_seq) from None
        except errors.ForeignKeyViolation:
            raise SessionMissing(session_id) from None

    def close(self) -> None:
        self._pool.close()
        self._deadlines.close()
