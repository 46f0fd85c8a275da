"""GET /metrics and the request log after known traffic, the app in process.

The request log is what the app writes to stderr, read here through pytest's capture.
"""

from __future__ import annotations

import json
import re
from typing import Any

import pytest

from slam_service.testing import InProcess
from tests.conftest import AppFactory

SECRET, OTHER = "metrics-secret-1", "metrics-secret-2"
STEP: dict[str, Any] = {"measurements": [[1, 19.46, 23.84]], "motion": [-12.26, -15.80]}
SAMPLE = re.compile(r'^([a-z_]+)(\{(?:[a-z_]+="[^"]*",?)*\})? (\S+)$')


def samples(text: str) -> dict[str, float]:
    """``name{labels}`` -> value; every line must be a comment or a well-formed sample."""
    found = {}
    for line in text.splitlines():
        if line.startswith("#"):
            assert re.match(r"^# (HELP|TYPE) slam_[a-z_]+ ", line), line
            continue
        match = SAMPLE.match(line)
        assert match, line
        found[match.group(1) + (match.group(2) or "")] = float(match.group(3))
    return found


@pytest.fixture
def traffic(app: AppFactory, capsys: pytest.CaptureFixture[str]) -> tuple[InProcess, str, str]:
    """The app with two tenants after a known mix of answers; its id and what it wrote to stderr."""
    served = app(env={"SLAM_API_KEYS": f"one:{SECRET},two:{OTHER}", "SLAM_MAX_MEASUREMENTS": "2"})
    capsys.readouterr()  # from here on: the traffic's lines only
    with served.client(headers={"Authorization": f"Bearer {SECRET}"}, timeout=30.0) as http:
        sid = http.post("/sessions", json={}).json()["id"]
        for seq in range(3):
            assert http.post(f"/sessions/{sid}/steps", json={"seq": seq, **STEP}).status_code == 200
        assert http.post(f"/sessions/{sid}/steps", json={"seq": 2, **STEP}).status_code == 200  # a retry
        assert http.post(f"/sessions/{sid}/data", json=[[STEP["measurements"], STEP["motion"]]] * 2).status_code == 200
        too_many = {"seq": 5, "measurements": STEP["measurements"] * 3, "motion": [0, 0]}
        assert http.post(f"/sessions/{sid}/steps", json=too_many).status_code == 413
        beyond_any_world = {"seq": 5, "measurements": [], "motion": [1e300, 0]}
        assert http.post(f"/sessions/{sid}/steps", json=beyond_any_world).status_code == 422
        assert http.get(f"/sessions/{sid}", headers={"Authorization": f"Bearer {OTHER}"}).status_code == 404
        assert http.get("/sessions", headers={"Authorization": "Bearer wrong-secret"}).status_code == 401
        assert http.get("/no/such/route").status_code == 404
    return served, sid, capsys.readouterr().err


def test_metrics_count_steps_latency_sessions_and_refusals_by_reason(traffic: tuple[InProcess, str, str]) -> None:
    served, sid, _ = traffic
    answer = served.client().get("/metrics")  # no key: counts only
    assert answer.status_code == 200 and answer.headers["content-type"].startswith("text/plain; version=0.0.4")
    found = samples(answer.text)
    assert found["slam_sessions"] == 1
    assert found["slam_steps_applied_total"] == 5  # 3 steps and 2 by /data; the retry is not one
    assert found["slam_step_duration_seconds_count"] == 4  # every POST .../steps answered 200, retry too
    assert found['slam_step_duration_seconds_bucket{le="+Inf"}'] == 4 and found["slam_step_duration_seconds_sum"] > 0
    buckets = [v for k, v in found.items() if k.startswith("slam_step_duration_seconds_bucket")]
    assert buckets == sorted(buckets)  # cumulative
    assert found['slam_rejected_requests_total{status="413",reason="SLAM_MAX_MEASUREMENTS"}'] == 1
    assert found['slam_rejected_requests_total{status="422",reason="unprocessable_entity"}'] == 1
    assert found['slam_rejected_requests_total{status="404",reason="not_found"}'] == 2
    assert found['slam_rejected_requests_total{status="401",reason="unauthorized"}'] == 1
    assert found['slam_requests_total{method="POST",route="/sessions/{session_id}/steps",status="200"}'] == 4
    assert found['slam_requests_total{method="GET",route="(unmatched)",status="404"}'] == 1
    assert SECRET not in answer.text and sid not in answer.text  # no key, no session id


