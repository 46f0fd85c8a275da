"""A Python client for slam-service: :class:`Client` (blocking) and :class:`AsyncClient` (asyncio).

>>> from slam_service.client import Client
>>> with Client("http://127.0.0.1:8000", api_key="...") as client:  # doctest: +SKIP
...     sid = client.create_session({"model": "se2"})["id"]
...     client.post_step(sid, 0, {"measurements": [[7, 12.1, 0.42]], "motion": [1.0, 0.0, 0.05]})
...     trajectory = client.export(sid, "tum")

Both send the same requests (built once, here) and read the same answers:

- Every failure a caller can act on has its own exception, one per Problem
  ``code`` the service answers with (:mod:`slam_service.errors`): :class:`Rejected`
  (422, the message names the field), :class:`SeqConflict` (``expected_seq``),
  :class:`NotFound`, :class:`Unauthorized`, :class:`LimitExceeded` and
  :class:`QuotaExceeded` (``limit``, the variable that sets it),
  :class:`IdempotencyConflict`. All are :class:`ServiceError`, which carries the
  ``status``, the ``code`` and the whole Problem body.
- Transport failures and "come back later" answers (502/503/504: a restart, a
  busy session, storage away) are retried with the *same* request until
  ``retry_for`` seconds pass, then :class:`Unreachable`. A step carries its
  ``seq``, so a retry after a restart (even one that hit while the step was in
  flight) is applied at most once. What no retry can fix (a URL that is not
  http(s), a host name that does not resolve) raises :class:`BadURL` at once.
- :meth:`Client.stream_steps` sends a run over the session's WebSocket,
  pipelined, and resumes on its own after a dropped connection.
"""

from __future__ import annotations

import asyncio
import json
import socket
import time
import uuid
from collections.abc import Callable, Coroutine, Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any, Generic, Literal, Self, TypedDict, TypeVar, cast

import httpx
from websockets.asyncio.client import connect as connect_async
from websockets.exceptions import ConnectionClosed, InvalidHandshake

from . import errors

T = TypeVar("T")
Step = Mapping[str, Any]  # a step as POST /steps takes it, without seq
ExportFormat = Literal["tum", "g2o", "csv"]
Landmarks = Literal["all", "sighted", "none"]

RETRY_STATUS = frozenset({502, 503, 504})
FIRST_BACKOFF = 0.05  # seconds; doubled after each failed try
MAX_BACKOFF = 1.0  # keeps a restarted service noticed within a second
STREAM_WINDOW = 32  # steps in flight on a stream


class ServiceError(Exception):
    """Any failure talking to the service: ``status`` (HTTP, if one came), ``code`` and ``problem`` (its body)."""

    def __init__(self, message: str, status: int | None = None, problem: Mapping[str, Any] | None = None) -> None:
        super().__init__(message)
        self.status = status
        self.problem: dict[str, Any] = dict(problem or {})
        self.code: str | None = self.problem.get("code")


class Unreachable(ServiceError):
    """No answer within the retry budget: the service is down or the URL is wrong."""


class BadURL(ServiceError):
    """The URL can never work: not http(s), malformed, or its host name does not resolve."""


class Unauthorized(ServiceError):
    """401/403, or a stream closed 4401: the API key is missing or not accepted."""


class NotFound(ServiceError):
    """404, or a stream closed 4404: no such session (deleted, or another key's)."""


class Rejected(ServiceError):
    """422 (or 415): the service refused the input; the message names the field. Nothing changed."""


class SeqConflict(ServiceError):
    """409: the step's seq is not the one the session takes next, or its body changed; see ``expected_seq``."""

    @property
    def expected_seq(self) -> int | None:
        return self.problem.get("expected_seq")


class IdempotencyConflict(ServiceError):
    """409: the Idempotency-Key was used for another request."""


class LimitExceeded(ServiceError):
    """413/408: above a size limit; ``limit`` names the variable that sets it (e.g. SLAM_MAX_BODY_BYTES)."""

    @property
    def limit(self) -> str | None:
        return self.problem.get("limit")


