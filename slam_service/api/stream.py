"""``GET /sessions/{id}/stream``: a WebSocket per robot, steps in and answers out, in order.

- The client sends text messages, each a step object exactly as ``POST /steps``
  takes it, ``seq`` included, and may send many without waiting (pipelining).
- The server answers each with one text message, in the order sent, and only
  once the step is committed: the very body ``POST /steps`` answers (the same
  ``?landmarks=`` choice, as a query parameter of the stream), or a Problem body
  with its HTTP ``status`` as a field. A bad step changes nothing and the stream
  goes on.
- Steps that arrive together are committed together (one transaction, one fsync
  under ``SLAM_SYNC=full``), then applied and answered one by one.
- The key: ``Authorization: Bearer <key>`` at the handshake; a browser, which
  cannot set that header on a WebSocket, offers the subprotocol
  ``bearer.<key>`` (beside ``slam.v1``) instead. Never in the URL.
- The connection closes only for what cannot go on, with a code a client can
  act on (see :data:`CLOSE`); the server stopping closes it with 1012. A binary
  frame is answered with a Problem (415, ``unsupported_media_type``) after the
  steps sent before it, then the stream closes with 1003 (RFC 6455's "data it
  cannot accept").
- A client that leaves (a closing map page, a stream closed unread) is let go
  without a word in the log.

At most ``SLAM_MAX_IN_FLIGHT`` steps are read ahead of their answers: past
that the server stops reading, and TCP holds the client back.
"""

from __future__ import annotations

import asyncio
import time
from collections import defaultdict
from typing import Any

from fastapi import APIRouter, Query, WebSocket, WebSocketDisconnect
from pydantic import ValidationError

from ..errors import LimitExceeded, SessionNotFound, SlamError, Unauthorized, UnsupportedMediaType
from ..sessions import Landmarks, LiveSession
from .deps import in_pool
from .errors import invalid_in, problem_body
from .observe import observed
from .routes import encode, step_answer
from .schemas import step_of_json

router = APIRouter()


def _encode(body: Any) -> str:
    """As the routes encode an answer, so that a message is byte for byte the POST's body."""
    return encode(body).decode()


ROUTE = "/sessions/{session_id}/stream"
PROTOCOL = "slam.v1"
BEARER = "bearer."  # a subprotocol "bearer.<key>": the key, for a browser
CLOSE = {
    "unauthorized": 4401,  # no key, or one not accepted: fix the key
    "not_found": 4404,  # no such session, or deleted meanwhile: stop
    "too_many_streams": 4429,  # the tenant has SLAM_MAX_STREAMS open: wait, or close one
    "unsupported_media_type": 1003,  # a binary frame: steps are text (JSON)
}
BINARY = "a binary frame: send each step as a text message, JSON as POST /steps takes it"


def _error_answer(error: SlamError) -> dict[str, Any]:
    status, body = problem_body(error)
    return {**body, "status": status}


def _read(text: str | bytes, max_bytes: int) -> tuple[int | None, Any]:
    """A message as (its seq, its step object) or (None, the error that refuses it)."""
    if isinstance(text, bytes):
        return None, UnsupportedMediaType(BINARY)
    size = len(text.encode())
    if size > max_bytes:
        return None, LimitExceeded("max_body_bytes", f"bytes in the message: {size}, above the limit of {max_bytes}")
    try:
        body = step_of_json(text)
    except ValidationError as error:
        return None, invalid_in(error, "body", "message")
    return body.seq, {field: getattr(body, field) for field in body.model_fields_set if field != "seq"}


# An answer as sent: its text, its status, and the limit that refused its step (None: none did)
Answered = tuple[str, int, str | None]


def _answer(
    live: LiveSession, messages: list[str | bytes], landmarks: Landmarks, max_bytes: int
) -> tuple[list[Answered], bool]:
    """Read, parse and answer a batch of messages, each answer encoded; and whether the session is gone.

    All in the thread pool, in one hop, as a POST's step: the event loop only receives and sends.
    """
    items: list[tuple[int | None, Any]] = []
    for seq, raw in (_read(text, max_bytes) for text in messages):
        if isinstance(raw, SlamError):
            items.append((seq, raw))
            continue
        try:
            items.append((seq, live.parse_step(raw)))
        except SlamError as error:
            items.append((seq, error))
    answers: list[Answered] = []
    gone = False
    for result in live.stream(items, landmarks):
        if isinstance(result, SlamError):
            body = _error_answer(result)
            answers.append((_encode(body), body["status"], result.limit if isinstance(result, LimitExceeded) else None))
            gone = gone or isinstance(result, SessionNotFound)
        else:
            answers.append((_encode(step_answer(result)), 200, None))
    return answers, gone


# (when it arrived, the message: text, or a binary frame's bytes); None: the client is gone
Queue = asyncio.Queue[tuple[float, str | bytes] | None]


class Streams:
    """How many streams each tenant has open (on the event loop only: no lock)."""

    def __init__(self) -> None:
        self.open: defaultdict[str, int] = defaultdict(int)


async def _open(websocket: WebSocket, session_id: str) -> tuple[str, LiveSession] | None:
    """Accept, then find the key's tenant and its session; None (closed with the reason) if either is not."""
    offered = websocket.scope.get("subprotocols", [])
    await websocket.accept(subprotocol=PROTOCOL if PROTOCOL in offered else None)
    header = websocket.headers.get("authorization")
    if header is None:
        header = next((f"Bearer {p[len(BEARER):]}" for p in offered if p.startswith(BEARER)), None)
    try:
        tenant = websocket.app.state.keys.tenant(header)
        live = await in_pool(websocket.app.state, websocket.app.state.registry.of(tenant).get, session_id)
    except (Unauthorized, SessionNotFound) as error:
        await websocket.close(CLOSE[error.code], str(error))
        return None
    return tenant, live


