"""Every error as its HTTP status and a Problem body: ``{"detail", "code", ...}``.

The one place that knows HTTP statuses: each :class:`~slam_service.errors.SlamError`
code maps to one here. FastAPI's own failures (a body that is not JSON, a shape
pydantic refuses, an unknown route) are answered in the same form.
"""

from __future__ import annotations

from collections.abc import Sequence
from http import HTTPStatus
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from pydantic import ValidationError
from starlette.exceptions import HTTPException

from ..errors import (
    CODES,
    BodyTimeout,
    IdempotencyConflict,
    InvalidInput,
    LimitExceeded,
    QuotaExceeded,
    SeqConflict,
    SessionBusy,
    SessionNotFound,
    SlamError,
    StorageUnavailable,
    Unauthorized,
    UnsupportedByModel,
    UnsupportedMediaType,
)

STATUS: dict[type[SlamError], int] = {
    InvalidInput: 422,
    UnsupportedMediaType: 415,
    Unauthorized: 401,
    SessionNotFound: 404,
    SeqConflict: 409,
    IdempotencyConflict: 409,
    UnsupportedByModel: 409,  # the session's model, fixed when it was made, has no such thing
    LimitExceeded: 413,
    QuotaExceeded: 429,
    BodyTimeout: 408,
    SessionBusy: 503,
    StorageUnavailable: 503,
}
assert set(STATUS) == set(CODES), "every error has its status"

RETRY_AFTER = "1"  # seconds; a busy session is usually free again within a step or two
STORAGE_RETRY_AFTER = "5"  # seconds; a full or read-only disk takes someone's action
HEADERS: dict[type[SlamError], dict[str, str]] = {
    Unauthorized: {"WWW-Authenticate": "Bearer"},
    SessionBusy: {"Retry-After": RETRY_AFTER},
    StorageUnavailable: {"Retry-After": STORAGE_RETRY_AFTER},
}
# The codes of FastAPI's own answers (an unknown route, a wrong method), by status.
HTTP_CODES = {status: HTTPStatus(status).phrase.lower().replace(" ", "_") for status in (404, 405)}
ALL_CODES = sorted({kind.code for kind in CODES} | set(HTTP_CODES.values()))
JSON_TYPES = ("application/json",)


def _kind(error: SlamError) -> type[SlamError]:
    return next(kind for kind in type(error).__mro__ if kind in STATUS)


def problem_body(error: SlamError) -> tuple[int, dict[str, Any]]:
    """``error``'s HTTP status and Problem body."""
    return STATUS[_kind(error)], {"detail": detail(error), "code": error.code, **error.fields()}


def problem(request: Request, error: SlamError) -> JSONResponse:
    """The answer to ``error``; a limit's is noted for the request's log line and metrics."""
    if isinstance(error, LimitExceeded):
        request.scope.setdefault("state", {})["rejected"] = error.limit
    status, body = problem_body(error)
    return JSONResponse(body, status_code=status, headers=HEADERS.get(_kind(error)))


def detail(error: SlamError) -> str:
    if isinstance(error, StorageUnavailable):
        # Nothing was acknowledged: the client may retry the same seq. The database's own
        # words, without the store's (which name the file: the server's business, not the client's).
        cause = error.__cause__ or error
        return f"storage failed: {cause}; nothing was changed, send the same request again later"
    return str(error)


MODEL_TAGS = ("point", "se2")  # pydantic names the union member a body was read as; the field is what matters


def field_of(loc: tuple[str | int, ...]) -> str:
    """("body", "measurements", 0, 1) -> "measurements[0][1]"; ("body", "se2", "robust") -> "robust"."""
    name = ""
    parts = loc[1:] if loc[:1] in (("body",), ("query",), ("path",)) else loc
    if loc[:1] == ("body",) and parts[:1] and parts[0] in MODEL_TAGS:
        parts = parts[1:]
    for part in parts:
        name += f"[{part}]" if isinstance(part, int) else (f".{part}" if name else str(part))
    return name or "body"


def _is_json(content_type: str) -> bool:
    media = content_type.split(";")[0].strip().lower()
    return media in JSON_TYPES or media.endswith("+json")


def not_json(content_type: str | None) -> UnsupportedMediaType | None:
    """The refusal of a body sent with ``content_type`` (a header's value, None: none), unless it says JSON."""
    if _is_json(content_type or ""):
        return None
    came = f"it came as {content_type!r}" if content_type else "it came with none"
    return UnsupportedMediaType(f"send the body as JSON with the header 'content-type: application/json' ({came})")


async def _invalid_request(request: Request, error: RequestValidationError) -> JSONResponse:
    refused = not_json(request.headers.get("content-type"))
    if refused is not None and any(e["loc"][:1] == ("body",) for e in error.errors()):
        return problem(request, refused)
    return problem(request, invalid(error.errors()))


def invalid(errors: Sequence[Any], what: str = "body") -> InvalidInput:
    """pydantic's (or FastAPI's) validation errors as one InvalidInput naming each field."""
    return InvalidInput("; ".join(
        f"{what} is not valid JSON: {e['ctx']['error']}" if e["type"] == "json_invalid"
        else f"{field_of(tuple(e['loc']))}: {e['msg']}"
        for e in errors
    ))


def invalid_in(error: ValidationError, where: str, what: str = "body") -> InvalidInput:
    """pydantic's errors of a model read by hand from the request's ``where`` ("body", "query"), named as
    FastAPI's own are (its locations begin with ``where``)."""
    return invalid([{**e, "loc": (where, *e["loc"])} for e in error.errors()], what)


async def _slam_error(request: Request, error: SlamError) -> JSONResponse:
    return problem(request, error)


async def _http_error(request: Request, error: HTTPException) -> JSONResponse:
    # FastAPI answers a body it cannot decode at all (not UTF-8, nested too deep, an
    # integer of thousands of digits) with a bare 400; it is malformed JSON like any other.
    cause = error.__cause__
    if isinstance(cause, SlamError):  # raised inside the body's reading (bodies.py)
        return problem(request, cause)
    if error.status_code == 400 and cause is not None:
        return problem(request, InvalidInput(f"body is not valid JSON: {cause}"))
    code = HTTP_CODES.get(error.status_code, HTTPStatus(error.status_code).phrase.lower().replace(" ", "_"))
    return JSONResponse(
        {"detail": error.detail, "code": code}, status_code=error.status_code, headers=getattr(error, "headers", None)
    )


def install(app: FastAPI) -> None:
    app.add_exception_handler(RequestValidationError, _invalid_request)  # type: ignore[arg-type]
    app.add_exception_handler(SlamError, _slam_error)  # type: ignore[arg-type]
    app.add_exception_handler(HTTPException, _http_error)  # type: ignore[arg-type]
