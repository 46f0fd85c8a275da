"""Where the shared data sets are: ``$SLAM_DATA``, else ``shared/data`` beside the checkout
(as CI lays it out), else ``/work/shared/data`` (a worktree on the development machine)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def data_dir() -> Path | None:
    candidates = [os.environ.get("SLAM_DATA"), ROOT.parent / "shared" / "data", "/work/shared/data"]
    return next((Path(c) for c in candidates if c and Path(c).is_dir()), None)


@pytest.fixture
def shared_data() -> Path:
    found = data_dir()
    if found is None:
        pytest.skip("no shared data (set SLAM_DATA, or put shared/data beside the checkout)")
    return found
