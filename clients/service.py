"""A small typed client for the slam-service HTTP API, both models (point and SE(2)).

Each failure a caller can act on has its own exception. Transport failures and
"come back later" answers (502/503/504) are retried with the *same* request until
``retry_for`` seconds have passed: a step carries its ``seq``, so a retry after a
restart (even one that hit while the step was in flight) is applied at most once.
:meth:`ServiceClient.stream_steps` sends a run over the session's WebSocket instead,
pipelined, and resumes on its own after a dropped connection.
What no retry can fix (a URL that is not http(s), malformed, or whose host name
does not resolve) raises :class:`BadURL` at once.
"""

from __future__ import annotations

import json
import socket
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Self, TypedDict

import httpx
from websockets.exceptions import ConnectionClosed, InvalidHandshake
from websockets.sync.client import connect

RETRY_STATUS = frozenset({502, 503, 504})
FIRST_BACKOFF = 0.05  # seconds; doubled after each failed try
MAX_BACKOFF = 1.0  # keeps a restarted service noticed within a second


class ServiceError(Exception):
    """Any failure talking to the service; ``status`` is the HTTP status, if one came."""

    def __init__(self, message: str, status: int | None = None) -> None:
        super().__init__(message)
        self.status = status


class Unreachable(ServiceError):
    """No answer within the retry budget: the service is down or the URL is wrong."""


class BadURL(ServiceError):
    """The URL can never work: not http(s), malformed, or its host name does not resolve."""


class Unauthorized(ServiceError):
    """401/403: the API key is missing or not accepted."""


class NotFound(ServiceError):
    """404: no such session (deleted, or another service's id)."""


class Rejected(ServiceError):
    """422: the service refused the input; the message names the field."""


class SeqConflict(ServiceError):
    """409: the step's seq is not the one the session takes next, or its body changed."""

    def __init__(self, message: str, expected_seq: int | None) -> None:
        super().__init__(message, 409)
        self.expected_seq = expected_seq


class Robust(TypedDict):
    """A robust kernel on the loop closures, e.g. ``{"kernel": "cauchy", "scale": 1.0}``."""

    kernel: str
    scale: float


# resolver answers that mean "no such name" (not "try again", EAI_AGAIN, which is retried)
NO_SUCH_HOST = frozenset(getattr(socket, name) for name in ("EAI_NONAME", "EAI_NODATA", "EAI_SERVICE")
                         if hasattr(socket, name))


@dataclass(frozen=True)
class Estimate:
    """The full μ: every pose in step order ([x, y] or [x, y, θ]), every landmark by id
    (as a string), and for SE(2) the loop closures as (j, k) pose pairs."""

    poses: list[tuple[float, ...]]
    landmarks: dict[str, tuple[float, float]]
    loop_closures: list[tuple[int, int]]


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
    """FastAPI puts the error under ``detail``; a plain body is its own detail."""
    return body.get("detail", body) if isinstance(body, dict) else body


def _raise_for(response: httpx.Response) -> None:
    status = response.status_code
    if status < 400:
        return
    body = _body(response)
    detail = _detail(body)
    message = f"{response.request.method} {response.request.url.path}: {status} {detail}"
    if status in (401, 403):
        raise Unauthorized(message, status)
    if status == 404:
        raise NotFound(message, status)
    if status == 409:
        # expected_seq at the top of the body, or inside FastAPI's detail
        found = [d["expected_seq"] for d in (body, detail) if isinstance(d, dict) and "expected_seq" in d]
        raise SeqConflict(message, found[0] if found else None)
    if status == 422:
        raise Rejected(message, status)
    raise ServiceError(message, status)


STREAM_CLOSES: dict[int, type[ServiceError]] = {4401: Unauthorized, 4404: NotFound, 4429: ServiceError}


def _raise_stream(answer: dict[str, Any], session_id: str) -> None:
    """A stream's error message as the exception the same answer to a POST raises."""
    status = answer["status"]
    message = f"stream of {session_id}: {status} {answer.get('detail')}"
    if status == 409:
        raise SeqConflict(message, answer.get("expected_seq"))
    if status == 422:
        raise Rejected(message, status)
    raise ServiceError(message, status)


