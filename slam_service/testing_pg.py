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
import select
import shutil
import socket
import struct
import subprocess
import tempfile
import threading
import time
import uuid
from contextlib import suppress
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
            with suppress(RuntimeError, subprocess.TimeoutExpired):  # already down; its files go all the same
                self.stop("immediate")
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


class TcpProxy:
    """127.0.0.1:``port`` forwarded to 127.0.0.1:``target``, with faults of the path between them.

    :meth:`cut` resets every connection and refuses new ones (a replica cut off
    from its database); :meth:`freeze` keeps every socket open but forwards
    nothing (a peer that acknowledges and never answers); :meth:`restore` ends
    either. ``url_of(url)`` is ``url`` through the proxy.
    """

    def __init__(self, target: int) -> None:
        self.target = target
        self._listener = socket.create_server(("127.0.0.1", 0))
        self.port = self._listener.getsockname()[1]
        self._lock = threading.Lock()
        self._open: list[socket.socket] = []
        self._frozen = threading.Event()
        self._closed = False
        threading.Thread(target=self._accept, name="tcp-proxy", daemon=True).start()

    def url_of(self, url: str) -> str:
        parts = urlsplit(url)
        return urlunsplit(parts._replace(netloc=parts.netloc.replace(f":{self.target}", f":{self.port}")))

    def _accept(self) -> None:
        while True:
            try:
                client, _ = self._listener.accept()
            except OSError:
                return  # cut or closed
            try:
                server = socket.create_connection(("127.0.0.1", self.target))
            except OSError:
                client.close()
                continue
            with self._lock:
                self._open += [client, server]
            for source, sink in ((client, server), (server, client)):
                threading.Thread(target=self._pump, args=(source, sink), daemon=True).start()

    def _pump(self, source: socket.socket, sink: socket.socket) -> None:
        try:
            while True:
                if self._frozen.is_set():
                    time.sleep(0.01)
                    continue
                ready, _, _ = select.select([source], [], [], 0.05)
                if not ready:
                    continue
                data = source.recv(65536)
                if not data:
                    break
                if not self._frozen.is_set():  # what was read as it froze is lost, as on a dead path
                    sink.sendall(data)
        except (OSError, ValueError):  # reset by cut(): ValueError from select on a closed socket
            pass
        for end in (source, sink):
            _reset(end)

    def cut(self) -> None:
        """Reset every connection (RST, as the host going away would) and stop listening."""
        with self._lock:
            with suppress(OSError):  # cut already
                self._listener.shutdown(socket.SHUT_RDWR)  # wakes the accept(), which close() alone would not
            self._listener.close()
            for end in self._open:
                _reset(end)
            self._open.clear()

    def freeze(self) -> None:
        self._frozen.set()

    def restore(self) -> None:
        """Forward again, on the same port (after a cut: new connections only)."""
        self._frozen.clear()
        with self._lock:
            if self._listener.fileno() == -1 and not self._closed:
                self._listener = socket.create_server(("127.0.0.1", self.port))
                threading.Thread(target=self._accept, name="tcp-proxy", daemon=True).start()

    def close(self) -> None:
        self._closed = True
        self.cut()


def _reset(end: socket.socket) -> None:
    try:
        end.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))  # close sends RST
        end.close()
    except OSError:
        pass
