"""The service for tests and benchmarks: in this process, or as a real server process on loopback.

:class:`InProcess` runs the app's lifespan on an event loop of its own and hands
out ``httpx.Client`` objects that reach it through ``httpx.ASGITransport``: no
socket, no process start, the very app and routes. What needs a real process
(a crash, kill -9, a socket's timeouts, the command line) uses
:class:`SlamService`: started with port 0, it prints the address it bound (see
:func:`cli.serve`); this reads that line, waits for ``/healthz``, and can kill -9
and restart the process on the same port and database. It runs the installed
command, or (``forked=True``) a fork of a process that imported it once.
"""

from __future__ import annotations

import asyncio
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Coroutine, Mapping, Sequence
from contextlib import AbstractAsyncContextManager
from io import BufferedWriter
from multiprocessing import get_context
from multiprocessing.context import ForkServerContext
from pathlib import Path
from typing import Any, Protocol, TypeVar

import httpx
from fastapi import FastAPI

T = TypeVar("T")

ADDRESS = re.compile(r"serving on (http://\S+)")


class InProcess:
    """``app`` served in this process: its lifespan entered on an event loop in a thread of its own.

    Requests from any thread run on that one loop, as under uvicorn, so the
    routes' async code, their thread-pool hops and the sessions' locks behave
    as they do in the server. Use as a context manager, or call :meth:`close`.
    """

    BASE_URL = "http://testserver"

    def __init__(self, app: FastAPI) -> None:
        self.app = app
        self._loop = asyncio.new_event_loop()
        self._thread = threading.Thread(target=self._loop.run_forever, name="in-process-app", daemon=True)
        self._thread.start()
        self._transport = httpx.ASGITransport(app=app)
        self._clients: list[httpx.Client] = []
        self._lifespan: AbstractAsyncContextManager[Any] = app.router.lifespan_context(app)
        try:
            self.run(self._lifespan.__aenter__())
        except BaseException:
            self._stop_loop()
            raise

    def run(self, work: Coroutine[Any, Any, T]) -> T:
        """Run ``work`` on the app's event loop and wait for its result."""
        return asyncio.run_coroutine_threadsafe(work, self._loop).result()

    def client(self, **options: Any) -> httpx.Client:
        """An ``httpx.Client`` for the app (``options`` as httpx takes them: headers, timeout, ...)."""
        client = httpx.Client(transport=_Bridge(self.run, self._transport), base_url=self.BASE_URL, **options)
        self._clients.append(client)
        return client

    def close(self) -> None:
        """Close every client it gave out, then leave the app's lifespan (the store closes)."""
        for client in self._clients:
            client.close()
        try:
            self.run(self._lifespan.__aexit__(None, None, None))
        finally:
            self._stop_loop()

    def _stop_loop(self) -> None:
        self._loop.call_soon_threadsafe(self._loop.stop)
        self._thread.join()
        self._loop.close()

    def __enter__(self) -> InProcess:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class _Bridge(httpx.BaseTransport):
    """A sync httpx transport that hands each request to the app's loop through ``httpx.ASGITransport``."""

    def __init__(self, run: Callable[[Coroutine[Any, Any, httpx.Response]], httpx.Response],
                 transport: httpx.ASGITransport) -> None:
        self.run = run
        self.transport = transport

    def handle_request(self, request: httpx.Request) -> httpx.Response:
        request.read()  # the body, streamed or not, as bytes that the loop can read back
        return self.run(self._send(request))

    async def _send(self, request: httpx.Request) -> httpx.Response:
        answer = await self.transport.handle_async_request(request)
        content = await answer.aread()
        return httpx.Response(answer.status_code, headers=answer.headers, content=content, request=request)


def slam_service_command(db: str | Path, *extra: str) -> list[str]:
    """argv for the installed ``slam-service`` command next to this interpreter, on loopback."""
    script = Path(sys.executable).with_name("slam-service")
    found = str(script) if script.exists() else shutil.which("slam-service")
    command = [found] if found else [sys.executable, "-m", "slam_service.cli"]
    return [*command, "--host", "127.0.0.1", "--db", str(db), *extra]


class Process(Protocol):
    """What :class:`ServerProcess` needs of a started process (as ``subprocess.Popen`` has it)."""

    def poll(self) -> int | None: ...

    def send_signal(self, sig: int) -> None: ...

    def wait(self, timeout: float | None = None) -> int: ...