@router.websocket(ROUTE)
async def stream(
    websocket: WebSocket, session_id: str,
    landmarks: Landmarks = Query("all", description="which landmarks each answer carries, as for POST /steps"),
) -> None:
    config, registry = websocket.app.state.config, websocket.app.state.registry
    opened = await _open(websocket, session_id)
    if opened is None:
        return
    tenant, live = opened
    streams: Streams = websocket.app.state.streams
    if streams.open[tenant] >= config.max_streams:
        reason = f"the tenant has {config.max_streams} streams open (SLAM_MAX_STREAMS)"
        await websocket.close(CLOSE["too_many_streams"], reason)
        return
    streams.open[tenant] += 1
    queue: Queue = asyncio.Queue(config.max_in_flight)

    async def receive() -> None:
        try:
            while True:
                message = await websocket.receive()
                if message["type"] == "websocket.disconnect":
                    return
                data = message.get("text")
                if data is None:  # a binary frame: answered in turn, then the stream closes; read no further
                    await queue.put((time.perf_counter(), message.get("bytes") or b""))
                    return
                await queue.put((time.perf_counter(), data))
        except (WebSocketDisconnect, RuntimeError):
            pass
        finally:
            await queue.put(None)

    reader = asyncio.create_task(receive())
    try:
        await _serve(websocket, live, queue, landmarks, tenant, config, registry.metrics)
    except WebSocketDisconnect:  # gone while answers were sent: nobody left to tell
        pass
    finally:
        reader.cancel()
        streams.open[tenant] -= 1


FOLLOW = "/sessions/{session_id}/follow"
BACKLOG = 256  # updates a slow follower may be behind before it is told to fetch the whole estimate again


@router.websocket(FOLLOW)
async def follow(websocket: WebSocket, session_id: str) -> None:
    """What each step applied here changes, pushed: ``{"steps", "pose", "landmarks", "loop_closures"}`` with the
    landmarks the step sighted; first ``{"steps"}`` as the session is. ``"resync": true`` when updates were
    dropped for a follower too slow to take them: fetch the whole estimate. The map page follows a session so."""
    opened = await _open(websocket, session_id)
    if opened is None:
        return
    _, live = opened
    loop = asyncio.get_running_loop()
    updates: asyncio.Queue[dict[str, Any]] = asyncio.Queue(BACKLOG)

    def told(update: dict[str, Any]) -> None:  # in the thread that applied the step
        loop.call_soon_threadsafe(_offer, updates, update)

    stop = live.follow(told)
    receiving: asyncio.Task[str] | None = None
    try:
        counts = await in_pool(websocket.app.state, live.counts)
        await websocket.send_text(_encode({"steps": counts.steps}))
        receiving = asyncio.create_task(websocket.receive_text())  # the page sends nothing: this sees it leave
        while True:
            getting = asyncio.create_task(updates.get())
            done, _ = await asyncio.wait({getting, receiving}, return_when=asyncio.FIRST_COMPLETED)
            if receiving in done:
                getting.cancel()
                return
            await websocket.send_text(_encode(getting.result()))
    except (WebSocketDisconnect, RuntimeError):
        pass
    except SessionNotFound as gone:
        await websocket.close(CLOSE["not_found"], str(gone))
    finally:
        stop()
        if receiving is not None:  # its WebSocketDisconnect (the page left) is retrieved here, so never logged
            receiving.cancel()
            receiving.add_done_callback(_retrieved)


def _retrieved(task: asyncio.Task[Any]) -> None:
    """Take a finished task's exception, so that asyncio does not log it as never retrieved."""
    if not task.cancelled():
        task.exception()


def _offer(updates: asyncio.Queue[dict[str, Any]], update: dict[str, Any]) -> None:
    try:
        updates.put_nowait(update)
    except asyncio.QueueFull:  # behind: what it has is stale anyway; one resync replaces it
        while not updates.empty():
            updates.get_nowait()
        updates.put_nowait({"steps": update["steps"], "resync": True})


async def _serve(websocket: WebSocket, live: LiveSession, queue: Queue, landmarks: Landmarks,
                 tenant: str, config: Any, metrics: Any) -> None:
    done = False
    while not done:
        first = await queue.get()
        if first is None:
            return
        batch = [first]
        while not queue.empty():  # what has arrived meanwhile goes in the same commit
            item = queue.get_nowait()
            if item is None:
                done = True
                break
            batch.append(item)
        answers, gone = await in_pool(
            websocket.app.state, _answer, live, [text for _, text in batch], landmarks, config.limits.max_body_bytes
        )
        answered = time.perf_counter()
        counted = [(status, answered - arrived, limit) for (arrived, _), (_, status, limit) in zip(batch, answers,
                                                                                                  strict=True)]
        observed(metrics, config.access_log, "WS", ROUTE, counted, tenant)  # the batch at once: one take of the lock
        for text, _, _ in answers:
            await websocket.send_text(text)
        if gone:
            await websocket.close(CLOSE["not_found"], f"no session {live.id!r}")
            return
        if any(isinstance(text, bytes) for _, text in batch):
            await websocket.close(CLOSE["unsupported_media_type"], BINARY[:123])  # a close reason's bound
            return
