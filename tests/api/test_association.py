"""Sightings without ids through a real server process: POST and the stream answer ``associations``.

The reference for the ids: the engine fed the same steps in this process (its decisions are checked against a
brute force in tests/engine/test_association_point.py and tests/engine/se2/test_association.py).
"""

from __future__ import annotations

import json
from typing import Any, cast

import httpx
from websockets.sync.client import connect

from slam_service.engine import parse_settings
from slam_service.engine.point import PointSLAM
from slam_service.engine.se2 import SE2SLAM
from tests.conftest import ServiceFactory

SETTINGS = {"world_size": 40.0, "motion_noise": 0.2, "measurement_noise": 0.3, "noise_model": "gaussian",
            "initial_pose": [0.0, 0.0], "association_probability": 0.995, "new_landmark_probability": 0.9999}
STEPS = [
    {"measurements": [[None, 2.0, 1.0], ["k", -1.0, 0.0]], "motion": [0.5, 0.0]},
    {"measurements": [[None, 1.5, 1.02], [None, 5.0, 5.0], [None, 1.5 + 1.15, 1.0]], "motion": [0.5, 0.0]},
    {"measurements": [[None, 4.5, 5.0], ["k", -2.0, 0.0], [None, 1.0, 0.98]], "motion": [0.0, 0.0]},
]


def expected(settings: dict[str, Any] = SETTINGS, steps: list[dict[str, Any]] = STEPS) -> list[list[str | None]]:
    slam = cast(PointSLAM | SE2SLAM, parse_settings(settings).new())
    for step in steps:
        slam.step(step)
    return slam.associations()


def streamed(url: str, settings: dict[str, Any], steps: list[dict[str, Any]]) -> list[list[str | None]]:
    """The ``associations`` a new session's stream answers to ``steps``."""
    sid = httpx.post(f"{url}/sessions", json=settings).json()["id"]
    with connect(f"{url.replace('http://', 'ws://')}/sessions/{sid}/stream") as ws:
        for i, s in enumerate(steps):
            ws.send(json.dumps({"seq": i, **s}))
        return [json.loads(ws.recv(timeout=60))["associations"] for _ in steps]


def test_posted_and_streamed_steps_answer_the_ids_given_and_bad_input_is_refused_naming_the_field(
    service: ServiceFactory
) -> None:
    svc = service()
    want = expected()
    assert want[1][0] == want[2][2] == "~0.0" and want[2][0] == "~1.1" and None in want[1]  # the run is telling
    created = httpx.post(f"{svc.url}/sessions", json=SETTINGS)
    assert created.status_code == 201, created.text
    sid = created.json()["id"]
    assert created.json()["association_probability"] == 0.995
    answers = [httpx.post(f"{svc.url}/sessions/{sid}/steps", json={"seq": i, **s}).json() for i, s in enumerate(STEPS)]
    assert [a["associations"] for a in answers] == want
    assert set(answers[-1]["landmarks"]) == {"~0.0", "k", "~1.1"}  # the one kept aside made nothing
    retry = httpx.post(f"{svc.url}/sessions/{sid}/steps", json={"seq": 1, **STEPS[1]})
    assert retry.status_code == 200 and retry.json()["associations"] == want[1]
    named = httpx.post(f"{svc.url}/sessions/{sid}/steps", json={"measurements": [["k", 1.0, 1.0]], "motion": [0, 0]})
    assert "associations" not in named.json()  # nothing decided: every sighting named its landmark

    assert streamed(svc.url, SETTINGS, STEPS) == want

    for body, field in [
        ({"measurements": [["~0.0", 1.0, 1.0]], "motion": [0, 0]}, "measurements[0][0] (landmark id): landmark ids"),
        ({"measurements": [[None, 1.0, None]], "motion": [0, 0]}, "measurements[0][2] (dy)"),
    ]:
        refused = httpx.post(f"{svc.url}/sessions/{sid}/steps", json=body)
        assert refused.status_code == 422 and field in refused.json()["detail"], refused.text
    for settings, field in [({"association_probability": 1.5}, "association_probability"),
                            ({"association_probability": 0.9, "new_landmark_probability": 0.5},
                             "new_landmark_probability"), ({"association_confidence": 1.0}, "association_confidence")]:
        refused = httpx.post(f"{svc.url}/sessions", json={**SETTINGS, **settings})
        assert refused.status_code == 422 and field in refused.json()["detail"], refused.text
    assert httpx.get(f"{svc.url}/sessions/{sid}").json()["counts"]["steps"] == len(STEPS) + 1


