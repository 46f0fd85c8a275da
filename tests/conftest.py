"""Fixtures for every test folder: a real ``slam-service`` process on loopback.

    def test_something(service):
        svc = service()                 # a fresh temp SQLite file
        httpx.post(f"{svc.url}/sessions", json={})
        svc.kill()                      # SIGKILL, a crash
        svc.restart()                   # same port, same file
        again = service(db_path=svc.db) # a second process on that file (after killing the first)

``service(db_path=None, env=None, args=())`` returns a
:class:`slam_service.testing.SlamService` (``.url``, ``.db``, ``.kill()``,
``.stop()``, ``.restart()``, ``.output()``); every one started is killed at the end.
"""

from __future__ import annotations

from pathlib import Path
from typing import Callable, Iterator, Mapping, Sequence

import pytest

from slam_service.testing import SlamService

ServiceFactory = Callable[..., SlamService]


@pytest.fixture
def service(tmp_path: Path) -> Iterator[ServiceFactory]:
    started: list[SlamService] = []

    def start(
        db_path: str | Path | None = None,
        env: Mapping[str, str] | None = None,
        args: Sequence[str] = (),
    ) -> SlamService:
        db = db_path or tmp_path / f"slam-{len(started)}.db"
        svc = SlamService(db, env=env, args=args)
        started.append(svc)
        return svc

    yield start
    for svc in started:
        svc.kill()
        svc.log.unlink(missing_ok=True)
