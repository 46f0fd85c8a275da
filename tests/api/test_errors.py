"""Every error a caller can act on: its status, its stable code, the field or limit it names."""

from __future__ import annotations

import pytest

from slam_service.api.errors import ALL_CODES, STATUS
from slam_service.errors import CODES
from tests.conftest import AppFactory

STEP = {"measurements": [[1, 19.46, 23.84]], "motion": [-12.26, -15.80]}


@pytest.mark.parametrize("headers", [{"content-type": "application/x-www-form-urlencoded"}, {}],
                         ids=["curl's form type", "none"])
def test_a_body_not_sent_as_json_is_415_saying_what_to_send(app: AppFactory, headers: dict[str, str]) -> None:
    client = app().client()
    answer = client.post("/sessions", content=b'{"world_size": 100}', headers=headers)
    assert answer.status_code == 415, answer.text
    assert answer.json()["code"] == "unsupported_media_type"
    assert "content-type: application/json" in answer.json()["detail"]
    assert client.get("/sessions").json() == []  # nothing was created


def test_information_above_its_limit_names_the_limit(app: AppFactory) -> None:
    client = app({"SLAM_INFORMATION_LIMIT": "2"}).client()
    sid = client.post("/sessions", json={}).json()["id"]
    assert client.post(f"/sessions/{sid}/steps", json=STEP).status_code == 200  # 2 poses and a landmark
    answer = client.get(f"/sessions/{sid}/information")
    assert answer.status_code == 413
    assert answer.json()["limit"] == "SLAM_INFORMATION_LIMIT" and answer.json()["code"] == "limit_exceeded"


def test_each_code_is_documented_and_each_answer_carries_one(app: AppFactory) -> None:
    client = app({"SLAM_MAX_BODY_BYTES": "100"}).client()
    problem = client.get("/openapi.json").json()["components"]["schemas"]["Problem"]
    assert sorted(problem["properties"]["code"]["enum"]) == ALL_CODES
    sid = client.post("/sessions", json={}).json()["id"]
    big = b"x" * 200
    answers = {
        "invalid_input": client.post(f"/sessions/{sid}/steps", json={**STEP, "motion": [1.0]}),
        "not_found": client.get("/sessions/nope/estimate"),
        "seq_conflict": client.post(f"/sessions/{sid}/steps", json={**STEP, "seq": 5}),
        "limit_exceeded": client.post("/sessions", content=big, headers={"content-type": "application/json"}),
    }
    for code, answer in answers.items():
        assert answer.json()["code"] == code, answer.text
    assert answers["seq_conflict"].json()["expected_seq"] == 0


def test_every_error_has_one_status() -> None:
    assert set(STATUS) == set(CODES)
    assert len({kind.code for kind in CODES}) == len(CODES)  # a code names one kind of failure
