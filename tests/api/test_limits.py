"""Each limit through a real slam-service process: its 413, 429 or 422 names it, and changes nothing.

A real process because the body's limits are a socket's: a body that streams
past its size, a body that stalls, connections beyond the limit.
"""

from __future__ import annotations

import itertools
import json
import select
import socket
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from http.client import HTTPResponse
from pathlib import Path
from typing import Any, cast

import httpx
import pytest
from httpx import Client

from slam_service.testing import SlamService
from tests.conftest import AppFactory, ServiceFactory
from tests.helpers import eventually, write_locked

TENANTS = 20  # one to a test, so that each starts with no sessions
LIMITS = {
    "SLAM_MAX_BODY_BYTES": "2000", "SLAM_MAX_MEASUREMENTS": "3", "SLAM_MAX_DATA_STEPS": "4",
    "SLAM_MAX_POSES": "6", "SLAM_MAX_LANDMARKS": "3", "SLAM_MAX_SESSIONS": "2",
    "SLAM_MAX_COORDINATE": "1e6", "SLAM_MIN_NOISE": "0.01", "SLAM_MAX_NOISE": "100", "SLAM_BODY_TIMEOUT": "1",
}
KEYS = ",".join(f"t{i}:secret-{i}" for i in range(TENANTS))


def step(*ids: int | str) -> dict[str, Any]:
    return {"measurements": [[i, 1.0, 2.0] for i in ids], "motion": [1.0, 0.0]}


@pytest.fixture(scope="module")
def limited(module_service: ServiceFactory) -> SlamService:
    return module_service(env={**LIMITS, "SLAM_API_KEYS": KEYS})


_tenants = itertools.count()


@pytest.fixture
def http(limited: SlamService) -> Iterator[httpx.Client]:
    secret = f"secret-{next(_tenants)}"
    with httpx.Client(base_url=limited.url, headers={"Authorization": f"Bearer {secret}"}, timeout=30.0) as client:
        yield client


@pytest.fixture
def sid(http: Client) -> str:
    created = http.post("/sessions", json={})
    assert created.status_code == 201, created.text
    assert http.post(f"/sessions/{created.json()['id']}/steps", json={"seq": 0, **step(1)}).status_code == 200
    return created.json()["id"]


def refused(answer: httpx.Response, status: int, variable: str) -> None:
    assert answer.status_code == status, answer.text
    assert answer.json()["limit"] == variable and variable in answer.json()["detail"]


def unchanged(http: httpx.Client, sid: str, before: dict[str, Any]) -> None:
    assert http.get(f"/sessions/{sid}/estimate").json() == before


def test_a_body_over_the_limit_is_413_whether_declared_or_streamed(http: Client, sid: str) -> None:
    before = http.get(f"/sessions/{sid}/estimate").json()
    big = b'{"measurements": [], "motion": [1, 0], "seq": 1' + b" " * 2000 + b"}"
    refused(http.post(f"/sessions/{sid}/steps", content=big, headers={"content-type": "application/json"}),
            413, "SLAM_MAX_BODY_BYTES")
    chunks = (big[i:i + 500] for i in range(0, len(big), 500))  # no Content-Length: chunked
    refused(http.post(f"/sessions/{sid}/steps", content=chunks, headers={"content-type": "application/json"}),
            413, "SLAM_MAX_BODY_BYTES")
    unchanged(http, sid, before)
    small = (part for part in [b'{"measurements": [], ', b'"motion": [1, 0], "seq": 1}'])
    answer = http.post(f"/sessions/{sid}/steps", content=small, headers={"content-type": "application/json"})
    assert answer.json()["seq"] == 1


def test_too_many_measurements_in_a_step_is_413(http: Client, sid: str) -> None:
    before = http.get(f"/sessions/{sid}/estimate").json()
    refused(http.post(f"/sessions/{sid}/steps", json={"seq": 1, **step(1, 2, 3, 4)}), 413, "SLAM_MAX_MEASUREMENTS")
    data = [[step(1)["measurements"], [1, 0]], [step(1, 2, 3, 4)["measurements"], [1, 0]]]
    refused(http.post(f"/sessions/{sid}/data", json=data), 413, "SLAM_MAX_MEASUREMENTS")
    unchanged(http, sid, before)
    assert http.post(f"/sessions/{sid}/steps", json={"seq": 1, **step(1, 2, 3)}).status_code == 200


