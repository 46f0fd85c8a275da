"""The API's routes and their error answers, with the app in process (tests/conftest.py)."""

from __future__ import annotations

import json
import math
from typing import Any

import httpx
import pytest
from httpx import Client

from clients.robot import make_data
from tests.conftest import AppFactory
from tests.helpers import SETTINGS, new_session, steps_of

STEP = {"measurements": [[1, 19.46, 23.84], [2, -13.20, 11.71]], "motion": [-12.26, -15.80]}


@pytest.fixture
def http(app: AppFactory) -> httpx.Client:
    return app().client(timeout=30.0)


def test_a_session_takes_steps_and_reports_them(http: Client) -> None:
    created = http.post("/sessions", json=SETTINGS)
    assert created.status_code == 201
    sid = created.json()["id"]
    assert isinstance(sid, str) and created.json()["counts"] == {"steps": 0, "poses": 1, "landmarks": 0}

    answer = http.post(f"/sessions/{sid}/steps", json={"seq": 0, **STEP})
    assert answer.status_code == 200
    body = answer.json()
    assert body["seq"] == 0 and set(body["landmarks"]) == {"1", "2"} and "poses" not in body
    # one sighting each and the seed noise model: the landmarks sit at p0 + d exactly
    assert body["landmarks"]["1"] == [50.0 + 19.46, 50.0 + 23.84]
    assert body["pose"] == [50.0 - 12.26, 50.0 - 15.80]

    detail = http.get(f"/sessions/{sid}").json()
    assert detail["counts"] == {"steps": 1, "poses": 2, "landmarks": 2}
    assert [s["id"] for s in http.get("/sessions").json()] == [sid]
    estimate = http.get(f"/sessions/{sid}/estimate").json()
    assert estimate["steps"] == 1 and len(estimate["poses"]) == 2

    assert http.delete(f"/sessions/{sid}").status_code == 204
    assert http.get(f"/sessions/{sid}").status_code == 404
    assert http.get("/sessions").json() == []


def test_the_estimate_comes_close_to_the_truth(http: Client) -> None:
    world = make_data(N=40, num_landmarks=6, seed=3)
    sid = new_session(http)
    for seq, step in enumerate(steps_of(world.data)):
        answer = http.post(f"/sessions/{sid}/steps", json={"seq": seq, **step})
        assert answer.status_code == 200 and answer.json()["seq"] == seq
    last = http.post(f"/sessions/{sid}/steps?include=poses", json={"seq": len(world.data) - 1, **step}).json()
    estimate = http.get(f"/sessions/{sid}/estimate").json()
    assert last["poses"] == estimate["poses"] and len(estimate["poses"]) == len(world.poses)
    for i, truth in enumerate(world.landmarks):
        assert math.dist(estimate["landmarks"][str(i)], truth) < 6.0  # noise is uniform within ±2


def test_data_appends_the_notebook_list_and_its_steps_answer_retries(http: Client) -> None:
    world = make_data(N=12, num_landmarks=4, seed=1)
    by_data, by_steps = new_session(http), new_session(http)
    answer = http.post(f"/sessions/{by_data}/data", json=world.data)
    assert answer.status_code == 200 and answer.json()["steps"] == len(world.data)
    firsts = [http.post(f"/sessions/{by_steps}/steps", json=s).json() for s in steps_of(world.data)]
    assert http.get(f"/sessions/{by_steps}/estimate").json() == answer.json()
    # Each step that came in through /data answers its retry as if posted alone.
    for seq in (0, 5, len(world.data) - 1):
        retry = http.post(f"/sessions/{by_data}/steps", json={"seq": seq, **steps_of(world.data)[seq]})
        assert retry.status_code == 200 and retry.json() == firsts[seq]
    assert http.get(f"/sessions/{by_data}").json()["counts"]["steps"] == len(world.data)


def test_a_retry_gets_the_first_answer_and_applies_nothing(http: Client) -> None:
    sid = new_session(http)
    firsts = [
        http.post(f"/sessions/{sid}/steps", json={"seq": seq, **STEP}).json() for seq in range(4)
    ]
    # the same step spelt otherwise: ids as strings, numbers as ints where they can be
    respelt = {"measurements": [["1", 19.46, 23.84], ["2", -13.2, 11.71]], "motion": [-12.26, -15.8]}
    for seq in (3, 1, 0):
        again = http.post(f"/sessions/{sid}/steps", json={"seq": seq, **respelt})
        assert again.status_code == 200 and again.json() == firsts[seq]
    assert http.get(f"/sessions/{sid}").json()["counts"]["steps"] == 4
    ints = new_session(http)
    first = http.post(f"/sessions/{ints}/steps", json={"seq": 0, "measurements": [[7, 1, 2]], "motion": [3, 4]})
    respelt = {"seq": 0, "measurements": [["7", 1.0, 2.0]], "motion": [3.0, 4.0]}
    again = http.post(f"/sessions/{ints}/steps", json=respelt)
    assert again.status_code == 200 and again.json() == first.json()


