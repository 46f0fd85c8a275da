"""Request bodies within SLAM_MAX_BODY_BYTES and SLAM_BODY_TIMEOUT, as ASGI middleware.

A ``Content-Length`` above the limit is refused at the first read, before a
byte of the body is taken; a body that turns out longer than it said (or is
chunked) is cut off at the limit. A body that stops arriving gets ``408``.
Either way the route's function never runs, so no session's lock is ever taken
for it; but routing has happened, so the request's log line names its route.

An error raised inside ``receive`` reaches FastAPI's body reading, which passes
it on as the cause of a 400; :mod:`.errors` answers that cause.
"""

from __future__ import annotations

import asyncio
from typing import Any

from fastapi import FastAPI
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from ..errors import BodyTimeout, LimitExceeded
from ..limits import Limits


def install(app: FastAPI, limits: Limits, timeout: float) -> None:
    app.add_middleware(BodyLimit, limits=limits, timeout=timeout)


class BodyLimit:
    def __init__(self, app: ASGIApp, limits: Limits, timeout: float) -> None:
        self.app = app
        self.limits = limits
        self.timeout = timeout

    def _over(self, size: int) -> LimitExceeded | None:
        try:
            self.limits.too_large("max_body_bytes", "bytes in the request body", size)
        except LimitExceeded as error:
            return error
        return None

    def _late(self) -> BodyTimeout:
        return BodyTimeout("body_timeout", f"the body did not arrive within {self.timeout:g} s")

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        declared = dict(scope["headers"]).get(b"content-length", b"")
        over = self._over(int(declared)) if declared.isdigit() else None
        received = 0
        complete = False
        # One timer for the whole body, so that a trickle is cut off too, armed at the first read and
        # disarmed once the body is in: asyncio.timeout_at around each read cost 12 µs a request (a
        # timeout object, its timer, its checks), as much as the rest of this middleware twice over.
        loop = asyncio.get_running_loop()
        deadline = loop.time() + self.timeout
        timer: asyncio.TimerHandle | None = None
        expired = False
        reading: asyncio.Task[Any] | None = None  # the task waiting in receive(), while one is

        def expire() -> None:
            nonlocal expired
            expired = True
            if reading is not None:  # else the next read finds the deadline passed
                reading.cancel()

        async def limited() -> Message:
            nonlocal received, complete, timer, reading
            if over is not None:
                raise over
            if complete:  # after the body, receive() only waits for a disconnect: no deadline then
                return await receive()
            if loop.time() >= deadline:  # passed while the app had the body's first part
                raise self._late()
            if timer is None:
                timer = loop.call_at(deadline, expire)
            reading = asyncio.current_task()
            assert reading is not None  # an ASGI app runs in a task
            cancelling = reading.cancelling()
            try:
                message = await receive()
            except asyncio.CancelledError:
                # the timer's cancel is a 408 (told from anyone else's as asyncio.timeout tells them); another's goes on
                if expired and reading.uncancel() <= cancelling:
                    raise self._late() from None
                raise
            finally:
                reading = None
            if message["type"] == "http.request":
                received += len(message.get("body", b""))
                complete = not message.get("more_body", False)
                if complete:
                    timer.cancel()
                error = self._over(received)
                if error is not None:
                    raise error
            return message

        try:
            await self.app(scope, limited, send)
        finally:
            if timer is not None:
                timer.cancel()
