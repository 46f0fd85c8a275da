"""The storage interface the service needs, and nothing more.

A session is its settings plus an append-only list of steps; the estimate is
never stored, because the engine rebuilds it exactly by replaying the steps (a
snapshot of the engine only shortens that replay). A step is kept as the
service's normalized JSON texts, opaque to the store: what the client sent, and
beside it what the engine decided about it (:class:`StoredStep`). So each
backend (SQLite for one process, PostgreSQL for any number of replicas)
implements these few methods and touches neither the engine nor the routes.

Every method blocks until the database has answered and is safe to call from
any thread; which thread calls it is the session layer's business. Three
outcomes besides success, each with one meaning for the caller:

- :class:`StoreError`: the database could not be reached or written (server
  down, disk full, a timeout). Nothing is known to be changed; the same call
  may succeed later (the service answers 503 with Retry-After).
- :class:`SeqTaken`: a step index is stored already, by this writer's earlier
  attempt or by another writer; the caller's view of the session is stale.
- :class:`SessionMissing`: the session does not exist (never did, or another
  process deleted it); no retry will change that (the service answers 404).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

from ..errors import SessionNotFound, StorageUnavailable

# The durability asked of a commit: "normal" survives a crash of the service,
# "full" a power cut too (where the backend has the choice; see each backend).
SYNC_MODES = ("normal", "full")


class StoreError(StorageUnavailable):
    """The database could not do what was asked (unreachable, I/O error, timeout); try again later."""


class SeqTaken(Exception):
    """Another writer already stored a step at this index: the caller's view is stale."""

    def __init__(self, session_id: str, seq: int) -> None:
        super().__init__(f"session {session_id}: step {seq} is already stored")
        self.session_id = session_id
        self.seq = seq


class SessionMissing(SessionNotFound):
    """There is no such session (perhaps deleted by another process): a retry cannot succeed."""


@dataclass(frozen=True)
class SessionRecord:
    id: str
    name: str | None
    settings: str  # the session's settings as JSON text, owned by the service
    created_at: float  # seconds since the epoch
    tenant: str = ""  # whose key created it; "" while the service runs without keys


@dataclass(frozen=True)
class KeyedRequest:
    """What the first request with an ``Idempotency-Key`` made, kept with the session.

    A session's creation has ``first_seq`` None and ``count`` 0; a ``/data``
    request stored steps ``first_seq .. first_seq + count - 1`` of the session,
    from which the service answers the first answer again by replay.
    """

    session_id: str
    first_seq: int | None
    count: int


class StoredStep(NamedTuple):
    """A step as committed: the client's step as text, and what the engine decided about it as text.

    ``resolved`` None: nothing was decided, the step applies as sent (and every step stored before
    decisions were kept reads so).
    """

    body: str
    resolved: str | None = None


class Snapshot(NamedTuple):
    """The engine after steps ``0 .. seq - 1``, as bytes the service wrote; replay resumes at ``seq``."""

    seq: int
    version: str  # the service's name for the blob's format: a snapshot of another version is not read
    blob: bytes


class Store(ABC):
    """Sessions, their steps, keyed requests and snapshots. Every write is durable when the call returns."""

    #: True when this store is the only writer of its database (SQLite: a lock
    #: file keeps other processes out), so an engine built from it stays current
    #: without asking again. False (PostgreSQL): other replicas may append or
    #: delete at any time, so the caller checks ``count_steps`` before it answers.
    exclusive: bool = True

    @abstractmethod
    def create_session(self, record: SessionRecord, idempotency_key: str | None = None) -> KeyedRequest | None:
        """Store a new session; None when it was stored.

        With an ``idempotency_key`` that ``record.tenant`` has used before, it
        stores nothing and returns what that first request made (the caller
        compares ``session_id`` and ``first_seq`` with its own request). The key
        is stored in the same transaction as the session, and deleted with it.
        """

    @abstractmethod
    def get_session(self, session_id: str) -> SessionRecord | None: ...

    @abstractmethod
    def list_sessions(self, tenant: str) -> list[SessionRecord]:
        """The tenant's sessions, oldest first."""

    @abstractmethod
    def count_sessions(self, tenant: str | None = None) -> int:
        """How many sessions the tenant has (None: all tenants)."""

    @abstractmethod
    def delete_session(self, session_id: str) -> bool:
        """Remove the session, its steps, keys and snapshot; False if there was none."""

    @abstractmethod
    def find_request(self, tenant: str, idempotency_key: str) -> KeyedRequest | None:
        """What the tenant's request with this key made, if one did (so a retry skips the limits)."""

    @abstractmethod
    def append_steps(
        self, session_id: str, first_seq: int, steps: Sequence[StoredStep], idempotency_key: str | None = None
    ) -> KeyedRequest | None:
        """Store ``steps`` at ``first_seq``, ``first_seq + 1``, ... all or none; None when stored.

        Raises :class:`SeqTaken` if one of those indices is already stored,
        :class:`SessionMissing` if the session is not there, and ValueError for
        no steps or a gap (step ``first_seq - 1`` not stored: a session's steps
        are always ``0 .. n - 1``). With an
        ``idempotency_key`` that the session's tenant has used before, it stores
        nothing and returns what that first request made (checked before the
        indices: a retry is not a conflict); else the key is stored with the steps.
        """

    @abstractmethod
    def get_step(self, session_id: str, seq: int) -> StoredStep | None:
        """Step ``seq``, None if it is not stored yet; :class:`SessionMissing` without the session."""

    @abstractmethod
    def load_steps(self, session_id: str, start: int = 0, stop: int | None = None) -> list[StoredStep]:
        """Steps ``start .. stop - 1`` (to the last if ``stop`` is None), in order.

        :class:`SessionMissing` without the session, so that one call both
        catches an engine up and finds a session deleted elsewhere.
        """

    @abstractmethod
    def count_steps(self, session_id: str) -> int:
        """How many steps are stored (the next seq); :class:`SessionMissing` without the session."""

    @abstractmethod
    def put_snapshot(self, session_id: str, seq: int, version: str, blob: bytes) -> None:
        """Keep ``blob`` as the session's snapshot after ``seq`` steps (one a session).

        It replaces the one kept unless that one is of the same ``version`` and
        later (two replicas racing keep the later). :class:`SessionMissing`
        without the session.
        """

    @abstractmethod
    def latest_snapshot(self, session_id: str) -> Snapshot | None:
        """The snapshot kept for the session, None if there is none (or no session)."""

    @abstractmethod
    def ping(self) -> None:
        """Ask the database a trivial question; :class:`StoreError` if it does not answer (readiness)."""

    @abstractmethod
    def close(self) -> None: ...
