"""What routes get from the app: its settings, its sessions (set up in the lifespan), who asks,
and the threads that wait for them."""

from __future__ import annotations

import asyncio
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import TypeVar, TypeVarTuple

from fastapi import Request
from fastapi.security import HTTPBearer
from starlette.datastructures import State

from ..config import Config
from ..sessions import Registry, TenantSessions

T = TypeVar("T")
Args = TypeVarTuple("Args")
# As many threads as FastAPI's own pool (anyio's 40): each may wait a lock timeout for a busy
# session, and the others must still be free for the other sessions.
POOL_THREADS = 40


def pool() -> ThreadPoolExecutor:
    """The threads the hot routes wait in (the app's lifespan opens and shuts it)."""
    return ThreadPoolExecutor(POOL_THREADS, thread_name_prefix="slam-step")


async def in_pool(state: State, call: Callable[[*Args], T], *args: *Args) -> T:
    """``call(*args)`` in the app's pool, the event loop free meanwhile: what may wait for a lock or the disk.

    The loop's own executor hop, not FastAPI's (anyio's run_sync): that one takes a capacity
    limiter, a cancel scope and a copied context on every call, several times this hop's cost,
    which was a fifth of a step's time in the service.
    """
    loop = asyncio.get_running_loop()
    return await loop.run_in_executor(state.pool, call, *args)


# async: a plain attribute read, so it need not cost a trip to the thread pool
async def registry(request: Request) -> Registry:
    return request.app.state.registry


async def config(request: Request) -> Config:
    return request.app.state.config


class Key(HTTPBearer):
    """The request's API key as the OpenAPI document shows it (the "Authorize" button of
    /docs), checked by the service's own Keys: one dependency for the key and the
    sessions it reaches, since every dependency costs each request its resolution.
    """

    async def __call__(self, request: Request) -> TenantSessions:  # type: ignore[override]
        """The sessions of the key's tenant (401 without a key); the open service's with no keys configured."""
        tenant = request.app.state.keys.tenant(request.headers.get("authorization"))
        request.state.tenant = tenant  # for the request's log line
        return request.app.state.registry.of(tenant)


sessions = Key(
    scheme_name="HTTPBearer", auto_error=False, description="a secret of SLAM_API_KEYS, unless the service runs open"
)
