"""The HTTP interface. Each route validates, calls the sessions of its key, and answers.

Answers are built as plain dicts and sent as :class:`Answer`: the models in
``schemas`` document them, but validating our own output again on every step
would cost more than the step.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Coroutine
from typing import Annotated, Any

import numpy as np
import pydantic_core
from fastapi import APIRouter, Body, Depends, Header, Query, Request, Response
from fastapi.responses import PlainTextResponse
from fastapi.routing import APIRoute
from pydantic import ValidationError

from .. import __version__, export
from ..config import Config
from ..errors import InvalidInput
from ..sessions import Estimate, Landmarks, LiveSession, Registry, StepResult, TenantSessions
from ..store import SessionRecord
from . import deps
from .errors import invalid_in, not_json
from .schemas import (
    DATA_EXAMPLE,
    LANDMARKS_CHOICE,
    Conflict,
    EstimateOut,
    Health,
    InformationOut,
    Limited,
    Problem,
    SessionDetail,
    SessionIn,
    SessionOut,
    StepIn,
    StepOptions,
    StepOut,
    step_of_json,
)

router = APIRouter()

# Starlette's Answer encoding, for an answer that holds NaN or Infinity: it refuses them (a 500),
# as no JSON parser reads them
_strict = json.JSONEncoder(ensure_ascii=False, allow_nan=False, separators=(",", ":")).encode


def encode(body: Any) -> bytes:
    """``body`` as compact UTF-8 JSON, each float written so that it reads back as the same float.

    pydantic-core's encoder (Rust), about six times Python's json on an answer of floats (36 µs
    against 210 µs for 60 landmarks), which made it the largest part of a step's own cost. It writes
    NaN and Infinity as bare words, which are not JSON: should those words appear, the answer is
    encoded again as Starlette's Answer does, which refuses a real one and leaves a landmark
    named "NaN" as it is.
    """
    text = pydantic_core.to_json(body, inf_nan_mode="constants")
    if b"NaN" in text or b"Infinity" in text:
        return _strict(body).encode()
    return text


class Answer(Response):
    """A JSON answer, encoded by :func:`encode` (Answer's bytes, up to how an exponent is written)."""

    media_type = "application/json"

    def render(self, content: Any) -> bytes:
        return encode(content)


# Every data route: its key, and the limits every request is under (body size, a busy session).
GUARDED: dict[int | str, dict[str, Any]] = {
    401: {"model": Problem, "description": "no API key, or one that is not accepted"},
    413: {"model": Limited, "description": "the body is above SLAM_MAX_BODY_BYTES, or another size limit"},
    503: {"model": Problem, "description": "the session is busy (Retry-After), or storage failed; retry"},
}
INVALID: dict[int | str, dict[str, Any]] = {
    422: {"model": Problem, "description": "bad input; the message names the field"}
}
BODY: dict[int | str, dict[str, Any]] = {
    415: {"model": Problem, "description": "the body was not sent as JSON (content-type: application/json)"}
}
# A route under a session has a path parameter, so FastAPI documents a 422 for it
# anyway, with its own body (a list); ours is a Problem.
NOT_FOUND: dict[int | str, dict[str, Any]] = {
    **GUARDED, **INVALID, 404: {"model": Problem, "description": "no such session (or another key's)"}
}
QUOTA: dict[int | str, dict[str, Any]] = {
    429: {"model": Limited,
          "description": "a quota is used up: SLAM_MAX_POSES, _LANDMARKS, _SESSIONS or _SESSION_BYTES"}
}


def _session(record: SessionRecord, settings: dict[str, Any]) -> dict[str, Any]:
    return {"id": record.id, "name": record.name, "created_at": record.created_at, **settings}


def _detail(live: LiveSession, steps: int, landmarks: int) -> dict[str, Any]:
    counts = {"steps": steps, "poses": steps + 1, "landmarks": landmarks}
    return {**_session(live.record, live.model.to_dict()), "counts": counts}


IDEMPOTENCY_KEY = Header(
    None, alias="Idempotency-Key", min_length=1, max_length=200,
    description="a key of the client's choosing: a retry with the same key answers the first answer and makes nothing",
)
LANDMARKS = Query("all", description=LANDMARKS_CHOICE)


def _estimate(estimate: Estimate, loop_closures: bool) -> dict[str, Any]:
    body: dict[str, Any] = {"steps": estimate.steps, "poses": estimate.poses.tolist()}
    if estimate.landmarks is not None:
        body["landmarks"] = estimate.landmarks
    if loop_closures:
        body["loop_closures"] = [list(pair) for pair in estimate.loop_closures]
    if estimate.covariance is not None:
        landmarks = {i: c.tolist() for i, c in estimate.covariance.landmarks.items()}
        body["covariance"] = {"pose": estimate.covariance.pose.tolist(), "landmarks": landmarks}
    if estimate.outliers is not None:
        body["outliers"] = estimate.outliers
    return body


def step_answer(result: StepResult) -> dict[str, Any]:
    """What POST /steps answers (and the stream, message by message)."""
    body: dict[str, Any] = {"seq": result.seq, "pose": result.pose}
    if result.landmarks is not None:
        body["landmarks"] = result.landmarks
    if result.poses is not None:
        body["poses"] = result.poses.tolist()
    if result.associations is not None:
        body["associations"] = list(result.associations)
    if result.rejected is not None:
        body["rejected"] = result.rejected
    return body


async def post_step(
    request: Request,
    session_id: str,
    body: StepIn,
    options: Annotated[StepOptions, Query()],
    sessions: TenantSessions = Depends(deps.sessions),
) -> Response:
    """Apply one step (sense at the current pose, then move); answer with the estimate.

    A retry (a seq already applied, with the same step) gets the first answer again.
    """
    raw = {field: getattr(body, field) for field in body.model_fields_set if field != "seq"}  # as the client sent
    # In the pool, in one hop: a step may wait for the session's lock, a replay or a commit, and the event
    # loop must not; its answer is encoded there too, so that a large one holds up no other request.
    text = await deps.in_pool(
        request.app.state, _step, sessions, session_id, body.seq, raw, options.include == "poses", options.landmarks
    )
    return Response(text, media_type=Answer.media_type)


def _step(
    sessions: TenantSessions, session_id: str, seq: int | None, raw: dict[str, Any], poses: bool, landmarks: Landmarks
) -> bytes:
    return encode(step_answer(sessions.step(session_id, seq, raw, poses, landmarks)))


async def serve_step(request: Request) -> Response:
    """:func:`post_step` called with its arguments as FastAPI would give them, each read in one pass: the
    body's JSON parsed and validated at once by pydantic-core (not ``json.loads`` then the model), the query
    as one model, the key by its dependency called directly. FastAPI's own handler solves the route's
    dependencies anew on every request, the key's nested in the route's, each for path, query, header and
    cookie parameters: as much CPU as the step's commit, on the event loop.

    The answers are FastAPI's: the body is read first (413 or 408 whoever sends it), then the key (401), then
    a body not sent as JSON (415), then a query or body that is not valid (422 naming the field). Only a body
    that is not JSON at all is a 401 without a key now, as any other body is: FastAPI parsed it before the key.
    """
    raw = await request.body()
    sessions = await deps.sessions(request)
    body, options = step_arguments(request, raw)
    return await post_step(request, request.path_params["session_id"], body, options, sessions)


def step_arguments(request: Request, raw: bytes) -> tuple[StepIn, StepOptions]:
    """The step and the options of a POST /steps whose body is ``raw``; 415 or 422 as :func:`serve_step` says."""
    refused = not_json(request.headers.get("content-type"))
    if refused is not None:
        raise refused
    try:
        options = StepOptions.model_validate(dict(request.query_params))  # a repeated parameter: its last value
    except ValidationError as error:
        raise invalid_in(error, "query") from None
    try:
        return step_of_json(raw), options
    except ValidationError as error:
        raise invalid_in(error, "body") from None


class StepRoute(APIRoute):
    """The step route: documented from :func:`post_step`'s signature like every route, served by :func:`serve_step`."""

    def get_route_handler(self) -> Callable[[Request], Coroutine[Any, Any, Response]]:
        return serve_step


# The hot route first: a request is matched against the routes in order.
router.add_api_route(
    "/sessions/{session_id}/steps",
    post_step,
    methods=["POST"],
    response_model=StepOut,
    response_model_exclude_none=True,
    responses={
        **NOT_FOUND, **BODY, **QUOTA, 409: {"model": Conflict, "description": "seq ahead, or taken by another step"}
    },
    tags=["steps"],
    route_class_override=StepRoute,
)


@router.get("/healthz", response_model=Health, tags=["service"])
async def healthz() -> dict[str, str]:
    return {"status": "ok", "version": __version__}


@router.get(
    "/readyz", response_model=Health, tags=["service"],
    responses={503: {"model": Problem, "description": "the database does not answer (Retry-After)"}},
)
def readyz(registry: Registry = Depends(deps.registry)) -> dict[str, str]:
    """Whether this replica can serve: its database answers. /healthz says only that the process does."""
    registry.ready()
    return {"status": "ready", "version": __version__}


@router.get("/metrics", response_class=PlainTextResponse, tags=["service"])
def metrics(registry: Registry = Depends(deps.registry)) -> PlainTextResponse:
    """Prometheus's text format: sessions, steps applied, step latency, requests and refusals by reason.

    No key: counts and durations only, no session, id or tenant.
    """
    text = registry.metrics.render(registry.count(), registry.resident, registry.resident_bytes)
    return PlainTextResponse(text, media_type="text/plain; version=0.0.4")


@router.post(
    "/sessions", status_code=201, response_model=SessionDetail,
    responses={**GUARDED, **INVALID, **BODY, **QUOTA,
               409: {"model": Problem, "description": "the Idempotency-Key was used for another request"}},
    tags=["sessions"],
)
def create_session(
    body: SessionIn, idempotency_key: str | None = IDEMPOTENCY_KEY, sessions: TenantSessions = Depends(deps.sessions)
) -> Answer:
    live = sessions.create(body.model_dump(exclude={"name"}, exclude_unset=True), body.name, idempotency_key)
    return Answer(_detail(live, 0, 0), status_code=201)  # a retry's answer too: the session as it was made


@router.get("/sessions", response_model=list[SessionOut], responses=GUARDED, tags=["sessions"])
def list_sessions(sessions: TenantSessions = Depends(deps.sessions)) -> Answer:
    return Answer([_session(listed.record, listed.settings) for listed in sessions.records()])


@router.get("/sessions/{session_id}", response_model=SessionDetail, responses=NOT_FOUND, tags=["sessions"])
def get_session(
    session_id: str, sessions: TenantSessions = Depends(deps.sessions)
) -> Answer:
    live = sessions.get(session_id)
    counts = live.counts()
    return Answer(_detail(live, counts.steps, counts.landmarks))


@router.delete("/sessions/{session_id}", status_code=204, responses=NOT_FOUND, tags=["sessions"])
def delete_session(
    session_id: str, sessions: TenantSessions = Depends(deps.sessions)
) -> Response:
    sessions.delete(session_id)
    return Response(status_code=204)


@router.post(
    "/sessions/{session_id}/data",
    response_model=EstimateOut,
    responses={**NOT_FOUND, **BODY, **QUOTA, 409: {"model": Problem, "description": "the steps' seqs were taken by "
               "another writer meanwhile, or the Idempotency-Key was used for another request"}},
    tags=["steps"],
)
def post_data(
    session_id: str,
    data: list[Any] = Body(
        description="the notebook's data, [[measurements, [dx, dy]], ...], or a list of step objects as "
        "POST /steps takes them (without seq), for either model",
        examples=[DATA_EXAMPLE],
    ),
    landmarks: Landmarks = LANDMARKS,
    idempotency_key: str | None = IDEMPOTENCY_KEY,
    sessions: TenantSessions = Depends(deps.sessions),
) -> Answer:
    """Append all the steps of a data list at once, all or none."""
    live = sessions.get(session_id)
    sessions.limits.too_large("max_data_steps", "steps in a data request", len(data))
    steps = []
    for i, entry in enumerate(data):
        if isinstance(entry, list) and len(entry) == 2:
            entry = {"measurements": entry[0], "motion": entry[1]}
        elif not isinstance(entry, dict):
            raise InvalidInput(f"data[{i}] must be [measurements, [dx, dy]] or a step object, got {entry!r}")
        try:
            steps.append(live.parse_step(entry))
        except InvalidInput as error:
            raise InvalidInput(f"data[{i}].{error}") from None
    return Answer(_estimate(live.append(steps, landmarks, idempotency_key), live.model.closes_loops))


@router.get(
    "/sessions/{session_id}/estimate",
    response_model=EstimateOut,
    response_model_exclude_none=True,
    responses=NOT_FOUND,
    tags=["steps"],
)
def get_estimate(
    session_id: str,
    covariance: bool = Query(False, description="add the exact 2x2 covariances of the newest pose and landmarks"),
    sessions: TenantSessions = Depends(deps.sessions),
) -> Answer:
    live = sessions.get(session_id)
    return Answer(_estimate(live.estimate(covariance), live.model.closes_loops))


@router.get(
    "/sessions/{session_id}/information",
    response_model=InformationOut,
    responses={
        **NOT_FOUND,
        409: {"model": Problem, "description": "unsupported_by_model: the session's model has no linear Ω and ξ "
              "(SE(2): nonlinear, relinearized at each estimate)"},
        413: {"model": Limited, "description": "too large to send dense (SLAM_INFORMATION_LIMIT)"},
    },
    tags=["steps"],
)
def get_information(
    session_id: str,
    config: Config = Depends(deps.config),
    sessions: TenantSessions = Depends(deps.sessions),
) -> Answer:
    """Ω and ξ in the notebook's layout, for point sessions small enough to draw."""
    live = sessions.get(session_id)
    omega, xi, ids = live.information(config.information_limit)
    return Answer({"omega": np.asarray(omega.todense()).tolist(), "xi": xi.tolist(), "landmark_ids": ids})


# response_class Response: with PlainTextResponse FastAPI would document the errors (JSON) as text/plain too
TEXT: dict[str, Any] = {"schema": {"type": "string"}}


@router.get(
    "/sessions/{session_id}/export",
    response_class=Response,
    responses={**NOT_FOUND, 200: {"content": {"text/plain": TEXT, "text/csv": TEXT},
                                  "description": "the map as a file (docs/export.md)"}},
    tags=["steps"],
)
def get_export(
    session_id: str,
    format: export.Format = Query(description="tum: the trajectory (evo); g2o: the graph as sent (GTSAM readG2o); "
                                  "csv: poses and landmarks"),
    sessions: TenantSessions = Depends(deps.sessions),
) -> Response:
    """The map out: the estimate, and for g2o every vertex and edge sent."""
    live = sessions.get(session_id)
    estimate, steps = live.history()
    text = export.render(format, live.model, estimate.poses, estimate.landmarks or {}, steps)
    return Response(text, media_type=export.FORMATS[format], headers={
        "Content-Disposition": f'attachment; filename="{session_id}.{format}"'})