class ServiceClient:
    """One service at ``url``; use as a context manager to close its connections."""

    def __init__(
        self,
        url: str,
        *,
        api_key: str | None = None,
        timeout: float = 10.0,
        retry_for: float = 60.0,
        transport: httpx.BaseTransport | None = None,
    ) -> None:
        """``transport`` replaces the network (tests pass an ``httpx.MockTransport``)."""
        headers = {"Authorization": f"Bearer {api_key}"} if api_key else {}
        self.url = checked_url(url.rstrip("/"))
        self._http = httpx.Client(base_url=self.url, headers=headers, timeout=timeout, transport=transport)
        self.retry_for = retry_for
        self.retries = 0  # requests sent again so far, for the caller's summary

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        self._http.close()

    def _request(self, method: str, path: str, **kwargs: Any) -> httpx.Response:
        deadline = time.monotonic() + self.retry_for
        backoff = FIRST_BACKOFF
        while True:
            try:
                response = self._http.request(method, path, **kwargs)
                if response.status_code not in RETRY_STATUS:
                    _raise_for(response)
                    return response
                failure = f"{response.status_code} {_detail(_body(response))}"
            except httpx.TransportError as exc:  # refused, reset, timed out: try again
                if _no_such_host(exc):
                    raise BadURL(f"{method} {path}: the host {self.url.host!r} does not resolve ({exc})") from None
                failure = f"{type(exc).__name__}: {exc}"
            if time.monotonic() + backoff > deadline:
                raise Unreachable(
                    f"{method} {path}: no answer within {self.retry_for:g} s (last: {failure})"
                )
            time.sleep(backoff)
            backoff = min(backoff * 2.0, MAX_BACKOFF)
            self.retries += 1

    def health(self) -> dict[str, Any]:
        return self._request("GET", "/healthz").json()

    def create_session(
        self,
        *,
        world_size: float,
        motion_noise: float,
        measurement_noise: float,
        noise_model: str = "seed",
        initial_pose: tuple[float, float] | None = None,
        name: str | None = None,
    ) -> dict[str, Any]:
        """The new session (its ``id`` a string)."""
        body: dict[str, Any] = {
            "world_size": world_size,
            "motion_noise": motion_noise,
            "measurement_noise": measurement_noise,
            "noise_model": noise_model,
        }
        if initial_pose is not None:
            body["initial_pose"] = list(initial_pose)
        if name is not None:
            body["name"] = name
        return self._request("POST", "/sessions", json=body).json()

    def create_se2_session(
        self,
        *,
        initial_pose: Sequence[float],
        motion_noise: Sequence[float],
        measurement_noise: Sequence[float] | None = None,
        loop_closure_noise: Sequence[float] | None = None,
        prior_noise: Sequence[float] | None = None,
        robust: Robust | None = None,
        world_size: float | None = None,
        name: str | None = None,
    ) -> dict[str, Any]:
        """A new ``"model": "se2"`` session: poses [x, y, θ], noises as standard deviations
        (``motion_noise`` and ``loop_closure_noise`` [σx, σy, σθ], ``measurement_noise``
        [σrange, σbearing]); what is None is left to the service's default."""
        body: dict[str, Any] = {"model": "se2", "initial_pose": list(initial_pose),
                                "motion_noise": list(motion_noise), "robust": robust}
        optional = {"measurement_noise": measurement_noise, "loop_closure_noise": loop_closure_noise,
                    "prior_noise": prior_noise}
        body.update({key: list(value) for key, value in optional.items() if value is not None})
        if world_size is not None:
            body["world_size"] = world_size
        if name is not None:
            body["name"] = name
        return self._request("POST", "/sessions", json=body).json()

    def session(self, session_id: str) -> dict[str, Any]:
        return self._request("GET", f"/sessions/{session_id}").json()

    def post_step(
        self, session_id: str, seq: int, step: dict[str, Any], *, landmarks: bool = True
    ) -> dict[str, Any]:
        """Apply step ``seq`` (``measurements``, ``motion``, and for SE(2) ``loop_closures``;
        for the point model optionally ``motion_noise``). ``landmarks=False`` asks for an
        answer with only ``seq`` and ``pose`` (``?landmarks=none``): a long run need not
        carry every landmark back on every step."""
        params = {} if landmarks else {"landmarks": "none"}
        return self._request(
            "POST", f"/sessions/{session_id}/steps", params=params, json={"seq": seq, **step}
        ).json()

    def stream_steps(
        self,
        session_id: str,
        steps: Sequence[dict[str, Any]],
        *,
        window: int = 32,
        advanced: Callable[[], None] = lambda: None,
    ) -> None:
        """Send ``steps`` (from seq 0) over the session's WebSocket, ``window`` of them in flight at most,
        each answered after its commit. A dropped connection (a restart, a crash of the service) is
        opened again and the run resumes where the session is, until ``retry_for`` passes without
        progress; what is acknowledged is never sent twice. ``advanced`` is called per step answered."""
        url = f"{str(self.url).replace('http', 'ws', 1)}/sessions/{session_id}/stream?landmarks=none"
        key = self._http.headers.get("Authorization")
        headers = {"Authorization": key} if key else {}
        done = 0  # steps the session is known to hold
        deadline = time.monotonic() + self.retry_for
        backoff = FIRST_BACKOFF
        while done < len(steps):
            try:
                done = self.session(session_id)["counts"]["steps"]  # where to resume: the session says
                with connect(url, additional_headers=headers, open_timeout=self._http.timeout.connect) as ws:
                    sent = done
                    while done < len(steps):
                        while sent < len(steps) and sent - done < window:
                            ws.send(json.dumps({"seq": sent, **steps[sent]}))
                            sent += 1
                        answer = json.loads(ws.recv(timeout=self._http.timeout.read))
                        if "status" in answer:
                            _raise_stream(answer, session_id)
                        done = answer["seq"] + 1
                        deadline = time.monotonic() + self.retry_for  # progress: the window starts again
                        advanced()
            except ConnectionClosed as exc:
                if exc.rcvd is not None and exc.rcvd.code in STREAM_CLOSES:
                    code = exc.rcvd.code
                    raise STREAM_CLOSES[code](f"stream of {session_id}: {exc.rcvd.reason}", code) from None
                failure = f"connection closed ({exc})"
            except (OSError, TimeoutError, InvalidHandshake) as exc:
                failure = f"{type(exc).__name__}: {exc}"
            else:
                return
            if time.monotonic() + backoff > deadline:
                raise Unreachable(f"stream of {session_id}: no progress within {self.retry_for:g} s (last: {failure})")
            time.sleep(backoff)
            backoff = min(backoff * 2.0, MAX_BACKOFF)
            self.retries += 1

    def estimate(self, session_id: str) -> Estimate:
        body = self._request("GET", f"/sessions/{session_id}/estimate").json()
        return Estimate(
            poses=[tuple(float(v) for v in pose) for pose in body["poses"]],
            landmarks={str(k): (float(x), float(y)) for k, (x, y) in body["landmarks"].items()},
            loop_closures=[(int(j), int(k)) for j, k in body.get("loop_closures", [])],
        )
