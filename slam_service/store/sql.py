"""What both SQL backends ask their database alike: the reads, and the checks they make.

The queries are written with ``?`` for a parameter; a backend whose driver
spells it otherwise (psycopg: ``%s``) sets :attr:`SQLStore.PARAM`. The writes,
where the two dialects and drivers differ (conflict handling, transactions,
the errors they raise), stay in each backend.
"""

from __future__ import annotations

from abc import abstractmethod
from collections.abc import Callable
from typing import Any, ClassVar, TypeVar

from .base import KeyedRequest, SessionMissing, SessionRecord, Snapshot, Store, StoredStep

COLUMNS = "id, name, settings, created_at, tenant"
LAST_SEQ = 2**31 - 1  # above any seq (PostgreSQL's integer): "to the end" for load_steps
T = TypeVar("T")
# One snapshot a session: a later one of the same version, or any of another version, replaces it.
UPSERT_SNAPSHOT = (
    "INSERT INTO snapshots (session_id, seq, version, blob) VALUES (?, ?, ?, ?) "
    "ON CONFLICT (session_id) DO UPDATE SET seq = excluded.seq, version = excluded.version, blob = excluded.blob "
    "WHERE snapshots.version <> excluded.version OR snapshots.seq <= excluded.seq"
)


class SQLStore(Store):
    PARAM: ClassVar[str] = "?"
    # what the driver raises when a row names a session that is not there (a foreign key)
    MISSING_SESSION: ClassVar[type[Exception]]

    @abstractmethod
    def _run(self, work: Callable[[Any], T]) -> T:
        """``work(connection)`` with the backend's locking, retries and errors."""

    def _sql(self, query: str) -> str:
        return query if self.PARAM == "?" else query.replace("?", self.PARAM)

    def _rows(self, query: str, params: tuple[object, ...] = ()) -> list[tuple[Any, ...]]:
        sql = self._sql(query)
        return self._run(lambda conn: conn.execute(sql, params).fetchall())

    def _find(self, conn: Any, tenant: str, key: str) -> KeyedRequest | None:
        query = "SELECT session_id, first_seq, count FROM requests WHERE tenant = ? AND key = ?"
        row = conn.execute(self._sql(query), (tenant, key)).fetchone()
        return KeyedRequest(*row) if row else None

    def _require(self, conn: Any, session_id: str) -> str:
        """The session's tenant; SessionMissing if there is no such session."""
        row = conn.execute(self._sql("SELECT tenant FROM sessions WHERE id = ?"), (session_id,)).fetchone()
        if row is None:
            raise SessionMissing(session_id)
        return row[0]

    def get_session(self, session_id: str) -> SessionRecord | None:
        rows = self._rows(f"SELECT {COLUMNS} FROM sessions WHERE id = ?", (session_id,))
        return SessionRecord(*rows[0]) if rows else None

    def list_sessions(self, tenant: str) -> list[SessionRecord]:
        rows = self._rows(f"SELECT {COLUMNS} FROM sessions WHERE tenant = ? ORDER BY created_at, id", (tenant,))
        return [SessionRecord(*row) for row in rows]

    def count_sessions(self, tenant: str | None = None) -> int:
        if tenant is None:
            return self._rows("SELECT count(*) FROM sessions")[0][0]
        return self._rows("SELECT count(*) FROM sessions WHERE tenant = ?", (tenant,))[0][0]

    def delete_session(self, session_id: str) -> bool:
        sql = self._sql("DELETE FROM sessions WHERE id = ?")  # its steps, keys and snapshot by cascade
        return self._run(lambda conn: conn.execute(sql, (session_id,)).rowcount) > 0

    def find_request(self, tenant: str, idempotency_key: str) -> KeyedRequest | None:
        return self._run(lambda conn: self._find(conn, tenant, idempotency_key))

    def get_step(self, session_id: str, seq: int) -> StoredStep | None:
        sql = self._sql("SELECT body, resolved FROM steps WHERE session_id = ? AND seq = ?")

        def get(conn: Any) -> StoredStep | None:
            row = conn.execute(sql, (session_id, seq)).fetchone()
            if row is None:  # not stored yet, or no such session at all
                self._require(conn, session_id)
                return None
            return StoredStep(*row)

        return self._run(get)

    def load_steps(self, session_id: str, start: int = 0, stop: int | None = None) -> list[StoredStep]:
        sql = self._sql("SELECT body, resolved FROM steps WHERE session_id = ? AND seq >= ? AND seq < ? ORDER BY seq")

        def load(conn: Any) -> list[StoredStep]:
            rows = conn.execute(sql, (session_id, start, LAST_SEQ if stop is None else stop)).fetchall()
            if not rows:  # an empty answer: is the session there at all?
                self._require(conn, session_id)
            return list(map(StoredStep._make, rows))

        return self._run(load)

    def count_steps(self, session_id: str) -> int:
        sql = self._sql("SELECT max(seq) FROM steps WHERE session_id = ?")

        def count(conn: Any) -> int:
            # Steps are 0 .. n - 1 without a gap (append_steps refuses one): the next seq is max + 1,
            # read from the end of the primary key rather than counted.
            last = conn.execute(sql, (session_id,)).fetchone()[0]
            if last is None:
                self._require(conn, session_id)
                return 0
            return last + 1

        return self._run(count)

    def latest_snapshot(self, session_id: str) -> Snapshot | None:
        rows = self._rows("SELECT seq, version, blob FROM snapshots WHERE session_id = ?", (session_id,))
        return Snapshot(rows[0][0], rows[0][1], bytes(rows[0][2])) if rows else None

    def put_snapshot(self, session_id: str, seq: int, version: str, blob: bytes) -> None:
        sql = self._sql(UPSERT_SNAPSHOT)
        try:
            self._run(lambda conn: conn.execute(sql, (session_id, seq, version, blob)))
        except self.MISSING_SESSION:
            raise SessionMissing(session_id) from None

    def ping(self) -> None:
        self._rows("SELECT 1")
