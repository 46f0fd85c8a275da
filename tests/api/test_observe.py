"""The request log names every route by its template, those FastAPI serves itself too."""

from __future__ import annotations

import json

import pytest

from tests.conftest import AppFactory


def test_docs_openapi_and_a_body_refused_before_its_route_runs_are_logged_by_route(
    app: AppFactory, capsys: pytest.CaptureFixture[str]
) -> None:
    client = app({"SLAM_MAX_BODY_BYTES": "100"}).client()
    assert client.get("/docs").status_code == 200
    assert client.get("/openapi.json").json()["info"]["title"] == "slam-service"
    big = client.post("/sessions", content=b"[" * 200, headers={"content-type": "application/json"})
    assert big.status_code == 413
    assert client.get("/no/such/route").status_code == 404
    lines = [json.loads(line) for line in capsys.readouterr().err.splitlines() if line.startswith("{")]
    assert [(line["path"], line["status"]) for line in lines] == [
        ("/docs", 200), ("/openapi.json", 200), ("/sessions", 413), ("(unmatched)", 404)
    ]
    assert lines[2]["limit"] == "SLAM_MAX_BODY_BYTES"


def test_metrics_report_the_engines_held_and_their_bytes(app: AppFactory) -> None:
    client = app().client()
    sid = client.post("/sessions", json={}).json()["id"]
    client.post(f"/sessions/{sid}/steps", json={"measurements": [[1, 2.0, 3.0]], "motion": [1.0, 1.0]})
    text = client.get("/metrics").text
    gauges = dict(line.split() for line in text.splitlines() if line.startswith("slam_engine"))
    assert gauges["slam_engines"] == "1" and int(gauges["slam_engine_bytes"]) > 0
