"""Snapshots of an engine, so that rebuilding a long session replays only its tail.

The log of steps stays the truth. A snapshot is the engine after its first
``seq`` steps (and the newest pose as the last step returned it), pickled and
kept in the store beside the steps. Pickle keeps every float and every array's
bytes, so an engine restored from it continues bit for bit as the one pickled,
and replaying the tail gives exactly what an engine that never stopped answers.

A snapshot is read only by the code that wrote it: its version is a digest of
the engine's source and of the Python and NumPy that ran it, so any change to
either makes old snapshots ignored (and rebuilt from the log) rather than misread.

Pickle runs code when it loads, so a snapshot is only ever read from the
service's own database, which is as trusted as its code: whoever can write it
could rewrite every session's steps anyway.
"""

from __future__ import annotations

import hashlib
import pickle
import sys
from pathlib import Path

import numpy as np

from .engine import SLAM

ENGINE = Path(__file__).with_name("engine")


def _version() -> str:
    digest = hashlib.sha256(f"{sys.version_info[:2]} numpy {np.__version__}".encode())
    for source in sorted(ENGINE.rglob("*.py")):
        digest.update(source.relative_to(ENGINE).as_posix().encode())
        digest.update(source.read_bytes())
    return digest.hexdigest()[:32]


VERSION = _version()


def dump(slam: SLAM, pose: tuple[float, ...] | None) -> bytes | None:
    """The engine and its newest pose as bytes; None for an engine that cannot be pickled (it is replayed)."""
    try:
        return pickle.dumps((slam, pose), protocol=pickle.HIGHEST_PROTOCOL)
    except (TypeError, AttributeError, pickle.PicklingError):
        return None


def load(blob: bytes) -> tuple[SLAM, tuple[float, ...] | None]:
    slam, pose = pickle.loads(blob)
    return slam, pose
