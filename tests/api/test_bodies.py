"""SLAM_BODY_TIMEOUT's one timer, in process: it ends a stalled read with a 408, and nothing else.

The middleware is driven with ASGI messages of the test's own making: a body that
stalls after its first part, one that comes whole, a read cancelled by someone
else, and an app that holds the body's first part past the deadline.
"""

from __future__ import annotations

import asyncio
from typing import Any

import pytest

from slam_service.api.bodies import BodyLimit
from slam_service.errors import BodyTimeout
from slam_service.limits import Limits

TIMEOUT = 0.2  # seconds
SCOPE = {"type": "http", "headers": [(b"content-type", b"application/json")]}


def parts(*bodies: bytes, stall: bool = False) -> Any:
    """A receive() that gives ``bodies`` in turn (the last one final unless ``stall``), then waits for ever."""
    left = list(bodies)

    async def receive() -> dict[str, Any]:
        if not left:
            await asyncio.Event().wait()
        body = left.pop(0)
        return {"type": "http.request", "body": body, "more_body": stall or bool(left)}

    return receive


async def _send(message: Any) -> None:
    pass


def run(app: Any, receive: Any) -> Any:
    async def main() -> Any:
        return await BodyLimit(app, Limits(), TIMEOUT)(SCOPE, receive, _send)

    return asyncio.run(main())


def test_a_body_that_stalls_is_a_body_timeout() -> None:
    async def app(scope: Any, receive: Any, send: Any) -> None:
        await receive()
        await receive()  # never comes

    with pytest.raises(BodyTimeout, match=r"within 0\.2 s"):
        run(app, parts(b'{"a":', stall=True))


def test_a_body_that_came_whole_is_not_cut_off_later() -> None:
    done: list[str] = []

    async def app(scope: Any, receive: Any, send: Any) -> None:
        assert (await receive())["body"] == b"{}"
        await asyncio.sleep(3 * TIMEOUT)  # the step's work, past the body's deadline: no cancel may come
        done.append("answered")

    run(app, parts(b"{}"))
    assert done == ["answered"]


def test_the_deadline_passing_while_the_app_holds_a_first_part_cancels_nothing_but_the_next_read() -> None:
    seen: list[str] = []

    async def app(scope: Any, receive: Any, send: Any) -> None:
        await receive()
        await asyncio.sleep(3 * TIMEOUT)  # not reading: the timer fires now, and must not cancel this
        seen.append("slept")
        await receive()

    with pytest.raises(BodyTimeout):
        run(app, parts(b'{"a":', b"1}"))
    assert seen == ["slept"]


def test_a_read_cancelled_by_someone_else_is_cancelled_not_a_timeout() -> None:
    async def main() -> None:
        async def app(scope: Any, receive: Any, send: Any) -> None:
            await receive()
            await receive()

        task = asyncio.create_task(BodyLimit(app, Limits(), TIMEOUT)(SCOPE, parts(b"[", stall=True), _send))
        await asyncio.sleep(TIMEOUT / 4)
        task.cancel()
        with pytest.raises(asyncio.CancelledError):
            await task

    asyncio.run(main())
