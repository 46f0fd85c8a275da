"""Sightings without ids through a real server process: POST and the stream answer ``associations``.

The reference for the ids: the engine fed the same steps in this process (its decisions are checked against a
brute force in tests/engine/test_association_point.py).
"""

from __future__ import annotations

import json
from typing import cast

import httpx
from websockets.sync.client import connect

from slam_service.engine import parse_settings
from slam_service.engine.point import PointSLAM
from tests.conftest import ServiceFactory

SETTINGS = {"world_size": 40.0, "motion_noise": 0.2, "measurement_noise": 0.3, "noise_model": "gaussian",
            "initial_pose": [0.0, 0.0], "association_probability": 0.995, "new_landmark_probability": 0.9999}
STEPS = [
    {"measurements": [[None, 2.0, 1.0], ["k", -1.0, 0.0]], "motion": [0.5, 0.0]},
    {"measurements": [[None, 1.5, 1.02], [None, 5.0, 5.0], [None, 1.5 + 1.15, 1.0]], "motion": [0.5, 0.0]},
    {"measurements": [[None, 4.5, 5.0], ["k", -2.0, 0.0], [None, 1.0, 0.98]], "motion": [0.0, 0.0]},
]


def expected() -> list[list[str | None]]:
    slam = cast(PointSLAM, parse_settings(SETTINGS).new())
    for step in STEPS:
        slam.step(step)
    return slam.associations()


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

    streamed = httpx.post(f"{svc.url}/sessions", json=SETTINGS).json()["id"]
    with connect(f"{svc.url.replace('http://', 'ws://')}/sessions/{streamed}/stream") as ws:
        for i, s in enumerate(STEPS):
            ws.send(json.dumps({"seq": i, **s}))
        assert [json.loads(ws.recv(timeout=60))["associations"] for _ in STEPS] == want

    for body, field in [
        ({"measurements": [["~0.0", 1.0, 1.0]], "motion": [0, 0]}, "measurements[0][0] (landmark id): landmark ids"),
        ({"measurements": [[None, 1.0, None]], "motion": [0, 0]}, "measurements[0][2] (dy)"),
    ]:
        refused = httpx.post(f"{svc.url}/sessions/{sid}/steps", json=body)
        assert refused.status_code == 422 and field in refused.json()["detail"], refused.text
    for settings, field in [({"association_probability": 1.5}, "association_probability"),
                            ({"association_probability": 0.9, "new_landmark_probability": 0.5},
                             "new_landmark_probability")]:
        refused = httpx.post(f"{svc.url}/sessions", json={**SETTINGS, **settings})
        assert refused.status_code == 422 and field in refused.json()["detail"], refused.text
    assert httpx.get(f"{svc.url}/sessions/{sid}").json()["counts"]["steps"] == len(STEPS) + 1