class QuotaExceeded(LimitExceeded):
    """429: a quota is used up (poses, landmarks, sessions, bytes); ``limit`` names it."""


class TooManyStreams(ServiceError):
    """A stream closed 4429: the tenant has SLAM_MAX_STREAMS open; close one, or wait."""


# The service's Problem codes, each to the exception a caller catches.
BY_CODE: dict[str, type[ServiceError]] = {
    errors.InvalidInput.code: Rejected,
    errors.UnsupportedMediaType.code: Rejected,
    errors.Unauthorized.code: Unauthorized,
    errors.SessionNotFound.code: NotFound,
    errors.SeqConflict.code: SeqConflict,
    errors.IdempotencyConflict.code: IdempotencyConflict,
    errors.LimitExceeded.code: LimitExceeded,
    errors.BodyTimeout.code: LimitExceeded,
    errors.QuotaExceeded.code: QuotaExceeded,
}
BY_STATUS: dict[int, type[ServiceError]] = {401: Unauthorized, 403: Unauthorized, 404: NotFound, 409: SeqConflict,
                                            413: LimitExceeded, 415: Rejected, 422: Rejected, 429: QuotaExceeded}
STREAM_CLOSES: dict[int, type[ServiceError]] = {4401: Unauthorized, 4404: NotFound, 4429: TooManyStreams}

# resolver answers that mean "no such name" (not "try again", EAI_AGAIN, which is retried)
NO_SUCH_HOST = frozenset(getattr(socket, name) for name in ("EAI_NONAME", "EAI_NODATA", "EAI_SERVICE")
                         if hasattr(socket, name))


class Health(TypedDict):
    status: str
    version: str


class Counts(TypedDict):
    steps: int
    poses: int
    landmarks: int


class Session(TypedDict, total=False):
    """A session as the service answers it: its settings with every default filled in (those of its
    ``model``), and, but in a list, its ``counts``."""

    id: str
    name: str | None
    created_at: float
    model: Literal["point", "se2"]
    initial_pose: list[float]
    motion_noise: float | list[float]
    measurement_noise: float | list[float]
    world_size: float | None
    noise_model: str  # point
    prior_noise: list[float]  # se2
    loop_closure_noise: list[float]  # se2
    robust: dict[str, Any] | None  # se2
    counts: Counts


class Factors(TypedDict):
    """Loop closures as [j, k] (step k's, to pose j) and sightings as [k, landmark id] (step k's)."""

    loop_closures: list[list[int]]
    measurements: list[list[int | str]]


class StepAnswer(TypedDict, total=False):
    """What a step is answered with: its ``seq``, the newest ``pose``, the ``landmarks`` asked for; where the
    step had sightings without ids, ``associations`` (per sighting, the id it was given; None: kept aside);
    where the session decides outliers (SE(2), ``robust: {"kernel": "tls"}``), ``rejected``: which of the
    step's own loop closures and sightings were judged outliers once it was applied."""

    seq: int
    pose: list[float]
    landmarks: dict[str, list[float]]
    associations: list[str | None]
    rejected: Factors


@dataclass(frozen=True)
class Outliers:
    """The factors a session judges outliers now: loop closures (j, k), sightings (k, landmark id)."""

    loop_closures: list[tuple[int, int]]
    measurements: list[tuple[int, str]]


@dataclass(frozen=True)
class Estimate:
    """The full μ: every pose in step order ([x, y] or [x, y, θ]), every landmark by id
    (as a string), and for SE(2) the loop closures as (j, k) pose pairs; ``outliers`` where the
    session decides them (SE(2) with ``robust: {"kernel": "tls"}``), else None."""

    poses: list[tuple[float, ...]]
    landmarks: dict[str, tuple[float, float]]
    loop_closures: list[tuple[int, int]]
    outliers: Outliers | None = None