def log_lines(printed: str) -> list[dict[str, Any]]:
    """The request log's JSON lines; every line printed must be one."""
    return [json.loads(line) for line in printed.splitlines()]


def test_one_json_line_per_request_with_its_route_status_and_tenant_never_a_key(
    traffic: tuple[InProcess, str, str]
) -> None:
    _, sid, printed = traffic
    lines = log_lines(printed)
    assert [(line["method"], line["path"], line["status"], line["tenant"]) for line in lines] == [
        ("POST", "/sessions", 201, "one"),
        *[("POST", "/sessions/{session_id}/steps", 200, "one")] * 4,
        ("POST", "/sessions/{session_id}/data", 200, "one"),
        ("POST", "/sessions/{session_id}/steps", 413, "one"),
        ("POST", "/sessions/{session_id}/steps", 422, "one"),
        ("GET", "/sessions/{session_id}", 404, "two"),
        ("GET", "/sessions", 401, None),
        ("GET", "(unmatched)", 404, None),
    ]
    assert all(line["ms"] >= 0 for line in lines) and lines[6]["limit"] == "SLAM_MAX_MEASUREMENTS"
    for secret in (SECRET, OTHER, "wrong-secret"):
        assert secret not in printed
    assert sid not in printed and "/no/such/route" not in printed  # templates, not paths
    assert all(abs(line["time"] - lines[-1]["time"]) < 600 for line in lines)


def test_the_request_log_can_be_turned_off(app: AppFactory, capsys: pytest.CaptureFixture[str]) -> None:
    for access_log, lines in (("1", 1), ("0", 0)):  # the same request, logged and then not
        served = app(env={"SLAM_ACCESS_LOG": access_log})
        capsys.readouterr()
        assert served.client().get("/sessions").status_code == 200
        assert len(log_lines(capsys.readouterr().err)) == lines, access_log


def test_a_batch_is_counted_as_its_answers_one_by_one() -> None:
    """Metrics.requests (a stream's batch under one lock) counts what as many Metrics.request calls would:
    the expected counts written out by hand, the step route's histogram included."""
    from slam_service.metrics import STEP_ROUTE, Metrics

    batch = [(200, 0.0004, None), (200, 0.003, None), (429, 0.002, "max_poses"), (409, 0.001, None)]
    batched, alone = Metrics(), Metrics()
    batched.requests(*STEP_ROUTE, batch)
    for status, seconds, limit in batch:
        alone.request(*STEP_ROUTE, status, seconds, limit)
    route = 'method="POST",route="/sessions/{session_id}/steps"'
    expected = {
        f"slam_requests_total{{{route},status=\"200\"}}": 2.0,
        f"slam_requests_total{{{route},status=\"429\"}}": 1.0,
        f"slam_requests_total{{{route},status=\"409\"}}": 1.0,
        'slam_rejected_requests_total{status="429",reason="SLAM_MAX_POSES"}': 1.0,
        'slam_rejected_requests_total{status="409",reason="conflict"}': 1.0,
        'slam_step_duration_seconds_bucket{le="0.0005"}': 1.0,  # 0.4 ms
        'slam_step_duration_seconds_bucket{le="0.0025"}': 1.0,  # only 200s are steps: 3 ms is above 2.5 ms
        'slam_step_duration_seconds_bucket{le="0.005"}': 2.0,
        "slam_step_duration_seconds_count": 2.0,
    }
    for metrics in (batched, alone):
        found = samples(metrics.render(1))
        assert {name: found.get(name) for name in expected} == expected
        assert found["slam_step_duration_seconds_sum"] == pytest.approx(0.0034)