def test_conflicts_name_the_expected_seq_and_change_nothing(http: Client) -> None:
    sid = new_session(http)
    for seq in range(3):
        assert http.post(f"/sessions/{sid}/steps", json={"seq": seq, **STEP}).status_code == 200
    before = http.get(f"/sessions/{sid}/estimate").json()
    other = {"seq": 1, "measurements": [[1, 19.0, 23.84]], "motion": [-12.26, -15.80]}
    for body in (other, {"seq": 4, **STEP}, {"seq": 99, **STEP}):
        answer = http.post(f"/sessions/{sid}/steps", json=body)
        assert answer.status_code == 409, body
        assert answer.json()["expected_seq"] == 3
    assert http.get(f"/sessions/{sid}/estimate").json() == before
    assert http.post(f"/sessions/{sid}/steps", json={"seq": 3, **STEP}).json()["seq"] == 3
    assert http.post(f"/sessions/{sid}/steps", json=STEP).json()["seq"] == 4  # no seq: appended


NAN = float("nan")
BAD_STEPS = [
    ({"measurements": [[1, NAN, 2.0]], "motion": [1.0, 1.0]}, "measurements[0][1]"),
    ({"measurements": [[1, 1.0, 2.0]], "motion": [float("inf"), 1.0]}, "motion[0]"),
    ({"measurements": [[1, 1.0]], "motion": [1.0, 1.0]}, "measurements[0]"),
    ({"measurements": [[1, 1.0, 2.0, 3.0, 4.0]], "motion": [1.0, 1.0]}, "measurements[0]"),
    ({"measurements": [], "motion": [1.0, 1.0, 1.0]}, "motion"),
    ({"measurements": [[1, 1.0, 2.0, 0.0]], "motion": [1.0, 1.0]}, "measurements[0][3]"),
    ({"measurements": [], "motion": [1.0, 1.0], "motion_noise": -1.0}, "motion_noise"),
    ({"measurements": [["", 1.0, 2.0]], "motion": [1.0, 1.0]}, "measurements[0][0]"),
    ({"measurements": [["x" * 129, 1.0, 2.0]], "motion": [1.0, 1.0]}, "measurements[0][0]"),
    ({"measurements": [[1.5, 1.0, 2.0]], "motion": [1.0, 1.0]}, "measurements[0][0]"),
    ({"measurements": [[True, 1.0, 2.0]], "motion": [1.0, 1.0]}, "measurements[0][0]"),
    ({"measurements": [[1, "2", 2.0]], "motion": [1.0, 1.0]}, "measurements[0][1]"),
    ({"measurements": "none", "motion": [1.0, 1.0]}, "measurements"),
    ({"motion": [1.0, 1.0]}, "measurements"),
    ({"measurements": [], "motion": [1.0, 1.0], "seq": -1}, "seq"),
    ({"measurements": [], "motion": [1.0, 1.0], "moton_noise": 1.0}, "moton_noise"),
]


def post_raw(http: httpx.Client, path: str, body: object) -> httpx.Response:
    """Posts JSON as Python writes it, NaN and Infinity included (httpx refuses those)."""
    return http.post(path, content=json.dumps(body), headers={"content-type": "application/json"})


@pytest.mark.parametrize("body,field", BAD_STEPS)
def test_bad_steps_are_refused_naming_the_field_and_change_nothing(http: Client, body: Any, field: str) -> None:
    sid = new_session(http)
    assert http.post(f"/sessions/{sid}/steps", json={"seq": 0, **STEP}).status_code == 200
    before = http.get(f"/sessions/{sid}/estimate").json()
    answer = post_raw(http, f"/sessions/{sid}/steps", body)
    assert answer.status_code == 422, answer.text
    assert field in answer.json()["detail"]
    assert http.get(f"/sessions/{sid}/estimate").json() == before
    assert http.post(f"/sessions/{sid}/steps", json={"seq": 1, **STEP}).status_code == 200


def test_a_bad_step_inside_data_refuses_the_whole_list(http: Client) -> None:
    sid = new_session(http)
    data = [[[[1, 1.0, 2.0]], [1.0, 1.0]], [[[1, NAN, 2.0]], [1.0, 1.0]]]
    answer = post_raw(http, f"/sessions/{sid}/data", data)
    assert answer.status_code == 422 and "data[1].measurements[0][1]" in answer.json()["detail"]
    assert post_raw(http, f"/sessions/{sid}/data", [[[]]]).status_code == 422
    assert http.get(f"/sessions/{sid}").json()["counts"]["steps"] == 0


