"""schemathesis against the service's own OpenAPI document, through a real slam-service process.

For every operation it generates requests from the schema, valid and not, and
checks each answer: never a 5xx, a status code the schema lists, and a body and
content type that match it. A path with a session id gets a real session (made
for that request, one step in) three times in four, so that the bodies reach the
engine's checks and not only a 404.
"""

from __future__ import annotations

import zlib

import httpx
import pytest
import schemathesis
from schemathesis import GenerationMode
from hypothesis import HealthCheck, settings
from schemathesis.checks import not_a_server_error
from schemathesis.specs.openapi.checks import (
    content_type_conformance,
    response_headers_conformance,
    response_schema_conformance,
    status_code_conformance,
)

from slam_service.testing import SlamService

from tests.helpers import SETTINGS

CHECKS = [
    not_a_server_error,
    status_code_conformance,
    content_type_conformance,
    response_headers_conformance,
    response_schema_conformance,
]


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    svc = SlamService(tmp_path_factory.mktemp("schema") / "slam.db")
    yield svc
    svc.kill()
    svc.log.unlink(missing_ok=True)


@pytest.fixture(scope="module")
def api_schema(server):
    loaded = schemathesis.openapi.from_url(f"{server.url}/openapi.json")
    loaded.config.generation.update(modes=list(GenerationMode))  # requests that break the schema too
    return loaded


schema = schemathesis.pytest.from_fixture("api_schema")


def a_real_session(url: str) -> str:
    with httpx.Client(base_url=url, timeout=10.0) as http:
        sid = http.post("/sessions", json=SETTINGS).json()["id"]
        http.post(f"/sessions/{sid}/steps", json={"seq": 0, "measurements": [[1, 5.0, 5.0]], "motion": [1.0, 1.0]})
        return sid


@schema.parametrize()
# derandomize: the same requests on every run, so that CI does not fail by the luck of the draw
@settings(max_examples=60, deadline=None, derandomize=True, suppress_health_check=list(HealthCheck))
def test_every_answer_matches_the_openapi_document(case, server):
    params = case.path_parameters or {}
    if "session_id" in params and zlib.crc32(str(params["session_id"]).encode()) % 4:
        params["session_id"] = a_real_session(server.url)
    case.call_and_validate(base_url=server.url, checks=CHECKS)
