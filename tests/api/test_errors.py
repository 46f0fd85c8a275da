"""Every error a caller can act on: its status, its stable code, the field or limit it names."""

from __future__ import annotations

import asyncio
from typing import Any, Awaitable, Callable

import httpx
import pytest

from slam_service.api import create_app
from slam_service.api.errors import ALL_CODES, STATUS
from slam_service.config import Config
from slam_service.errors import CODES
from slam_service.limits import Limits

STEP = {"measurements": [[1, 19.46, 23.84]], "motion": [-12.26, -15.80]}


def in_process(tmp_path, check: Callable[[httpx.AsyncClient], Awaitable[Any]], **config: Any) -> Any:
    """Run ``check`` against the app, in this process, on a SQLite file in ``tmp_path``."""

    async def run() -> Any:
        app = create_app(Config(db=str(tmp_path / "slam.db"), access_log=False, **config))
        async with app.router.lifespan_context(app):
            transport = httpx.ASGITransport(app=app)
            async with httpx.AsyncClient(transport=transport, base_url="http://test") as client:
                return await check(client)

    return asyncio.run(run())


@pytest.mark.parametrize("headers", [{"content-type": "application/x-www-form-urlencoded"}, {}],
                         ids=["curl's form type", "none"])
def test_a_body_not_sent_as_json_is_415_saying_what_to_send(tmp_path, headers):
    async def check(client: httpx.AsyncClient) -> None:
        answer = await client.post("/sessions", content=b'{"world_size": 100}', headers=headers)
        assert answer.status_code == 415, answer.text
        assert answer.json()["code"] == "unsupported_media_type"
        assert "content-type: application/json" in answer.json()["detail"]
        assert (await client.get("/sessions")).json() == []  # nothing was created

    in_process(tmp_path, check)


def test_information_above_its_limit_names_the_limit(tmp_path):
    async def check(client: httpx.AsyncClient) -> None:
        sid = (await client.post("/sessions", json={})).json()["id"]
        assert (await client.post(f"/sessions/{sid}/steps", json=STEP)).status_code == 200
        answer = await client.get(f"/sessions/{sid}/information")
        assert answer.status_code == 413
        assert answer.json()["limit"] == "SLAM_INFORMATION_LIMIT" and answer.json()["code"] == "limit_exceeded"

    in_process(tmp_path, check, information_limit=2)  # the step made 2 poses and a landmark


def test_each_code_is_documented_and_each_answer_carries_one(tmp_path):
    async def check(client: httpx.AsyncClient) -> None:
        document = (await client.get("/openapi.json")).json()
        problem = document["components"]["schemas"]["Problem"]
        assert sorted(problem["properties"]["code"]["enum"]) == ALL_CODES
        sid = (await client.post("/sessions", json={})).json()["id"]
        answers = {
            "invalid_input": await client.post(f"/sessions/{sid}/steps", json={**STEP, "motion": [1.0]}),
            "not_found": await client.get("/sessions/nope/estimate"),
            "seq_conflict": await client.post(f"/sessions/{sid}/steps", json={**STEP, "seq": 5}),
            "limit_exceeded": await client.post("/sessions", content=b"x" * 200, headers={"content-type": "application/json"}),
        }
        for code, answer in answers.items():
            assert answer.json()["code"] == code, answer.text
        assert answers["seq_conflict"].json()["expected_seq"] == 0

    in_process(tmp_path, check, limits=Limits(max_body_bytes=100))


def test_every_error_has_one_status():
    assert set(STATUS) == set(CODES)
    assert len({kind.code for kind in CODES}) == len(CODES)  # a code names one kind of failure
