"""A throwaway PostgreSQL server for tests and benchmarks: ``initdb`` and ``pg_ctl`` in a temporary directory.

    with PostgresCluster() as cluster:         # a new cluster on a free loopback port
        url = cluster.create_database()        # a fresh, empty database in it
        ...
        cluster.stop("immediate")              # as a crash of the server would
        cluster.start()                        # same port, same data

It listens on 127.0.0.1 only, trusts local connections (nothing else can reach
it) and by default runs ``fsync=off``: a test kills the server's processes,
never the machine's power, and the WAL written to the kernel survives that
(``fsync=True`` for a benchmark of the real cost of a commit). As root
(CI), the server runs as the ``postgres`` user (made if missing), because
PostgreSQL refuses to run as root.
"""

from __future__ import annotations

import glob
import os
import pwd
import shutil
import socket
import subprocess
import tempfile
import uuid
from pathlib import Path
from types import TracebackType
from typing import Self
from urllib.parse import urlsplit, urlunsplit

USER = "postgres"
SEARCH = "/usr/lib/postgresql/*/bin"  # where Debian puts the server, off PATH


def server_binaries() -> Path | None:
    """The directory that holds ``initdb`` and ``pg_ctl``: on PATH, else Debian's newest; None if neither."""
    found = shutil.which("initdb")
    if found and shutil.which("pg_ctl"):
        return Path(found).parent
    versions = sorted(glob.glob(f"{SEARCH}/initdb"), key=lambda p: int(Path(p).parent.parent.name))
    return Path(versions[-1]).parent if versions else None


def _free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


class PostgresCluster:
    """A PostgreSQL cluster of its own; :meth:`close` stops it and removes its files."""

    def __init__(self, binaries: Path | None = None, *, fsync: bool = False) -> None:
        found = binaries or server_binaries()
        if found is None:
            raise FileNotFoundError(f"no PostgreSQL server: initdb and pg_ctl are neither on PATH nor in {SEARCH}")
        self.bin = found
        self.as_root = os.geteuid() == 0
        if self.as_root:
            _ensure_user()
        self.dir = Path(tempfile.mkdtemp(prefix="slam-pg-"))
        self.data = self.dir / "data"
        self.port = _free_port()
        self.log = self.dir / "server.log"
        if self.as_root:
            shutil.chown(self.dir, USER, USER)
        try:
            self._run("initdb", "-D", str(self.data), "-U", USER, "--auth=trust", "-E", "UTF8", "--no-sync")
            with open(self.data / "postgresql.conf", "a") as conf:
                conf.write(
                    f"listen_addresses = '127.0.0.1'\nport = {self.port}\n"
                    f"unix_socket_directories = '{self.dir}'\nfsync = {'on' if fsync else 'off'}\n"
                    "max_connections = 200\n"
                )
            self.start()
        except BaseException:
            self.close()
            raise

    @property
    def url(self) -> str:
        """The cluster's ``postgres`` database (for administration: tests use :meth:`create_database`)."""
        return f"postgresql://{USER}@127.0.0.1:{self.port}/postgres"

    def _run(self, program: str, *args: str) -> None:
        argv = [str(self.bin / program), *args]
        if self.as_root:
            runuser = shutil.which("runuser", path=f"{os.environ.get('PATH', '')}:/usr/sbin:/sbin") or "runuser"
            argv = [runuser, "-u", USER, "--", *argv]
        done = subprocess.run(argv, cwd=self.dir, capture_output=True, text=True, timeout=120, check=False)
        if done.returncode:
            log = self.log.read_text() if self.log.exists() else ""
            raise RuntimeError(f"{' '.join(argv)} failed ({done.returncode}): {done.stderr.strip()}\n{log}")

    def start(self) -> None:
        self._run("pg_ctl", "start", "-w", "-t", "60", "-D", str(self.data), "-l", str(self.log))

    def stop(self, mode: str = "fast") -> None:
        """``mode``: "fast" (a clean shutdown) or "immediate" (no checkpoint: a crash, recovered at start)."""
        self._run("pg_ctl", "stop", "-w", "-t", "60", "-m", mode, "-D", str(self.data))

    def create_database(self, name: str | None = None) -> str:
        """A new empty database; its URL."""
        import psycopg  # only those who run a cluster need the driver

        name = name or f"slam_{uuid.uuid4().hex[:12]}"
        with psycopg.connect(self.url, autocommit=True) as conn:
            conn.execute(f'CREATE DATABASE "{name}"')
        return f"postgresql://{USER}@127.0.0.1:{self.port}/{name}"

    def close(self) -> None:
        """Stop the server if it runs, and remove every file of the cluster."""
        if (self.data / "postmaster.pid").exists():
            try:
                self.stop("immediate")
            except (RuntimeError, subprocess.TimeoutExpired):
                pass  # already down; its files go all the same
        shutil.rmtree(self.dir, ignore_errors=True)

    def __enter__(self) -> Self:
        return self

    def __exit__(self, kind: type[BaseException] | None, error: BaseException | None, tb: TracebackType | None) -> None:
        self.close()


def _ensure_user() -> None:
    try:
        pwd.getpwnam(USER)
    except KeyError:
        subprocess.run(["useradd", "--system", "--no-create-home", "--shell", "/usr/sbin/nologin", USER], check=True)


class ExternalServer:
    """A server someone else runs (``SLAM_TEST_POSTGRES``): databases are made in it, it is never stopped."""

    def __init__(self, url: str) -> None:
        self.url = url

    def create_database(self, name: str | None = None) -> str:
        import psycopg

        name = name or f"slam_{uuid.uuid4().hex[:12]}"
        with psycopg.connect(self.url, autocommit=True) as conn:
            conn.execute(f'CREATE DATABASE "{name}"')
        return urlunsplit(urlsplit(self.url)._replace(path=f"/{name}"))

    def close(self) -> None:
        """Nothing to stop: the databases made stay for their owner to inspect or drop."""
