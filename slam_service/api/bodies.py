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

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        declared = dict(scope["headers"]).get(b"content-length", b"")
        over = self._over(int(declared)) if declared.isdigit() else None
        received = 0
        complete = False
        # for the whole body, so that a trickle is cut off too; the loop's clock, as timeout_at reads it
        deadline = asyncio.get_running_loop().time() + self.timeout

        async def limited() -> Message:
            nonlocal received, complete
            if over is not None:
                raise over
            if complete:  # after the body, receive() only waits for a disconnect: no deadline then
                return await receive()
            try:
                # timeout_at, not wait_for: wait_for wraps receive() in a task of its own, on every body
                async with asyncio.timeout_at(deadline):
                    message = await receive()
            except TimeoutError:
                raise BodyTimeout("body_timeout", f"the body did not arrive within {self.timeout:g} s") from None
            if message["type"] == "http.request":
                received += len(message.get("body", b""))
                complete = not message.get("more_body", False)
                error = self._over(received)
                if error is not None:
                    raise error
            return message

        await self.app(scope, limited, send)
