"""SE(2) sessions through the API, beside the point model's; and a database from before models."""

from __future__ import annotations

import json
import math
import sqlite3
from pathlib import Path
from typing import Any

import httpx
import pytest

from tests.conftest import AppFactory

SE2 = {"model": "se2", "motion_noise": [0.1, 0.1, 0.02], "measurement_noise": [0.5, 0.05], "initial_pose": [1, 2, 0.5]}
STEPS = [
    {"measurements": [[7, 12.1, 0.42], ["tree", 5.0, -1.0]], "motion": [1.0, 0.0, 0.05]},
    {"measurements": [[7, 11.2, 0.40]], "loop_closures": [], "motion": [1.0, 0.1, 0.1]},
    {"measurements": [], "loop_closures": [[0, 2.0, 0.1, 0.15]], "motion": [0.5, 0.0, -0.1],
     "motion_noise": [0.2, 0.2, 0.05]},
]


def test_an_se2_session_takes_steps_and_answers_poses_with_headings(app: AppFactory) -> None:
    def check(client: httpx.Client) -> None:
        made = client.post("/sessions", json={**SE2, "name": "robot"})
        assert made.status_code == 201, made.text
        session = made.json()
        assert session["model"] == "se2" and session["loop_closure_noise"] == SE2["motion_noise"]
        assert session["counts"] == {"steps": 0, "poses": 1, "landmarks": 0}
        sid = session["id"]
        answers = [(client.post(f"/sessions/{sid}/steps", json={"seq": i, **s})).json() for i, s in enumerate(STEPS)]
        assert [a["seq"] for a in answers] == [0, 1, 2] and all(len(a["pose"]) == 3 for a in answers)
        assert set(answers[0]["landmarks"]) == {"7", "tree"}
        estimate = (client.get(f"/sessions/{sid}/estimate?covariance=true")).json()
        assert len(estimate["poses"]) == 4 and all(len(p) == 3 for p in estimate["poses"])
        assert estimate["poses"][-1] == answers[-1]["pose"]
        assert estimate["poses"][0] == pytest.approx([1, 2, 0.5], abs=1e-2)  # held by the prior
        assert estimate["loop_closures"] == [[0, 2]]
        pose, landmarks = estimate["covariance"]["pose"], estimate["covariance"]["landmarks"]
        assert len(pose) == 3 and all(len(row) == 3 for row in pose) and pose[0][1] == pytest.approx(pose[1][0])
        assert set(landmarks) == {"7", "tree"} and all(len(c) == 2 for c in landmarks.values())
        retry = client.post(f"/sessions/{sid}/steps", json={"seq": 1, **STEPS[1]})
        assert retry.json() == answers[1]
        conflict = client.post(f"/sessions/{sid}/steps", json={"seq": 1, **STEPS[0]})
        assert conflict.status_code == 409 and conflict.json()["expected_seq"] == 3
        listed = (client.get("/sessions")).json()
        assert [s["model"] for s in listed] == ["se2"]
        data = client.post(f"/sessions/{sid}/data?landmarks=none", json=STEPS[:2])
        assert data.status_code == 200 and data.json()["steps"] == 5 and "landmarks" not in data.json()

    check(app().client())


BAD_SE2_STEPS = [
    ({"measurements": [], "loop_closures": [[1, 0.0, 0.0, 0.0]], "motion": [1.0, 0.0, 0.0]}, "loop_closures[0][0]"),
    ({"measurements": [[1, 1.0, math.nan]], "motion": [1.0, 0.0, 0.0]}, "measurements[0][2] (bearing)"),
    ({"measurements": [[1, -1.0, 0.0]], "motion": [1.0, 0.0, 0.0]}, "measurements[0][1] (range)"),
    ({"measurements": [], "motion": [1.0, 0.0]}, "motion"),
    ({"measurements": [], "motion": [1.0, 0.0, 0.0], "motion_noise": 2.0}, "motion_noise"),
    ({"measurements": [[1, 2e9, 0.0]], "motion": [1.0, 0.0, 0.0]}, "SLAM_MAX_COORDINATE"),
    ({"measurements": [[1, 1.0, 0.0, 0.0, 0.1]], "motion": [1.0, 0.0, 0.0]}, "measurements[0][3]"),
]


