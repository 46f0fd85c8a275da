"""Fixtures for every test folder: the app in this process, or a real ``slam-service`` process.

    def test_a_route(app):
        http = app().client()              # the app in process, a fresh temp SQLite file
        http.post("/sessions", json={})
        keyed = app(env={"SLAM_API_KEYS": "alice:s"})  # SLAM_* as the command reads them

    def test_a_crash(service):
        svc = service()                    # a real process on loopback, a fresh temp SQLite file
        httpx.post(f"{svc.url}/sessions", json={})
        svc.kill()                         # SIGKILL, a crash
        svc.restart()                      # same port, same file
        again = service(db_path=svc.db)    # a second process on that file (after killing the first)
        command = service(forked=False)    # the installed command itself, not a fork of a template

Use the app in process unless the test needs a process: a crash, kill -9, what
the command prints, a socket (body timeouts, connection limits), another
process's view of the file. ``module_app`` and ``module_service`` are the same,
one for the whole module, for tests that do not disturb one another (each with
its own sessions or tenant). Everything started is closed or killed at the end.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping, Sequence
from pathlib import Path

import pytest

from slam_service.api import create_app
from slam_service.config import Config
from slam_service.testing import InProcess, SlamService
from tests.pg import postgres_cluster, postgres_server, postgres_url  # noqa: F401  (fixtures, one server a run)

AppFactory = Callable[..., InProcess]
ServiceFactory = Callable[..., SlamService]


class Started:
    """The apps and servers a test (or a module) started, in ``where``; :meth:`close` ends them all."""

    def __init__(self, where: Path) -> None:
        self.where = where
        self.apps: list[InProcess] = []
        self.services: list[SlamService] = []

    def _db(self, db_path: str | Path | None, kind: str) -> str | Path:
        """``db_path`` (a file or a PostgreSQL URL), or a new file of its own (``app`` and ``service`` share a
        test's tmp_path)."""
        return db_path or self.where / f"{kind}-{len(self.apps) + len(self.services)}.db"

    def app(self, env: Mapping[str, str] | None = None, db_path: str | Path | None = None) -> InProcess:
        """The app as ``slam-service`` would build it from ``env`` (SLAM_* only, never the shell's)."""
        config = Config.from_env(dict(env or {}), db=str(self._db(db_path, "app")))
        served = InProcess(create_app(config))
        self.apps.append(served)
        return served

    def service(
        self,
        db_path: str | Path | None = None,
        env: Mapping[str, str] | None = None,
        args: Sequence[str] = (),
        forked: bool = True,
    ) -> SlamService:
        """A real process; forked from a template that imported the service once, unless ``forked=False``:
        then the installed command itself (for tests of the command: exit codes, signals, flags)."""
        svc = SlamService(self._db(db_path, "service"), env=env, args=args, forked=forked)
        self.services.append(svc)
        return svc

    def close(self) -> None:
        for served in self.apps:
            served.close()
        for svc in self.services:
            svc.kill()
            svc.log.unlink(missing_ok=True)


@pytest.fixture
def app(tmp_path: Path) -> Iterator[AppFactory]:
    started = Started(tmp_path)
    yield started.app
    started.close()


@pytest.fixture
def service(tmp_path: Path) -> Iterator[ServiceFactory]:
    started = Started(tmp_path)
    yield started.service
    started.close()


@pytest.fixture(scope="module")
def module_app(tmp_path_factory: pytest.TempPathFactory) -> Iterator[AppFactory]:
    started = Started(tmp_path_factory.mktemp("module-app"))
    yield started.app
    started.close()


@pytest.fixture(scope="module")
def module_service(tmp_path_factory: pytest.TempPathFactory) -> Iterator[ServiceFactory]:
    started = Started(tmp_path_factory.mktemp("module-service"))
    yield started.service
    started.close()