def test_malformed_json_and_bad_settings_are_422(http: Client) -> None:
    sid = new_session(http)
    json_type = {"content-type": "application/json"}
    broken = http.post(f"/sessions/{sid}/steps", content=b'{"measurements": [', headers=json_type)
    assert broken.status_code == 422 and "JSON" in broken.json()["detail"]
    bad_settings: list[tuple[dict[str, Any], str]] = [
        ({"motion_noise": 0.0}, "motion_noise"),
        ({"measurement_noise": -2.0}, "measurement_noise"),
        ({"world_size": NAN}, "world_size"),
        ({"noise_model": "laplace"}, "noise_model"),
        ({"initial_pose": [1.0]}, "initial_pose"),
    ]
    for settings, field in bad_settings:
        answer = post_raw(http, "/sessions", {**SETTINGS, **settings})
        assert answer.status_code == 422 and field in answer.json()["detail"], settings
    assert [s["id"] for s in http.get("/sessions").json()] == [sid]
    assert http.post(f"/sessions/{sid}/steps?include=everything", json=STEP).status_code == 422


def test_unknown_sessions_are_404(http: Client) -> None:
    for method, path in [
        ("GET", "/sessions/nope"),
        ("DELETE", "/sessions/nope"),
        ("GET", "/sessions/nope/estimate"),
        ("GET", "/sessions/nope/information"),
    ]:
        assert http.request(method, path).status_code == 404
    assert http.post("/sessions/nope/steps", json=STEP).status_code == 404
    assert http.post("/sessions/nope/data", json=[]).status_code == 404


def test_information_is_the_notebooks_omega_and_xi(http: Client) -> None:
    sid = new_session(http)
    http.post(f"/sessions/{sid}/steps", json={"measurements": [[9, 10.0, -5.0]], "motion": [3.0, 4.0]})
    info = http.get(f"/sessions/{sid}/information").json()
    omega, xi = info["omega"], info["xi"]
    assert info["landmark_ids"] == ["9"] and len(omega) == len(xi) == 2 * 3  # p0, p1, one landmark
    w = 1.0 / 2.0  # the seed model: weight 1/noise
    # x0 row: prior 1, the motion and the sighting; x1 row: the motion only
    assert omega[0][0] == 1.0 + w + w and omega[0][2] == -w and omega[0][4] == -w
    assert omega[2][2] == w and xi[2] == w * 3.0 and xi[4] == w * 10.0
    estimate = http.get(f"/sessions/{sid}/estimate").json()
    mu = [c for p in estimate["poses"] for c in p] + estimate["landmarks"]["9"]
    for row, target in zip(omega, xi, strict=True):
        assert sum(a * b for a, b in zip(row, mu, strict=True)) == pytest.approx(target)


def test_information_is_413_above_the_limit(app: AppFactory) -> None:
    with app(env={"SLAM_INFORMATION_LIMIT": "5"}).client() as http:
        sid = new_session(http)
        http.post(f"/sessions/{sid}/data", json=[[[[1, 1.0, 1.0]], [1.0, 1.0]]] * 3)
        assert http.get(f"/sessions/{sid}/information").status_code == 200  # 4 poses + 1 landmark
        http.post(f"/sessions/{sid}/steps", json=STEP)
        answer = http.get(f"/sessions/{sid}/information")
        assert answer.status_code == 413 and "5" in answer.json()["detail"]


def test_the_docs_examples_work(http: Client) -> None:
    spec = http.get("/openapi.json").json()
    assert http.get("/docs").status_code == 200
    schemas = spec["components"]["schemas"]
    sid = http.post("/sessions", json=schemas["PointSessionIn"]["examples"][0]).json()["id"]
    step = http.post(f"/sessions/{sid}/steps", json=schemas["StepIn"]["examples"][0])
    assert step.status_code == 200 and step.json()["seq"] == 0
    data = spec["paths"]["/sessions/{session_id}/data"]["post"]["requestBody"]["content"]["application/json"]
    example = data["schema"]["examples"][0]
    assert http.post(f"/sessions/{sid}/data", json=example).json()["steps"] == 1 + len(example)


def test_with_sync_full_steps_retries_and_conflicts_behave_the_same(app: AppFactory) -> None:
    """SLAM_SYNC=full commits from the thread pool, not the event loop: the same answers."""
    full, normal = app(env={"SLAM_SYNC": "full"}), app()
    answers = []
    for served in (full, normal):
        with served.client() as http:
            sid = new_session(http)
            first = [http.post(f"/sessions/{sid}/steps", json={"seq": s, **STEP}).json() for s in range(3)]
            assert http.post(f"/sessions/{sid}/steps", json={"seq": 1, **STEP}).json() == first[1]
            assert http.post(f"/sessions/{sid}/steps", json={"seq": 5, **STEP}).json()["expected_seq"] == 3
            answers.append(first)
    assert answers[0] == answers[1]
