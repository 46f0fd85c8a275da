"""A small typed client for the slam-service HTTP API (issue 3's contract).

Each failure a caller can act on has its own exception. Transport failures and
"come back later" answers (502/503/504) are retried with the *same* request until
``retry_for`` seconds have passed: a step carries its ``seq``, so a retry after a
restart (even one that hit while the step was in flight) is applied at most once.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import httpx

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


@dataclass(frozen=True)
class Estimate:
    """The full μ: every pose in step order, every landmark by id (as a string)."""

    poses: list[tuple[float, float]]
    landmarks: dict[str, tuple[float, float]]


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
        self._http = httpx.Client(
            base_url=url.rstrip("/"), headers=headers, timeout=timeout, transport=transport
        )
        self.retry_for = retry_for
        self.retries = 0  # requests sent again so far, for the caller's summary

    def __enter__(self) -> "ServiceClient":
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

    def session(self, session_id: str) -> dict[str, Any]:
        return self._request("GET", f"/sessions/{session_id}").json()

    def post_step(self, session_id: str, seq: int, step: dict[str, Any]) -> dict[str, Any]:
        """Apply step ``seq`` (``measurements``, ``motion``, optionally ``motion_noise``)."""
        return self._request("POST", f"/sessions/{session_id}/steps", json={"seq": seq, **step}).json()

    def estimate(self, session_id: str) -> Estimate:
        body = self._request("GET", f"/sessions/{session_id}/estimate").json()
        return Estimate(
            poses=[(float(x), float(y)) for x, y in body["poses"]],
            landmarks={str(k): (float(x), float(y)) for k, (x, y) in body["landmarks"].items()},
        )