def checked_url(url: str) -> httpx.URL:
    """``url`` parsed, or BadURL saying what is wrong with it."""
    try:
        parsed = httpx.URL(url)
    except httpx.InvalidURL as exc:
        raise BadURL(f"--url {url!r} is not a URL ({exc})") from None
    if parsed.scheme not in ("http", "https") or not parsed.host:
        raise BadURL(f"--url {url!r}: give http://HOST:PORT or https://HOST:PORT")
    if parsed.port is not None and not 0 < parsed.port < 65536:
        raise BadURL(f"--url {url!r}: port {parsed.port} is not in 1..65535")
    return parsed


def _no_such_host(exc: BaseException) -> bool:
    """Whether a transport error comes from the resolver saying the name does not exist."""
    cause: BaseException | None = exc
    while cause is not None:
        if isinstance(cause, socket.gaierror) and cause.errno in NO_SUCH_HOST:
            return True
        cause = cause.__cause__ or cause.__context__
    return False


def _body(response: httpx.Response) -> Any:
    try:
        return response.json()
    except ValueError:
        return response.text


def _detail(body: Any) -> Any:
    """A Problem's ``detail``; a plain body is its own detail."""
    return body.get("detail", body) if isinstance(body, dict) else body


def error_for(status: int | None, body: Any, where: str) -> ServiceError:
    """The exception an error answer (an HTTP one, or a stream's message) stands for."""
    problem = body if isinstance(body, dict) else {}
    kind = BY_CODE.get(str(problem.get("code")), BY_STATUS.get(status or 0, ServiceError))
    return kind(f"{where}: {status} {_detail(body)}", status, problem)


def _raise_for(response: httpx.Response) -> None:
    if response.status_code >= 400:
        where = f"{response.request.method} {response.request.url.path}"
        raise error_for(response.status_code, _body(response), where)


def _estimate(response: httpx.Response) -> Estimate:
    body = response.json()
    return Estimate(
        poses=[tuple(float(v) for v in pose) for pose in body["poses"]],
        landmarks={str(k): (float(x), float(y)) for k, (x, y) in body["landmarks"].items()},
        loop_closures=[(int(j), int(k)) for j, k in body.get("loop_closures", [])],
        outliers=_outliers(body["outliers"]) if "outliers" in body else None,
    )


def _outliers(body: Factors) -> Outliers:
    return Outliers(loop_closures=[(int(j), int(k)) for j, k in body["loop_closures"]],
                    measurements=[(int(k), str(i)) for k, i in body["measurements"]])


def _json(response: httpx.Response) -> Any:
    return response.json()


@dataclass(frozen=True)
class Call(Generic[T]):
    """One request, and how its answer is read: what both clients send."""

    method: str
    path: str
    read: Callable[[httpx.Response], T]
    params: dict[str, str] = field(default_factory=dict)
    json: Any = None
    headers: dict[str, str] = field(default_factory=dict)


class _Backoff:
    """The retry budget of one request: how long to wait before the next try, or Unreachable."""

    def __init__(self, retry_for: float, what: str) -> None:
        self.retry_for = retry_for
        self.what = what
        self.deadline = time.monotonic() + retry_for
        self.delay = FIRST_BACKOFF

    def progress(self) -> None:
        """Something got through: the budget starts again."""
        self.deadline = time.monotonic() + self.retry_for

    def next(self, failure: str) -> float:
        if time.monotonic() + self.delay > self.deadline:
            raise Unreachable(f"{self.what}: no answer within {self.retry_for:g} s (last: {failure})")
        delay, self.delay = self.delay, min(self.delay * 2.0, MAX_BACKOFF)
        return delay


