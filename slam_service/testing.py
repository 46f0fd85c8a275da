"""A real server process on loopback, for tests and benchmarks.

Started with port 0, it prints the address it bound (see :func:`cli.serve`);
this reads that line, waits for ``/healthz``, and can kill -9 and restart the
process on the same port and database.
"""

from __future__ import annotations

import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Mapping, Sequence

import httpx

ADDRESS = re.compile(r"serving on (http://\S+)")


def slam_service_command(db: str | Path, *extra: str) -> list[str]:
    """argv for the installed ``slam-service`` command next to this interpreter, on loopback."""
    script = Path(sys.executable).with_name("slam-service")
    found = str(script) if script.exists() else shutil.which("slam-service")
    command = [found] if found else [sys.executable, "-m", "slam_service.cli"]
    return [*command, "--host", "127.0.0.1", "--db", str(db), *extra]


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
        self.process: subprocess.Popen[bytes] | None = None
        # Output goes to a file, not a pipe: nobody has to keep reading it.
        handle, name = tempfile.mkstemp(prefix="slam-server-", suffix=".log")
        os.close(handle)
        self.log = Path(name)
        self.start()

    def start(self) -> None:
        """Start (on the previous port, if there was one) and wait until it answers."""
        with self.log.open("ab") as log:
            start = log.tell()
            self.process = subprocess.Popen(
                [*self.argv, "--port", str(self.port)], stdout=log, stderr=subprocess.STDOUT, env=self.env
            )
        deadline = time.monotonic() + self.timeout
        self.url = self._read_address(start, deadline)
        self.port = int(self.url.rsplit(":", 1)[1])
        self._wait_healthy(deadline)

    def output(self, start: int = 0) -> str:
        """What the server printed (every run of it, from byte ``start``)."""
        return self.log.read_bytes()[start:].decode(errors="replace")

    def _read_address(self, start: int, deadline: float) -> str:
        while time.monotonic() < deadline and self.running:
            match = ADDRESS.search(self.output(start))
            if match:
                return match.group(1)
            time.sleep(0.02)
        self.kill()
        raise RuntimeError(f"{self.argv[0]} did not start:\n{self.output(start)}")

    def _wait_healthy(self, deadline: float) -> None:
        while True:
            try:
                if httpx.get(f"{self.url}/healthz", timeout=1.0).status_code == 200:
                    return
            except httpx.TransportError:
                pass
            if time.monotonic() > deadline or self.process.poll() is not None:  # type: ignore[union-attr]
                self.kill()
                raise RuntimeError(f"{self.url} did not become healthy:\n{self.output()}")
            time.sleep(0.02)

    @property
    def running(self) -> bool:
        return self.process is not None and self.process.poll() is None

    def kill(self) -> None:
        """SIGKILL: a crash, with no chance to clean up."""
        self._signal(signal.SIGKILL)

    def stop(self) -> int | None:
        """SIGTERM, as a service manager stops it; returns the exit code."""
        return self._signal(signal.SIGTERM)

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
    """``slam-service`` on loopback with its SQLite file at ``db``."""

    def __init__(self, db: str | Path, *, env: Mapping[str, str] | None = None, args: Sequence[str] = ()) -> None:
        self.db = Path(db)
        super().__init__(slam_service_command(self.db, *args), env=env)
