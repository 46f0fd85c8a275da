"""The FastAPI application: settings and store in, routes and error answers on."""

from __future__ import annotations

from collections.abc import AsyncIterator
from contextlib import asynccontextmanager

from fastapi import FastAPI

from .. import __version__
from ..config import Config
from ..metrics import Metrics
from ..sessions import Registry
from ..store import Store, open_store
from . import bodies, deps, errors
from .docs import router as docs_router
from .observe import Observe
from .routes import router
from .stream import Streams
from .stream import router as stream_router
from .view import router as view_router

DESCRIPTION = """Online Graph SLAM: one sense-plus-move step per POST, the exact estimate back.

Create a session, then POST its steps with `seq` 0, 1, 2, ... Every acknowledged
step is in the database before the answer, so a retry after a lost answer or a
crash is safe: the same `seq` with the same step gets the same answer again.
"""


# The order /docs shows them in (else the order of first use, and the step route comes first).
TAGS = [
    {"name": "sessions", "description": "one session per robot: its settings, its counts"},
    {"name": "steps", "description": "a session's steps in, its estimate (μ = Ω⁻¹ξ) out"},
    {"name": "service", "description": "health and metrics"},
]


def create_app(config: Config | None = None, store: Store | None = None) -> FastAPI:
    """The app; it opens the store at ``config.db`` (a SQLite file or a PostgreSQL URL) unless given a ``store``."""
    config = config or Config.from_env()
    metrics = Metrics()

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        opened = store or open_store(config.db, config.sync)
        app.state.config = config
        app.state.keys = config.keys
        app.state.streams = Streams()
        app.state.pool = deps.pool()
        app.state.registry = Registry(
            opened, config.limits, config.lock_timeout, metrics, config.snapshot_every, config.engine_memory
        )
        try:
            yield
        finally:
            app.state.pool.shutdown(wait=True)  # the steps under way end (committed) before the store closes
            opened.close()

    app = FastAPI(
        title="slam-service", version=__version__, description=DESCRIPTION, openapi_tags=TAGS, lifespan=lifespan,
        # docs_router serves /openapi.json and /docs (from installed files; no /redoc), as routes
        # of ours, so that their requests are logged and counted by route like every other
        openapi_url=None, docs_url=None, redoc_url=None,
    )
    errors.install(app)
    bodies.install(app, config.limits, config.body_timeout)
    app.add_middleware(Observe, metrics=metrics, access_log=config.access_log)  # outermost: sees every answer
    app.include_router(router)
    app.include_router(stream_router)
    app.include_router(view_router)
    app.include_router(docs_router)
    return app