class _Stream:
    """A run's progress over a stream: what to send next, and each answer's check. Knows no transport."""

    def __init__(self, session_id: str, steps: Sequence[Step], window: int) -> None:
        self.session_id = session_id
        self.steps = steps
        self.window = window
        self.done = 0  # steps the session is known to hold
        self.sent = 0

    def resume(self, held: int) -> None:
        """A new connection: the session holds ``held`` steps; send from there."""
        self.done = self.sent = held

    def to_send(self) -> list[str]:
        stop = min(len(self.steps), self.done + self.window)
        messages = [json.dumps({"seq": seq, **self.steps[seq]}) for seq in range(self.sent, stop)]
        self.sent = max(self.sent, stop)
        return messages

    def answered(self, text: str | bytes) -> StepAnswer:
        answer = json.loads(text)
        if "status" in answer:
            raise error_for(answer["status"], answer, f"stream of {self.session_id}")
        self.done = answer["seq"] + 1
        return cast(StepAnswer, answer)

    def closed(self, exc: ConnectionClosed) -> str:
        """What a closed connection means: an exception for what no retry fixes, else the failure to retry on."""
        if exc.rcvd is not None and exc.rcvd.code in STREAM_CLOSES:
            code = exc.rcvd.code
            raise STREAM_CLOSES[code](f"stream of {self.session_id}: {exc.rcvd.reason}", code)
        return f"connection closed ({exc})"

    def finished(self) -> bool:
        return self.done >= len(self.steps)


def _run(work: Coroutine[Any, Any, None]) -> None:
    """``work`` run to its end: on a loop of its own here, or, where this thread runs one already (a
    notebook's), in a thread of its own."""
    try:
        asyncio.get_running_loop()
    except RuntimeError:
        asyncio.run(work)  # here, so that Ctrl-C interrupts it
        return
    with ThreadPoolExecutor(1) as pool:
        pool.submit(asyncio.run, work).result()


class _Base:
    """What both clients hold: the URL, the key, the budgets; and how an answer is judged."""

    def __init__(self, url: str, api_key: str | None, timeout: float, retry_for: float) -> None:
        self.url = checked_url(url.rstrip("/"))
        self.api_key = api_key
        self.headers = {"Authorization": f"Bearer {api_key}"} if api_key else {}
        self.timeout = httpx.Timeout(timeout)
        self.retry_for = retry_for
        self.retries = 0  # requests sent again so far, for the caller's summary

    def stream_url(self, session_id: str) -> str:
        return f"{str(self.url).replace('http', 'ws', 1)}/sessions/{session_id}/stream?landmarks=none"

    def _failure(self, method: str, path: str, response: httpx.Response | None, exc: Exception | None) -> str:
        """What to retry on (a 502/503/504 or a transport error); raises what no retry fixes."""
        if response is not None:
            if response.status_code not in RETRY_STATUS:
                _raise_for(response)
                return ""
            return f"{response.status_code} {_detail(_body(response))}"
        if exc is not None and _no_such_host(exc):
            raise BadURL(f"{method} {path}: the host {self.url.host!r} does not resolve ({exc})") from None
        return f"{type(exc).__name__}: {exc}"


class Calls:
    """The API as calls, built once for both clients: each of their methods sends one (``send``)."""

    @staticmethod
    def health() -> Call[Health]:
        return Call("GET", "/healthz", _json)

    @staticmethod
    def create_session(
        settings: Mapping[str, Any] | None, name: str | None, idempotency_key: str | None
    ) -> Call[Session]:
        """With an Idempotency-Key (a new one unless given), so that a retry after a lost answer makes no
        second session."""
        body = {**(settings or {}), **({"name": name} if name is not None else {})}
        key = idempotency_key or uuid.uuid4().hex
        return Call("POST", "/sessions", _json, json=body, headers={"Idempotency-Key": key})

    @staticmethod
    def session(session_id: str) -> Call[Session]:
        return Call("GET", f"/sessions/{session_id}", _json)

    @staticmethod
    def sessions() -> Call[list[Session]]:
        return Call("GET", "/sessions", _json)

    @staticmethod
    def delete_session(session_id: str) -> Call[None]:
        return Call("DELETE", f"/sessions/{session_id}", lambda response: None)

    @staticmethod
    def post_step(session_id: str, seq: int, step: Step, landmarks: Landmarks) -> Call[StepAnswer]:
        params: dict[str, str] = {} if landmarks == "all" else {"landmarks": landmarks}
        return Call("POST", f"/sessions/{session_id}/steps", _json, params=params, json={"seq": seq, **step})

    @staticmethod
    def estimate(session_id: str) -> Call[Estimate]:
        return Call("GET", f"/sessions/{session_id}/estimate", _estimate)

    @staticmethod
    def export(session_id: str, fmt: ExportFormat) -> Call[str]:
        return Call("GET", f"/sessions/{session_id}/export", lambda response: response.text, params={"format": fmt})


