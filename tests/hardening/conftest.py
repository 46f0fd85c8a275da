"""The figures these tests measure (crashes survived, inputs tried, throughput), kept for the report.

Each is printed past pytest's capture, so it shows with or without ``-s``, and
merged into one JSON file (``SLAM_HARDENING_FIGURES``, default in the temp dir),
under a lock: the suite runs in several worker processes (pytest-xdist).
"""

from __future__ import annotations

import fcntl
import json
import os
import tempfile
from collections.abc import Callable
from pathlib import Path

import pytest

FIGURES = Path(os.environ.get("SLAM_HARDENING_FIGURES", Path(tempfile.gettempdir()) / "slam-hardening-figures.json"))


@pytest.fixture
def figure(capsys: pytest.CaptureFixture[str]) -> Callable[[str, object, str], None]:
    def record(name: str, value: object, line: str) -> None:
        with FIGURES.with_suffix(".lock").open("w") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)
            figures = json.loads(FIGURES.read_text()) if FIGURES.exists() else {}
            figures[name] = value
            FIGURES.write_text(json.dumps(figures, indent=1) + "\n")
        with capsys.disabled():
            print(f"\n[hardening] {line}", flush=True)

    return record
