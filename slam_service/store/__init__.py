"""Where sessions and their steps are kept: an interface and its SQLite implementation."""

from .base import SeqTaken, SessionRecord, Store, StoreBusy, StoreError
from .sqlite import SQLiteStore

__all__ = ["SeqTaken", "SessionRecord", "SQLiteStore", "Store", "StoreBusy", "StoreError"]