def test_too_many_steps_in_a_data_request_is_413(http: Client, sid: str) -> None:
    before = http.get(f"/sessions/{sid}/estimate").json()
    entry = [step(1)["measurements"], [1, 0]]
    refused(http.post(f"/sessions/{sid}/data", json=[entry] * 5), 413, "SLAM_MAX_DATA_STEPS")
    unchanged(http, sid, before)
    assert http.post(f"/sessions/{sid}/data", json=[entry] * 4).json()["steps"] == 5


def test_a_session_at_its_poses_is_429_but_still_answers_retries(http: Client, sid: str) -> None:
    entry = [step(1)["measurements"], [1, 0]]
    assert http.post(f"/sessions/{sid}/steps", json={"seq": 1, **step(1)}).status_code == 200
    refused(http.post(f"/sessions/{sid}/data", json=[entry] * 4), 429, "SLAM_MAX_POSES")  # 3 + 4 poses
    assert http.post(f"/sessions/{sid}/data", json=[entry] * 2).json()["steps"] == 4
    assert http.post(f"/sessions/{sid}/steps", json={"seq": 4, **step(1)}).status_code == 200  # the 6th pose
    before = http.get(f"/sessions/{sid}/estimate").json()
    refused(http.post(f"/sessions/{sid}/steps", json={"seq": 5, **step(1)}), 429, "SLAM_MAX_POSES")
    refused(http.post(f"/sessions/{sid}/steps", json=step(1)), 429, "SLAM_MAX_POSES")
    unchanged(http, sid, before)
    assert http.post(f"/sessions/{sid}/steps", json={"seq": 4, **step(1)}).json()["seq"] == 4  # a retry adds nothing


def test_a_session_at_its_landmarks_is_429_for_a_new_one_only(http: Client, sid: str) -> None:
    assert http.post(f"/sessions/{sid}/steps", json={"seq": 1, **step(1, 2, "3")}).status_code == 200
    before = http.get(f"/sessions/{sid}/estimate").json()
    refused(http.post(f"/sessions/{sid}/steps", json={"seq": 2, **step(2, 4)}), 429, "SLAM_MAX_LANDMARKS")
    unchanged(http, sid, before)
    assert http.post(f"/sessions/{sid}/steps", json={"seq": 2, **step(3, 2, 1)}).status_code == 200  # 3 is "3"


def test_a_tenant_at_its_sessions_is_429_and_others_are_not(http: Client, limited: SlamService) -> None:
    first = http.post("/sessions", json={}).json()["id"]
    assert http.post("/sessions", json={}).status_code == 201
    refused(http.post("/sessions", json={}), 429, "SLAM_MAX_SESSIONS")
    assert len(http.get("/sessions").json()) == 2
    other = httpx.post(f"{limited.url}/sessions", json={}, headers={"Authorization": f"Bearer secret-{TENANTS - 1}"})
    assert other.status_code == 201
    assert http.delete(f"/sessions/{first}").status_code == 204
    assert http.post("/sessions", json={}).status_code == 201


@pytest.mark.parametrize("field,body", [
    ("measurements[0][1] (dx)", {"measurements": [[1, 2e6, 0]], "motion": [1, 0]}),
    ("measurements[0][2] (dy)", {"measurements": [[1, 0, -1e300]], "motion": [1, 0]}),
    ("measurements[0][3] (noise)", {"measurements": [[1, 0, 0, 1e-9]], "motion": [1, 0]}),
    ("motion[1]", {"measurements": [], "motion": [1, 1e7]}),
    ("motion_noise", {"measurements": [], "motion": [1, 0], "motion_noise": 1000}),
])
def test_numbers_too_large_for_a_world_are_422_naming_the_field(http: Client, sid: str, field: str, body: Any) -> None:
    before = http.get(f"/sessions/{sid}/estimate").json()
    answer = http.post(f"/sessions/{sid}/steps", json={"seq": 1, **body})
    assert answer.status_code == 422 and answer.json()["detail"].startswith(field), answer.text
    if "motion_noise" not in body:  # /data has no motion_noise
        data = http.post(f"/sessions/{sid}/data", json=[[body["measurements"], body["motion"]]])
        assert data.status_code == 422 and data.json()["detail"].startswith(f"data[0].{field}"), data.text
    unchanged(http, sid, before)