class Client(_Base):
    """One service at ``url``, blocking; use as a context manager to close its connections.

    ``transport`` replaces the network (tests pass an ``httpx.MockTransport``).
    """

    def __init__(self, url: str, *, api_key: str | None = None, timeout: float = 10.0, retry_for: float = 60.0,
                 transport: httpx.BaseTransport | None = None) -> None:
        super().__init__(url, api_key, timeout, retry_for)
        self._http = httpx.Client(base_url=self.url, headers=self.headers, timeout=self.timeout, transport=transport)

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        self._http.close()

    def send(self, call: Call[T]) -> T:
        """``call`` sent, retried on 502/503/504 and transport errors within ``retry_for``; its answer read."""
        backoff = _Backoff(self.retry_for, f"{call.method} {call.path}")
        while True:
            try:
                response = self._http.request(call.method, call.path, params=call.params, json=call.json,
                                              headers=call.headers)
                failure = self._failure(call.method, call.path, response, None)
            except httpx.TransportError as exc:  # refused, reset, timed out: try again
                failure = self._failure(call.method, call.path, None, exc)
            if not failure:
                return call.read(response)
            time.sleep(backoff.next(failure))
            self.retries += 1

    def health(self) -> Health:
        return self.send(Calls.health())

    def create_session(
        self, settings: Mapping[str, Any] | None = None, *, name: str | None = None,
        idempotency_key: str | None = None,
    ) -> Session:
        """A new session of the ``settings`` POST /sessions takes (``{"model": "se2"}``, ...; what is left
        out is the service's default); the answer, its ``id`` a string."""
        return self.send(Calls.create_session(settings, name, idempotency_key))

    def session(self, session_id: str) -> Session:
        """The session's settings and ``counts``."""
        return self.send(Calls.session(session_id))

    def sessions(self) -> list[Session]:
        return self.send(Calls.sessions())

    def delete_session(self, session_id: str) -> None:
        self.send(Calls.delete_session(session_id))

    def post_step(
        self, session_id: str, seq: int, step: Step, *, landmarks: Landmarks = "all"
    ) -> StepAnswer:
        """Apply step ``seq``; ``landmarks`` as ``?landmarks=`` (a long run need not carry every landmark
        back on every step). A retry of the same seq and step answers the first answer again."""
        return self.send(Calls.post_step(session_id, seq, step, landmarks))

    def estimate(self, session_id: str) -> Estimate:
        return self.send(Calls.estimate(session_id))

    def export(self, session_id: str, fmt: ExportFormat) -> str:
        """The map as a file's text: ``tum`` (evo), ``g2o`` (GTSAM's readG2o), ``csv`` (docs/export.md)."""
        return self.send(Calls.export(session_id, fmt))

    def stream_steps(
        self, session_id: str, steps: Sequence[Step], *, window: int = STREAM_WINDOW,
        advanced: Callable[[], None] = lambda: None, answered: Callable[[StepAnswer], None] = lambda answer: None,
    ) -> None:
        """:meth:`AsyncClient.stream_steps` (one implementation), run to its end on an event loop of its own."""

        async def streamed() -> None:
            async with AsyncClient(str(self.url), api_key=self.api_key, timeout=self.timeout.read or 10.0,
                                   retry_for=self.retry_for) as client:
                try:
                    await client.stream_steps(session_id, steps, window=window, advanced=advanced,
                                              answered=answered)
                finally:
                    self.retries += client.retries

        _run(streamed())