SE2 = {"model": "se2", "motion_noise": [0.05, 0.05, 0.01], "measurement_noise": [0.1, 0.02],
       "association_probability": 0.995}
SE2_STEPS = [  # a tree ahead-left, a post behind (bearing ±π), a named one; the tree and k re-seen after a turn
    {"measurements": [[None, 4.0, 0.5], [None, 3.0, 3.13], ["k", 2.0, -1.0]], "motion": [0.0, 0.0, 0.0]},
    {"measurements": [[None, 3.0, -3.13], [None, 4.02, 0.5], [None, 4.0, 0.555]], "motion": [0.5, 0.0, 0.3]},
    {"measurements": [["k", 1.777, -1.538], [None, 3.57, 0.268], [None, 9.0, 0.0]], "motion": [0.0, 0.0, 0.0]},
]


def test_an_se2_session_answers_the_ids_given_posted_streamed_or_sent_at_once_and_a_retry_is_recognised(
    service: ServiceFactory
) -> None:
    svc = service()
    want = expected(SE2, SE2_STEPS)
    # re-seen across ±π; two sightings of one tree, either of which may be it (a rival within the
    # confidence's margin): both aside; new: telling
    assert want[1:] == [["~0.1", None, None], ["k", "~0.0", "~2.2"]]
    created = httpx.post(f"{svc.url}/sessions", json=SE2)
    assert created.status_code == 201, created.text
    sid = created.json()["id"]
    assert created.json()["association_probability"] == 0.995 and created.json()["new_landmark_probability"] == 0.9999
    assert created.json()["association_confidence"] == 0.9
    answers = [httpx.post(f"{svc.url}/sessions/{sid}/steps", json={"seq": i, **s}).json()
               for i, s in enumerate(SE2_STEPS)]
    assert [a["associations"] for a in answers] == want
    retry = httpx.post(f"{svc.url}/sessions/{sid}/steps", json={"seq": 1, **SE2_STEPS[1]})
    assert retry.status_code == 200 and retry.json()["associations"] == want[1]
    assert set(answers[-1]["landmarks"]) == {i for ids in want for i in ids if i is not None}

    at_once = httpx.post(f"{svc.url}/sessions", json=SE2).json()["id"]  # /data: each step after the ones before
    sent = httpx.post(f"{svc.url}/sessions/{at_once}/data", json=SE2_STEPS)
    assert sent.status_code == 200, sent.text
    assert sent.json()["landmarks"] == answers[-1]["landmarks"]
    assert streamed(svc.url, SE2, SE2_STEPS) == want

    for body, field in [
        ({"measurements": [[1.5, 3.0, 0.1]], "motion": [0, 0, 0]}, "measurements[0][0] (landmark id)"),
        ({"measurements": [[None, 3.0, 0.1]], "loop_closures": [[None, 0, 0, 0]], "motion": [0, 0, 0]},
         "loop_closures[0][0] (pose)"),
    ]:
        refused = httpx.post(f"{svc.url}/sessions/{sid}/steps", json=body)
        assert refused.status_code == 422 and field in refused.json()["detail"], refused.text
    refused = httpx.post(f"{svc.url}/sessions", json={**SE2, "new_landmark_probability": 0.5})
    assert refused.status_code == 422 and "new_landmark_probability" in refused.json()["detail"], refused.text
    assert httpx.get(f"{svc.url}/sessions/{sid}").json()["counts"]["steps"] == len(SE2_STEPS)