@pytest.mark.parametrize("field,settings", [
    ("world_size", {"world_size": 1e7}), ("initial_pose[0]", {"initial_pose": [-2e6, 0]}),
    ("motion_noise", {"motion_noise": 0.001}), ("measurement_noise", {"measurement_noise": 1e3}),
])
def test_settings_too_large_for_a_world_are_422_naming_the_field(
    http: Client, field: str, settings: dict[str, Any]
) -> None:
    answer = http.post("/sessions", json=settings)
    assert answer.status_code == 422 and answer.json()["detail"].startswith(field), answer.text
    assert http.get("/sessions").json() == []


def answered(connection: socket.socket, wait: float) -> bool:
    """Whether the server has answered (or closed) ``connection``, waiting up to ``wait`` seconds."""
    return bool(select.select([connection], [], [], wait)[0])


def test_a_stalled_body_is_408_and_holds_no_lock_meanwhile(http: Client, sid: str, limited: SlamService) -> None:
    with socket.create_connection(("127.0.0.1", limited.port), timeout=30) as stalled:
        head = (f"POST /sessions/{sid}/steps HTTP/1.1\r\nHost: x\r\nAuthorization: {http.headers['Authorization']}\r\n"
                "Content-Type: application/json\r\nContent-Length: 1900\r\n\r\n")
        stalled.sendall(head.encode() + b'{"seq": 1, ')
        # the same session takes a step while that request waits for the rest of its body
        assert http.post(f"/sessions/{sid}/steps", json={"seq": 1, **step(1)}).status_code == 200
        assert not answered(stalled, 0), "the stalled request was answered before the step: raise SLAM_BODY_TIMEOUT"
        # a trickle, each byte well within the time: the deadline is for the whole body, so it ends
        trickled = 0
        while not answered(stalled, 0.05):
            assert trickled < 200, "a trickle of 10 s kept the request waiting: the deadline is not the whole body's"
            stalled.sendall(b" ")
            trickled += 1
        answer = HTTPResponse(stalled)
        answer.begin()
        assert answer.status == 408 and "SLAM_BODY_TIMEOUT" in json.load(answer)["detail"]
    assert http.get(f"/sessions/{sid}").json()["counts"]["steps"] == 2


def test_a_busy_session_is_503_with_retry_after_once_the_wait_is_over(app: AppFactory, tmp_path: Path) -> None:
    db = tmp_path / "busy.db"
    served = app(env={"SLAM_LOCK_TIMEOUT": "0.05"}, db_path=db)  # the app in process: no socket needed
    client = served.client()
    sid = client.post("/sessions", json={}).json()["id"]
    first = {"seq": 0, **step(1)}
    with ThreadPoolExecutor(1) as pool, write_locked(db):
        # A step that waits for the database holds its session, as any long request would.
        waiting = pool.submit(served.client().post, f"/sessions/{sid}/steps", json=first)

        def estimate_refused() -> httpx.Response | None:
            answer = client.get(f"/sessions/{sid}/estimate")
            return answer if answer.status_code == 503 else None

        busy: list[httpx.Response | None]
        busy = [eventually(estimate_refused, "the waiting step holding its session"),
                client.post(f"/sessions/{sid}/steps", json=first), client.delete(f"/sessions/{sid}")]
        assert not waiting.done()
    for answer in cast(list[httpx.Response], busy):
        assert answer.status_code == 503 and answer.headers["Retry-After"] == "1", answer.text
        assert "busy" in answer.json()["detail"]
    assert waiting.result().json()["seq"] == 0  # the lock free again, the waiting step went in
    assert client.post(f"/sessions/{sid}/steps", json=first).json() == waiting.result().json()  # and once only


def test_connections_beyond_the_limit_are_503(service: ServiceFactory) -> None:
    svc = service(env={"SLAM_MAX_CONNECTIONS": "2"})
    with socket.create_connection(("127.0.0.1", svc.port)), socket.create_connection(("127.0.0.1", svc.port)):
        assert httpx.get(f"{svc.url}/healthz").status_code == 503
    # once the server has seen them close (a moment after), it serves again
    eventually(lambda: httpx.get(f"{svc.url}/healthz").status_code == 200, "a 200 once the connections closed")