class AsyncClient(_Base):
    """:class:`Client` for asyncio: the same calls, awaited; ``async with`` closes its connections."""

    def __init__(self, url: str, *, api_key: str | None = None, timeout: float = 10.0, retry_for: float = 60.0,
                 transport: httpx.AsyncBaseTransport | None = None) -> None:
        super().__init__(url, api_key, timeout, retry_for)
        self._http = httpx.AsyncClient(base_url=self.url, headers=self.headers, timeout=self.timeout,
                                       transport=transport)

    async def __aenter__(self) -> Self:
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.close()

    async def close(self) -> None:
        await self._http.aclose()

    async def send(self, call: Call[T]) -> T:
        """As :meth:`Client.send`, awaiting instead of blocking."""
        backoff = _Backoff(self.retry_for, f"{call.method} {call.path}")
        while True:
            try:
                response = await self._http.request(call.method, call.path, params=call.params, json=call.json,
                                                    headers=call.headers)
                failure = self._failure(call.method, call.path, response, None)
            except httpx.TransportError as exc:
                failure = self._failure(call.method, call.path, None, exc)
            if not failure:
                return call.read(response)
            await asyncio.sleep(backoff.next(failure))
            self.retries += 1

    async def health(self) -> Health:
        return await self.send(Calls.health())

    async def create_session(
        self, settings: Mapping[str, Any] | None = None, *, name: str | None = None,
        idempotency_key: str | None = None,
    ) -> Session:
        return await self.send(Calls.create_session(settings, name, idempotency_key))

    async def session(self, session_id: str) -> Session:
        return await self.send(Calls.session(session_id))

    async def sessions(self) -> list[Session]:
        return await self.send(Calls.sessions())

    async def delete_session(self, session_id: str) -> None:
        await self.send(Calls.delete_session(session_id))

    async def post_step(
        self, session_id: str, seq: int, step: Step, *, landmarks: Landmarks = "all"
    ) -> StepAnswer:
        return await self.send(Calls.post_step(session_id, seq, step, landmarks))

    async def estimate(self, session_id: str) -> Estimate:
        return await self.send(Calls.estimate(session_id))

    async def export(self, session_id: str, fmt: ExportFormat) -> str:
        return await self.send(Calls.export(session_id, fmt))

    async def stream_steps(
        self, session_id: str, steps: Sequence[Step], *, window: int = STREAM_WINDOW,
        advanced: Callable[[], None] = lambda: None, answered: Callable[[StepAnswer], None] = lambda answer: None,
    ) -> None:
        """Send ``steps`` (from seq 0) over the session's WebSocket, ``window`` of them in flight at most,
        each answered after its commit. A dropped connection (a restart, a crash of the service) is
        opened again and the run resumes where the session is, until ``retry_for`` passes without
        progress; what is acknowledged is never sent twice. ``advanced`` is called per step answered,
        ``answered`` with its answer (as :meth:`post_step` returns it). A step the session held when a
        connection was opened again, but whose answer was lost with the old one, is not answered here:
        :meth:`post_step` of its seq and step answers it (a retry)."""
        run = _Stream(session_id, steps, window)
        backoff = _Backoff(self.retry_for, f"stream of {session_id}")
        while not run.finished():
            try:
                run.resume((await self.session(session_id))["counts"]["steps"])
                async with connect_async(self.stream_url(session_id), additional_headers=self.headers,
                                         open_timeout=self.timeout.connect) as ws:
                    while not run.finished():
                        for message in run.to_send():
                            await ws.send(message)
                        answer = run.answered(await asyncio.wait_for(ws.recv(), self.timeout.read))
                        backoff.progress()
                        answered(answer)
                        advanced()
                return
            except ConnectionClosed as exc:
                failure = run.closed(exc)
            except (OSError, TimeoutError, InvalidHandshake) as exc:
                failure = f"{type(exc).__name__}: {exc}"
            await asyncio.sleep(backoff.next(failure))
            self.retries += 1
