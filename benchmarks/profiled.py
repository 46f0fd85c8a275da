"""slam-service with the phases of each request timed: where a POSTed step's time goes.

    python benchmarks/profiled.py --db slam.db --out phases.json --port 0

The very service (``slam_service.cli.main``), with timers wrapped around the
functions each phase is made of; every request's phase times (wall clock, in
the thread that ran them) are written to ``--out`` as JSON when the server
stops (SIGTERM). benchmarks/service.py starts it and prints the table. The
phases, nested as a step runs them:

- app: the ASGI app from the outermost middleware in to its answer sent (not
  uvicorn's HTTP parsing, nor the socket);
- body: reading the body and parsing its JSON;
- validation: FastAPI's dependencies (the key) and the body's, query's and
  path's validation (the step route's own reading of them, ``routes.step_arguments``,
  where the code has it: FastAPI's ``solve_dependencies`` otherwise);
- pool: the hop to the app's thread pool and back (the call there excluded);
- sessions: what runs in the pool, store and engine excluded: the session's
  lock, the step's parse and checks, the journal's encoding, the limits;
- store: every store call (a commit, a catch-up's read);
- engine: the engine's calls (resolve, apply, the landmarks answered, its size for the memory limit);
- serialization: the answer built and encoded as JSON.

The time outside ``app`` (uvicorn, the sockets, the client) is the client's
round trip less ``app``, computed by the caller. With ``SLAM_PROFILED_CODE``
naming another checkout (an earlier commit's files), that one's service is
timed, so that one run profiles the code before a change and after it.
"""

from __future__ import annotations

import argparse
import atexit
import functools
import inspect
import json
import os
import sys
import threading
import time
from collections import defaultdict
from collections.abc import Callable
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
# SLAM_PROFILED_CODE: another checkout's service (and trivial endpoint) to time, as an earlier commit's
CODE = Path(os.environ.get("SLAM_PROFILED_CODE", ROOT))
sys.path.insert(0, str(CODE))

PHASES = ("app", "body", "validation", "pool", "sessions", "store", "engine", "serialization")
_spent: defaultdict[str, float] = defaultdict(float)  # this request's seconds per phase (requests come one at a time)
_frames = threading.local()  # per thread: the phases under way, innermost last


class _Frame:
    """A phase under way: its start, and the time of the phases nested in it (not its own)."""

    def __init__(self, phase: str) -> None:
        self.phase = phase
        self.nested = 0.0
        self.began = time.perf_counter()

    def __enter__(self) -> _Frame:
        stack = getattr(_frames, "stack", None)
        if stack is None:
            stack = _frames.stack = []
        stack.append(self)
        return self

    def __exit__(self, *exc: object) -> None:
        elapsed = time.perf_counter() - self.began
        stack = _frames.stack
        stack.pop()
        _spent[self.phase] += elapsed - self.nested
        if stack:
            stack[-1].nested += elapsed


def _timed(phase: str, call: Callable[..., Any]) -> Callable[..., Any]:
    if inspect.iscoroutinefunction(call):
        @functools.wraps(call)
        async def timed_async(*args: Any, **kwargs: Any) -> Any:
            with _Frame(phase):
                return await call(*args, **kwargs)

        return timed_async

    @functools.wraps(call)
    def timed(*args: Any, **kwargs: Any) -> Any:
        with _Frame(phase):
            return call(*args, **kwargs)

    return timed


def _wrap(owner: Any, name: str, phase: str) -> None:
    if name in vars(owner):  # the one who defines it: a subclass's override is wrapped on its own
        setattr(owner, name, _timed(phase, vars(owner)[name]))


def _in_pool(hop: Callable[..., Any]) -> Callable[..., Any]:
    """``deps.in_pool`` as the phase "pool", less the call it makes there (the phase "sessions", in the
    pool's thread, with what it calls nested in it)."""

    @functools.wraps(hop)
    async def in_pool(state: Any, call: Callable[..., Any], *args: Any) -> Any:
        with _Frame("pool") as waiting:
            def there(*args: Any) -> Any:
                with _Frame("sessions") as work:
                    try:
                        return call(*args)
                    finally:
                        waiting.nested += time.perf_counter() - work.began

            return await hop(state, there, *args)

    return in_pool


def install(records: list[dict[str, Any]]) -> None:
    """Wrap the phases' functions; each request's phase times (their own) go to ``records``."""
    from fastapi import routing
    from starlette.requests import Request
    from starlette.responses import JSONResponse, Response

    from slam_service import cli
    from slam_service.api import deps, routes
    from slam_service.engine.point.model import PointModel, PointSLAM
    from slam_service.store import postgres, sql, sqlite

    for owner, names, phase in (
        (Request, ("body", "json"), "body"),
        (routing, ("solve_dependencies",), "validation"),
        (routes, ("step_arguments",), "validation"),  # the step route's own (routes.serve_step), where it has one
        (deps.Key, ("__call__",), "validation"),
        (sql.SQLStore, ("load_steps", "get_step", "count_steps", "latest_snapshot", "put_snapshot"), "store"),
        (sqlite.SQLiteStore, ("append_steps",), "store"),
        (postgres.PostgresStore, ("append_steps",), "store"),
        (PointModel, ("resolve", "check"), "engine"),
        (PointSLAM, ("apply", "landmarks", "nbytes", "poses"), "engine"),
        (routes, ("step_answer", "encode"), "serialization"),
        (JSONResponse, ("render",), "serialization"),
        (Response, ("render",), "serialization"),
    ):
        for name in names:
            _wrap(owner, name, phase)
    deps.in_pool = _in_pool(deps.in_pool)  # type: ignore[assignment]

    serve = cli.serve

    def timed_serve(app: Any, *args: Any, **kwargs: Any) -> None:
        async def timed_app(scope: Any, receive: Any, send: Any) -> None:
            if scope["type"] != "http":
                return await app(scope, receive, send)
            _spent.clear()
            try:
                with _Frame("app"):
                    await app(scope, receive, send)
            finally:
                route = getattr(scope.get("route"), "path", "")
                records.append({"method": scope["method"], "route": route, **_spent})

        serve(timed_app, *args, **kwargs)  # type: ignore[arg-type]  # uvicorn serves any ASGI app

    cli.serve = timed_serve


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--trivial", action="store_true", help="benchmarks/trivial.py's endpoint rather than the service")
    args, rest = p.parse_known_args()
    records: list[dict[str, Any]] = []
    install(records)
    atexit.register(lambda: args.out.write_text(json.dumps(records)))
    if args.trivial:
        from benchmarks import trivial

        sys.argv[1:] = rest
        trivial.main()
        return 0
    from slam_service import cli

    return cli.main(rest)


if __name__ == "__main__":
    sys.exit(main())
