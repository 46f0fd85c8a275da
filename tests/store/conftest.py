"""Every store test runs against both backends: a SQLite file and a PostgreSQL database.

``store`` is an open store; ``target`` is where it is, so that a test can open
a second store on the same database with ``open_store(target)`` (for SQLite,
in this process: the process's lock is shared by its stores).
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

from slam_service.store import Store, open_store


@pytest.fixture(params=["sqlite", "postgres"])
def target(request: pytest.FixtureRequest, tmp_path: Path) -> str:
    if request.param == "sqlite":
        return str(tmp_path / "slam.db")
    return request.getfixturevalue("postgres_url")


@pytest.fixture
def store(target: str) -> Iterator[Store]:
    opened = open_store(target)
    yield opened
    opened.close()
