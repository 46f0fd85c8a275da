"""schemathesis against the service's own OpenAPI document, the app in process.

For every operation it generates requests from the schema, valid and not, and
checks each answer: never a 5xx, a status code the schema lists, and a body and
content type that match it. A path with a session id gets a real session (made
for that request, one step in) three times in four, so that the bodies reach the
engine's checks and not only a 404.

The document is the app's own (``app.openapi()``, what ``/openapi.json`` serves),
read when the module is collected, so that each operation is a test of its own
(no subtests). The requests go to the app in process, through schemathesis' own
ASGI client, which enters the app's lifespan on the first request (and leaves it
when the test process ends): one app, on a temp SQLite file, for the module.
"""

from __future__ import annotations

import zlib
from typing import Any

import pytest
import schemathesis
from fastapi import FastAPI
from hypothesis import HealthCheck, settings
from schemathesis import GenerationMode
from schemathesis.checks import not_a_server_error
from schemathesis.specs.openapi.checks import (
    content_type_conformance,
    response_headers_conformance,
    response_schema_conformance,
    status_code_conformance,
)

from slam_service.api import create_app
from slam_service.config import Config
from tests.helpers import SETTINGS

CHECKS = [
    not_a_server_error,
    status_code_conformance,
    content_type_conformance,
    response_headers_conformance,
    response_schema_conformance,
]

schema = schemathesis.openapi.from_dict(create_app(Config()).openapi())
schema.config.generation.update(modes=list(GenerationMode))  # requests that break the schema too


STEP: dict[str, Any] = {"seq": 0, "measurements": [[1, 5.0, 5.0]], "motion": [1.0, 1.0]}


@pytest.fixture(scope="module")
def app(tmp_path_factory: pytest.TempPathFactory) -> FastAPI:
    return create_app(Config(db=str(tmp_path_factory.mktemp("schema") / "slam.db"), access_log=False))


def a_real_session(app: FastAPI) -> str:
    created = schema["/sessions"]["POST"].Case(body=SETTINGS).call(app=app)
    assert created.status_code == 201, created.text
    sid = created.json()["id"]
    stepped = schema["/sessions/{session_id}/steps"]["POST"].Case(path_parameters={"session_id": sid}, body=STEP)
    assert stepped.call(app=app).status_code == 200
    return sid


@schema.parametrize()
# derandomize: the same requests on every run, so that CI does not fail by the luck of the draw
@settings(max_examples=60, deadline=None, derandomize=True, suppress_health_check=list(HealthCheck))
def test_every_answer_matches_the_openapi_document(case: Any, app: FastAPI) -> None:
    params = case.path_parameters or {}
    if "session_id" in params and zlib.crc32(str(params["session_id"]).encode()) % 4:
        params["session_id"] = a_real_session(app)
    case.call_and_validate(app=app, checks=CHECKS)
