"""The request log names every route by its template, those FastAPI serves itself too."""

from __future__ import annotations

import asyncio
import json

import httpx

from slam_service.api import create_app
from slam_service.config import Config
from slam_service.limits import Limits


def test_docs_openapi_and_a_body_refused_before_its_route_runs_are_logged_by_route(tmp_path, capsys):
    async def main() -> None:
        app = create_app(Config(db=str(tmp_path / "slam.db"), limits=Limits(max_body_bytes=100)))
        async with app.router.lifespan_context(app):
            async with httpx.AsyncClient(transport=httpx.ASGITransport(app=app), base_url="http://test") as client:
                assert (await client.get("/docs")).status_code == 200
                assert (await client.get("/openapi.json")).json()["info"]["title"] == "slam-service"
                big = await client.post("/sessions", content=b"[" * 200, headers={"content-type": "application/json"})
                assert big.status_code == 413
                assert (await client.get("/no/such/route")).status_code == 404

    asyncio.run(main())
    lines = [json.loads(line) for line in capsys.readouterr().err.splitlines() if line.startswith("{")]
    assert [(line["path"], line["status"]) for line in lines] == [
        ("/docs", 200), ("/openapi.json", 200), ("/sessions", 413), ("(unmatched)", 404)
    ]
    assert lines[2]["limit"] == "SLAM_MAX_BODY_BYTES"


def test_metrics_report_the_engines_held_and_their_bytes(tmp_path):
    async def main() -> str:
        app = create_app(Config(db=str(tmp_path / "slam.db"), access_log=False))
        async with app.router.lifespan_context(app):
            async with httpx.AsyncClient(transport=httpx.ASGITransport(app=app), base_url="http://test") as client:
                sid = (await client.post("/sessions", json={})).json()["id"]
                await client.post(f"/sessions/{sid}/steps", json={"measurements": [[1, 2.0, 3.0]], "motion": [1.0, 1.0]})
                return (await client.get("/metrics")).text

    gauges = dict(line.split() for line in asyncio.run(main()).splitlines() if line.startswith("slam_engine"))
    assert gauges["slam_engines"] == "1" and int(gauges["slam_engine_bytes"]) > 0
