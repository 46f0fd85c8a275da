"""``slam-service``: serve the API with uvicorn on one SQLite file."""

from __future__ import annotations

import argparse
import contextlib
import errno
import gc
import signal
import socket
import sys
from urllib.parse import urlsplit, urlunsplit

import uvicorn
from fastapi import FastAPI
from threadpoolctl import threadpool_limits

from .access import is_loopback
from .api import create_app
from .config import Config, ConfigError
from .store import SYNC_MODES, StoreError, open_store


def serve(
    app: FastAPI, host: str, port: int, *, name: str = "slam-service", max_connections: int | None = None
) -> None:
    """Serve ``app`` until SIGTERM or Ctrl-C, printing the address first.

    The socket is bound here, so ``port`` 0 picks a free port and the printed
    address is the real one (tests and benchmarks start it that way).
    """
    try:
        family, kind, proto, _, address = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)[0]
    except socket.gaierror as error:
        raise ConfigError(f"cannot listen on {host!r}: {error.strerror}") from None
    # proto must say TCP: asyncio sets TCP_NODELAY only on such sockets, and
    # without it every answer waits out a delayed ACK (40 ms on Linux).
    sock = socket.socket(family, kind, proto or socket.IPPROTO_TCP)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # restart on the same port at once
    try:
        sock.bind(address)
    except OSError as error:
        sock.close()
        if error.errno == errno.EADDRINUSE:
            raise ConfigError(
                f"port {port} on {host} is in use: stop what holds it, or choose another with --port"
            ) from None
        raise ConfigError(f"cannot listen on {host}:{port}: {error.strerror}") from None
    sock.listen(2048)
    bound = sock.getsockname()[1]
    shown = f"[{host}]" if family == socket.AF_INET6 else host
    print(f"{name}: serving on http://{shown}:{bound}", flush=True)
    # One process: sessions live in its memory. uvicorn stops gracefully on SIGTERM and SIGINT.
    # A connection idle between requests is closed after 5 s; on SIGTERM, requests
    # still running after 10 s are cut off, so that a stalled client cannot hold up a stop;
    # beyond max_connections at once (stalled ones too) uvicorn answers 503.
    # A stream's messages go uncompressed (no permessage-deflate, which uvicorn would agree to): deflating
    # costs the one event loop 21 µs for a 3,370-byte answer of every landmark, and the client as much
    # again; the stream went from 3,228 to 4,532 steps/s on Victoria Park without it, from 2,126 to 2,465
    # on a small map's sighted answers (medians of 4, loopback). A robot's 2.5 KB at 100 Hz is 250 KB/s.
    server = uvicorn.Server(uvicorn.Config(
        app, access_log=False, log_level="warning", timeout_keep_alive=5, timeout_graceful_shutdown=10,
        limit_concurrency=max_connections, ws_per_message_deflate=False,
    ))
    # What the start made (modules, the app, its routes and schemas: most of the process's objects) is kept
    # out of the collector's generations, so that a collection walks only what requests made since: in
    # process, 7 to 11 µs of collection a Victoria Park step against 3, its pauses 1.8 to 2.0 ms against 0.7.
    gc.collect()
    gc.freeze()
    # After its graceful shutdown uvicorn raises the signal again with the handler
    # found before it; make that handler SIGINT's, so both end here with status 0.
    signal.signal(signal.SIGTERM, signal.default_int_handler)
    with contextlib.suppress(KeyboardInterrupt):
        server.run(sockets=[sock])
    print(f"{name}: stopped", flush=True)


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="slam-service",
        description="Online Graph SLAM over HTTP. Flags win over SLAM_HOST, SLAM_PORT, SLAM_DB, SLAM_SYNC.",
    )
    p.add_argument("--host", help="address to listen on (default 127.0.0.1)")
    p.add_argument("--port", type=int, help="port (default 8000; 0 picks a free one)")
    p.add_argument("--db", help="SQLite file holding the sessions (default slam.db), or a postgresql:// URL")
    p.add_argument("--sync", choices=sorted(SYNC_MODES), help="full: fsync every step before answering")
    return p


def shown(db: str) -> str:
    """The database as the start line may print it: a URL without its password."""
    url = urlsplit(db)
    if url.scheme and url.password:
        return urlunsplit(url._replace(netloc=url.netloc.replace(f":{url.password}@", ":***@")))
    return db


def refusal(config: Config) -> str | None:
    """Why the service must not listen as configured: open, beyond loopback, not on purpose."""
    if config.keys.open and not config.allow_open and not is_loopback(config.host):
        return (
            f"refusing to listen on {config.host} with no API keys: anyone who reaches it could read and "
            "change every session. Set SLAM_API_KEYS=tenant:secret,... or, to run open on purpose, "
            "SLAM_ALLOW_OPEN=1."
        )
    return None


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    try:
        config = Config.from_env(host=args.host, port=args.port, db=args.db, sync=args.sync)
        refused = refusal(config)
        if refused:
            raise ConfigError(refused)
        store = open_store(config.db, config.sync)
    except (ConfigError, StoreError) as error:
        print(f"slam-service: {error}", file=sys.stderr)
        return 2
    # The engine's matrices are small: BLAS threads only contend with the server's
    # own, and on a loaded machine a step waits for a descheduled BLAS thread.
    threadpool_limits(1, "blas")
    print(f"slam-service: sessions in {shown(config.db)} (sync {config.sync})", flush=True)
    if config.keys.open:
        print(f"slam-service: no API keys (SLAM_API_KEYS): open to anyone who reaches {config.host}", flush=True)
    else:
        tenants = len(config.keys.tenants)
        print(f"slam-service: API keys of {tenants} tenant{'s' if tenants != 1 else ''} required", flush=True)
    try:
        serve(create_app(config, store), config.host, config.port, max_connections=config.max_connections)
    except ConfigError as error:
        store.close()
        print(f"slam-service: {error}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