@pytest.mark.parametrize("step, names", BAD_SE2_STEPS, ids=[names for _, names in BAD_SE2_STEPS])
def test_a_bad_se2_step_is_422_naming_the_field_and_changes_nothing(
    app: AppFactory, step: dict[str, Any], names: Any
) -> None:
    def check(client: httpx.Client) -> None:
        sid = (client.post("/sessions", json=SE2)).json()["id"]
        client.post(f"/sessions/{sid}/steps", json={"seq": 0, **STEPS[0]})
        before = (client.get(f"/sessions/{sid}/estimate")).json()
        body = json.dumps({"seq": 1, **step})  # NaN as JavaScript spells it, which Python's json reads
        answer = client.post(f"/sessions/{sid}/steps", content=body, headers={"content-type": "application/json"})
        assert answer.status_code == 422 and names in answer.json()["detail"], answer.text
        assert (client.get(f"/sessions/{sid}/estimate")).json() == before

    check(app().client())


@pytest.mark.parametrize("settings, names", [
    ({**SE2, "motion_noise": [0.1, 0.1]}, "motion_noise"),
    ({**SE2, "robust": {"kernel": "tukey", "scale": 1}}, "robust"),
    ({**SE2, "heading": 1}, "heading"),
    ({"model": "polar"}, "model"),
    ({"world_size": 100, "initial_pose": [1, 2, 3]}, "initial_pose"),
])
def test_bad_settings_of_either_model_are_422_naming_the_field(
    app: AppFactory, settings: dict[str, Any], names: Any
) -> None:
    def check(client: httpx.Client) -> None:
        answer = client.post("/sessions", json=settings)
        assert answer.status_code == 422 and names in answer.json()["detail"], answer.text
        assert (client.get("/sessions")).json() == []

    check(app().client())


def test_the_docs_examples_of_both_models_work(app: AppFactory) -> None:
    def check(client: httpx.Client) -> None:
        schemas = (client.get("/openapi.json")).json()["components"]["schemas"]
        for session, step in (("PointSessionIn", 0), ("SE2SessionIn", 1)):
            sid = (client.post("/sessions", json=schemas[session]["examples"][0])).json()["id"]
            answer = client.post(f"/sessions/{sid}/steps", json=schemas["StepIn"]["examples"][step])
            assert answer.status_code == 200, answer.text

    check(app().client())


# A file as the service wrote it before models: settings without "model", steps as [measurements, motion, noise].
OLD_SETTINGS = {"world_size": 100.0, "motion_noise": 2.0, "measurement_noise": 2.0, "initial_pose": [50.0, 50.0],
                "noise_model": "seed"}
OLD_STEPS = [[[["1", 19.46, 23.84], ["2", -13.2, 11.71]], [-12.26, -15.8], None],
             [[["1", 31.5, 39.1, 3.0]], [-12.26, -15.8], 1.5]]
OLD_SCHEMA = """
CREATE TABLE sessions (id TEXT PRIMARY KEY, name TEXT, settings TEXT NOT NULL, created_at REAL NOT NULL,
                       tenant TEXT NOT NULL DEFAULT '');
CREATE TABLE steps (session_id TEXT NOT NULL REFERENCES sessions(id) ON DELETE CASCADE, seq INTEGER NOT NULL,
                    body TEXT NOT NULL, PRIMARY KEY (session_id, seq)) WITHOUT ROWID;
CREATE INDEX sessions_by_tenant ON sessions (tenant, created_at, id);
"""


def test_a_database_from_before_models_opens_and_replays_unchanged(app: AppFactory, tmp_path: Path) -> None:
    path = tmp_path / "old.db"
    db = sqlite3.connect(path)
    db.executescript(OLD_SCHEMA)
    db.execute("INSERT INTO sessions VALUES ('old', 'demo', ?, 1.0, '')", (json.dumps(OLD_SETTINGS),))
    db.executemany("INSERT INTO steps VALUES ('old', ?, ?)",
                   [(i, json.dumps(s, separators=(",", ":"))) for i, s in enumerate(OLD_STEPS)])
    db.commit()
    db.close()

    def check(client: httpx.Client) -> None:
        fresh = (client.post("/sessions", json=OLD_SETTINGS)).json()["id"]
        for i, (measurements, motion, noise) in enumerate(OLD_STEPS):
            step = {"measurements": measurements, "motion": motion, **({"motion_noise": noise} if noise else {})}
            expected = (client.post(f"/sessions/{fresh}/steps", json={"seq": i, **step})).json()
            assert (client.post("/sessions/old/steps", json={"seq": i, **step})).json() == expected  # a retry
        old = (client.get("/sessions/old")).json()
        assert old["model"] == "point" and old["counts"]["steps"] == 2 and old["name"] == "demo"
        assert (client.get("/sessions/old/estimate")).json() == (client.get(f"/sessions/{fresh}/estimate")).json()

    check(app(db_path=path).client())
