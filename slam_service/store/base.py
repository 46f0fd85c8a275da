"""The storage interface the service needs, and nothing more.

A session is its settings plus an append-only list of steps; the estimate is
never stored, because the engine rebuilds it exactly by replaying the steps.
A step is kept as the service's normalized JSON text, opaque to the store, so a
backend for another database (PostgreSQL for several replicas) implements these
few methods and touches neither the engine nor the routes.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Sequence

from ..errors import StorageUnavailable


class StoreError(StorageUnavailable):
    """The database could not do what was asked (I/O error, locked, corrupt)."""


class StoreBusy(StoreError):
    """``append_steps(wait=False)`` could not commit at once; nothing was stored."""


class SeqTaken(StoreError):
    """Another writer already stored a step at this index: the caller's view is stale."""

    def __init__(self, session_id: str, seq: int) -> None:
        super().__init__(f"session {session_id}: step {seq} is already stored")
        self.session_id = session_id
        self.seq = seq


@dataclass(frozen=True)
class SessionRecord:
    id: str
    name: str | None
    settings: str  # the session's settings as JSON text, owned by the service
    created_at: float  # seconds since the epoch
    tenant: str = ""  # whose key created it; "" while the service runs without keys


class Store(ABC):
    """Sessions and their steps. Every write is durable when the call returns."""

    #: A commit is quick enough to make on the event loop (no fsync, no network
    #: round trip); otherwise the service commits from its thread pool.
    quick_commits: bool = False

    @abstractmethod
    def create_session(self, record: SessionRecord) -> None: ...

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
        """Remove the session and its steps; False if there was none."""

    @abstractmethod
    def append_steps(self, session_id: str, first_seq: int, steps: Sequence[str], *, wait: bool = True) -> None:
        """Store ``steps`` at ``first_seq``, ``first_seq + 1``, ... all or none.

        Raises :class:`SeqTaken` if one of those indices is already stored. With
        ``wait=False`` (a commit on the event loop) it raises :class:`StoreBusy`
        rather than wait for the database (another thread's commit, another
        process's lock).
        """

    @abstractmethod
    def get_step(self, session_id: str, seq: int) -> str | None: ...

    @abstractmethod
    def load_steps(self, session_id: str, stop: int | None = None) -> list[str]:
        """Steps ``0 .. stop - 1`` (all if ``stop`` is None), in order."""

    @abstractmethod
    def close(self) -> None: ...
