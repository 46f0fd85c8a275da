"""Each failure a caller can act on, as its HTTP status and a body naming the cause."""

from __future__ import annotations

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.exception_handlers import http_exception_handler
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException

from ..access import Unauthorized
from ..engine import InvalidInput
from ..limits import LimitExceeded
from ..sessions import SeqConflict, SessionBusy, SessionNotFound, TooLarge
from ..store import StoreError

RETRY_AFTER = "1"  # seconds; a busy session is usually free again within a step or two


def rejected(request: Request, limit: str, status: int, message: str) -> JSONResponse:
    """A limit's answer, which names it; the request's log line and metrics say which too."""
    request.scope.setdefault("state", {})["rejected"] = limit
    return JSONResponse({"detail": message, "limit": f"SLAM_{limit.upper()}"}, status_code=status)


def _field(loc: tuple) -> str:
    """("body", "measurements", 0, 1) -> "measurements[0][1]"."""
    name = ""
    for part in loc[1:] if loc[:1] in (("body",), ("query",), ("path",)) else loc:
        name += f"[{part}]" if isinstance(part, int) else (f".{part}" if name else str(part))
    return name or "body"


async def _invalid_request(request: Request, error: RequestValidationError) -> JSONResponse:
    problems = [
        f"body is not valid JSON: {e['ctx']['error']}" if e["type"] == "json_invalid"
        else f"{_field(tuple(e['loc']))}: {e['msg']}"
        for e in error.errors()
    ]
    return JSONResponse({"detail": "; ".join(problems)}, status_code=422)


async def _invalid_input(request: Request, error: InvalidInput) -> JSONResponse:
    return JSONResponse({"detail": str(error)}, status_code=422)


async def _not_found(request: Request, error: SessionNotFound) -> JSONResponse:
    return JSONResponse({"detail": str(error)}, status_code=404)


async def _conflict(request: Request, error: SeqConflict) -> JSONResponse:
    body = {"detail": str(error), "seq": error.seq, "expected_seq": error.expected_seq}
    return JSONResponse(body, status_code=409)


async def _too_large(request: Request, error: TooLarge) -> JSONResponse:
    return JSONResponse({"detail": str(error)}, status_code=413)


async def _unauthorized(request: Request, error: Unauthorized) -> JSONResponse:
    return JSONResponse({"detail": str(error)}, status_code=401, headers={"WWW-Authenticate": "Bearer"})


async def _limit(request: Request, error: LimitExceeded) -> JSONResponse:
    return rejected(request, error.limit, error.status, str(error))


async def _busy(request: Request, error: SessionBusy) -> JSONResponse:
    return JSONResponse({"detail": str(error)}, status_code=503, headers={"Retry-After": RETRY_AFTER})


async def _undecodable(request: Request, error: HTTPException) -> JSONResponse:
    # FastAPI answers a body it cannot decode at all (not UTF-8, nested too deep, an
    # integer of thousands of digits) with a bare 400; it is malformed JSON like any other.
    if error.status_code == 400 and error.__cause__ is not None:
        return JSONResponse({"detail": f"body is not valid JSON: {error.__cause__}"}, status_code=422)
    return await http_exception_handler(request, error)


STORAGE_RETRY_AFTER = "5"  # seconds; a full or read-only disk takes someone's action


async def _store_failed(request: Request, error: StoreError) -> JSONResponse:
    # Nothing was acknowledged: the client may retry the same seq. SQLite's own words,
    # without the store's (which name the file: the server's business, not the client's).
    cause = error.__cause__ or error
    detail = f"storage failed: {cause}; nothing was changed, send the same request again later"
    return JSONResponse({"detail": detail}, status_code=503, headers={"Retry-After": STORAGE_RETRY_AFTER})


def install(app: FastAPI) -> None:
    app.add_exception_handler(RequestValidationError, _invalid_request)  # type: ignore[arg-type]
    app.add_exception_handler(InvalidInput, _invalid_input)  # type: ignore[arg-type]
    app.add_exception_handler(SessionNotFound, _not_found)  # type: ignore[arg-type]
    app.add_exception_handler(SeqConflict, _conflict)  # type: ignore[arg-type]
    app.add_exception_handler(TooLarge, _too_large)  # type: ignore[arg-type]
    app.add_exception_handler(StoreError, _store_failed)  # type: ignore[arg-type]
    app.add_exception_handler(HTTPException, _undecodable)  # type: ignore[arg-type]
    app.add_exception_handler(Unauthorized, _unauthorized)  # type: ignore[arg-type]
    app.add_exception_handler(LimitExceeded, _limit)  # type: ignore[arg-type]
    app.add_exception_handler(SessionBusy, _busy)  # type: ignore[arg-type]
