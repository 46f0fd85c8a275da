"""What routes get from the app: its settings, its sessions (set up in the lifespan), who asks,
and the threads that wait for them."""

from __future__ import annotations

import asyncio
import queue
import threading
from collections.abc import Callable
from typing import Any, TypeVar, TypeVarTuple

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


class Pool:
    """Threads that run what may wait (for a lock, the disk, the database) while the event loop goes on.

    The least a hop can be: a call goes on a queue to an idle thread (one is started while fewer than
    ``threads`` are and none is idle), and its result comes back to the loop's future with
    ``call_soon_threadsafe``. asyncio's ``run_in_executor`` with a ThreadPoolExecutor adds a
    concurrent Future (a Condition of its own), a work item and a second future chained to the first:
    by this pool the hop took 23 µs there and 45 µs back against 45 and 57 (in process, a step's commit
    and engine in between, 2 cores shared).

    A thread counts itself idle before it answers, so that the caller's next call finds it so (else a
    call that came at once would start a thread, the loop waiting for it to start). The loop never
    waits on a lock a thread of the pool holds: the idle threads are a queue of tokens, and the lock
    is only between :meth:`run` and :meth:`shutdown`.
    """

    def __init__(self, threads: int = POOL_THREADS, name: str = "slam-step") -> None:
        self._calls: queue.SimpleQueue[_Call | None] = queue.SimpleQueue()
        self._idle: queue.SimpleQueue[None] = queue.SimpleQueue()  # a token per idle thread
        self._most = threads
        self._name = name
        self._threads: list[threading.Thread] = []
        self._admit = threading.Lock()  # so that no call is queued after a shutdown's last ones
        self._closed = False

    async def run(self, call: Callable[[*Args], T], *args: *Args) -> T:
        """``call(*args)`` in one of the threads; the loop is free until it returns or raises."""
        loop = asyncio.get_running_loop()
        done: asyncio.Future[T] = loop.create_future()
        with self._admit:
            if self._closed:
                raise RuntimeError("the pool is shut down")
            try:
                self._idle.get_nowait()
            except queue.Empty:
                if len(self._threads) < self._most:
                    thread = threading.Thread(target=self._serve, name=f"{self._name}-{len(self._threads)}",
                                              daemon=True)
                    self._threads.append(thread)
                    thread.start()
            self._calls.put((loop, done, call, args))
        return await done

    def _serve(self) -> None:
        while (taken := self._calls.get()) is not None:
            loop, done, call, args = taken
            answer: Callable[[asyncio.Future[Any], Any], None]
            try:
                answer, value = _succeed, call(*args)
            except BaseException as error:  # the caller's to raise, as its own call would
                answer, value = _fail, error
            self._idle.put(None)
            loop.call_soon_threadsafe(answer, done, value)
            del taken, done, call, args, value  # hold no call or answer while idle

    def shutdown(self, wait: bool = True) -> None:
        """Take no more calls; the threads end once the calls already queued are done."""
        with self._admit:
            self._closed = True
            threads = list(self._threads)
        for _ in threads:
            self._calls.put(None)
        if wait:
            for thread in threads:
                thread.join()


_Call = tuple[asyncio.AbstractEventLoop, "asyncio.Future[Any]", Callable[..., Any], tuple[Any, ...]]


def _succeed(done: asyncio.Future[T], result: T) -> None:
    if not done.cancelled():  # the request was given up meanwhile; the call ran all the same
        done.set_result(result)


def _fail(done: asyncio.Future[Any], error: BaseException) -> None:
    if not done.cancelled():
        done.set_exception(error)


def pool() -> Pool:
    """The threads the hot routes wait in (the app's lifespan opens and shuts it)."""
    return Pool()


async def in_pool(state: State, call: Callable[[*Args], T], *args: *Args) -> T:
    """``call(*args)`` in the app's pool, the event loop free meanwhile: what may wait for a lock or the disk."""
    pool: Pool = state.pool
    return await pool.run(call, *args)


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
