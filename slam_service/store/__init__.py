"""Where sessions and their steps are kept: an interface, SQLite for one process, PostgreSQL for replicas."""

from __future__ import annotations

from pathlib import Path

from .base import (
    SYNC_MODES,
    KeyedRequest,
    SeqTaken,
    SessionMissing,
    SessionRecord,
    Snapshot,
    Store,
    StoredStep,
    StoreError,
)
from .sqlite import SQLiteStore

POSTGRES_SCHEMES = ("postgresql://", "postgres://")


def open_store(target: str | Path, sync: str = "normal") -> Store:
    """The store at ``target``: a ``postgresql://`` URL, else the path of a SQLite file."""
    if str(target).startswith(POSTGRES_SCHEMES):
        from .postgres import (
            PostgresStore,  # psycopg is loaded only by those who use it
        )

        return PostgresStore(str(target), sync)
    return SQLiteStore(target, sync)


__all__ = [
    "SYNC_MODES",
    "KeyedRequest",
    "SQLiteStore",
    "SeqTaken",
    "SessionMissing",
    "SessionRecord",
    "Snapshot",
    "Store",
    "StoreError",
    "StoredStep",
    "open_store",
]
