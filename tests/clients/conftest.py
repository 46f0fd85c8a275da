"""The data sets that ship with the project, in ``data/`` at the repository's root."""

from __future__ import annotations

from pathlib import Path

import pytest

DATA = Path(__file__).resolve().parents[2] / "data"


@pytest.fixture
def shared_data() -> Path:
    return DATA