class ServerProcess:
    """A server started from ``argv`` (which must accept ``--port N`` last)."""

    def __init__(
        self,
        argv: Sequence[str],
        *,
        env: Mapping[str, str] | None = None,
        timeout: float = 30.0,
    ) -> None:
        self.argv = list(argv)
        self.env = {**os.environ, **(env or {})}
        self.timeout = timeout
        self.port = 0
        self.url = ""
        self.process: Process | None = None
        # Output goes to a file, not a pipe: nobody has to keep reading it.
        handle, name = tempfile.mkstemp(prefix="slam-server-", suffix=".log")
        os.close(handle)
        self.log = Path(name)
        self.start()

    def start(self) -> None:
        """Start (on the previous port, if there was one) and wait until it answers."""
        with self.log.open("ab") as log:
            start = log.tell()
            self.process = self._launch([*self.argv, "--port", str(self.port)], log)
        deadline = time.monotonic() + self.timeout
        self.url = self._read_address(start, deadline)
        self.port = int(self.url.rsplit(":", 1)[1])
        self._wait_healthy(deadline)

    def _launch(self, argv: list[str], log: BufferedWriter) -> Process:
        """The process itself, its output into ``log``."""
        return subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT, env=self.env)

    def output(self, start: int = 0) -> str:
        """What the server printed (every run of it, from byte ``start``)."""
        return self.log.read_bytes()[start:].decode(errors="replace")

    def _read_address(self, start: int, deadline: float) -> str:
        while time.monotonic() < deadline and self.running:
            match = ADDRESS.search(self.output(start))
            if match:
                return match.group(1)
            time.sleep(0.01)
        self.kill()
        raise RuntimeError(f"{self.argv[0]} did not start:\n{self.output(start)}")

    def _wait_healthy(self, deadline: float) -> None:
        with httpx.Client(timeout=1.0) as http:  # one client: each new one loads the TLS certificates
            while True:
                try:
                    if http.get(f"{self.url}/healthz").status_code == 200:
                        return
                except httpx.TransportError:
                    pass
                if time.monotonic() > deadline or not self.running:
                    self.kill()
                    raise RuntimeError(f"{self.url} did not become healthy:\n{self.output()}")
                time.sleep(0.01)

    @property
    def running(self) -> bool:
        return self.process is not None and self.process.poll() is None

    def kill(self) -> None:
        """SIGKILL: a crash, with no chance to clean up."""
        self._signal(signal.SIGKILL)

    def stop(self) -> int | None:
        """SIGTERM, as a service manager stops it; returns the exit code."""
        return self._signal(signal.SIGTERM)

    def interrupt(self) -> int | None:
        """SIGINT, as Ctrl-C in a terminal; returns the exit code."""
        return self._signal(signal.SIGINT)

    def restart(self) -> None:
        if self.running:
            self.kill()
        self.start()

    def _signal(self, sig: int) -> int | None:
        if self.process is None:
            return None
        if self.process.poll() is None:
            self.process.send_signal(sig)
        return self.process.wait(timeout=self.timeout)


class SlamService(ServerProcess):
    """``slam-service`` on loopback with its SQLite file at ``db``.

    With ``forked``, each start is a fork of a process that imported the service
    once (``multiprocessing``'s fork server), which then runs the command's
    ``main`` as the installed script would: its own process, port, SQLite
    connection and output, killed by a real SIGKILL, but without a second of
    imports on every start and restart. Without it, the installed command itself.
    As with any multiprocessing fork server, a ``__main__`` run from a file is
    imported again in each child: ``python -m pytest`` and ``pytest`` are fine,
    a script needs its ``if __name__ == "__main__":`` guard, and stdin cannot be one.
    """

    def __init__(
        self,
        db: str | Path,
        *,
        env: Mapping[str, str] | None = None,
        args: Sequence[str] = (),
        forked: bool = False,
    ) -> None:
        self.db = db if "://" in str(db) else Path(db)  # a PostgreSQL URL stays text (a Path folds its //)
        self.forked = forked
        super().__init__(slam_service_command(self.db, *args), env=env)

    def _launch(self, argv: list[str], log: BufferedWriter) -> Process:
        if not self.forked:
            return super()._launch(argv, log)
        return _Forked(argv[argv.index("--host") :], self.env, log.name)  # the arguments after the program


def _fork_server() -> ForkServerContext:
    """The fork server's context, its template having imported the service (once a test process)."""
    context = get_context("forkserver")
    context.set_forkserver_preload(["slam_service.cli", "slam_service.testing"])
    return context


def _serve(args: list[str], env: dict[str, str], log: str) -> None:
    """In the forked process: the output into ``log``, the environment ``env``, then ``slam-service args``."""
    from . import cli

    handle = os.open(log, os.O_WRONLY | os.O_APPEND)
    os.dup2(handle, 1)
    os.dup2(handle, 2)
    os.close(handle)
    os.environ.clear()
    os.environ.update(env)
    sys.exit(cli.main(args))


class _Forked:
    """A forked ``slam-service`` with what :class:`ServerProcess` needs of a process."""

    def __init__(self, args: list[str], env: Mapping[str, str], log: str) -> None:
        self._process = _fork_server().Process(target=_serve, args=(args, dict(env), log), daemon=True)
        self._process.start()

    def poll(self) -> int | None:
        return self._process.exitcode

    def send_signal(self, sig: int) -> None:
        assert self._process.pid is not None
        os.kill(self._process.pid, sig)

    def wait(self, timeout: float | None = None) -> int:
        self._process.join(timeout)
        if self._process.exitcode is None:
            raise subprocess.TimeoutExpired(f"slam-service (pid {self._process.pid})", timeout or 0.0)
        return self._process.exitcode
