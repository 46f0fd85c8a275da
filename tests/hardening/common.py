"""What the hardening tests share: a session's settings, the reference run, a robot's retry loop."""

from __future__ import annotations

import time

import httpx

from slam_service.engine import GraphSLAM

SETTINGS = {"world_size": 100.0, "motion_noise": 2.0, "measurement_noise": 2.0}
RETRIED = 503  # "come back later": the step was not stored, so the same seq may be sent again


def steps_of(data: list) -> list[dict]:
    return [{"measurements": measurements, "motion": motion} for measurements, motion in data]


def reference_estimate(steps: list[dict]) -> dict:
    """``GET /estimate`` as it must read after ``steps``: an engine fed them here, in the test."""
    slam = GraphSLAM(**SETTINGS)
    for step in steps:
        slam.step(step["measurements"], step["motion"])
    landmarks = {str(i): list(xy) for i, xy in slam.landmarks().items()}
    return {"steps": slam.steps, "poses": slam.poses().tolist(), "landmarks": landmarks}


def new_session(http: httpx.Client) -> str:
    answer = http.post("/sessions", json=SETTINGS)
    assert answer.status_code == 201, answer.text
    return answer.json()["id"]


def post_until_acknowledged(
    http: httpx.Client, sid: str, seq: int, step: dict, deadline: float, on_retry=lambda: None
) -> dict:
    """What a robot does: send the same seq with the same step until the service answers it.

    No answer or a 503 is tried again (``on_retry`` is called first); anything but
    a 200 after that fails the test: a 409 would mean a step lost or doubled.
    """
    while True:
        try:
            answer = http.post(f"/sessions/{sid}/steps", json={"seq": seq, **step})
            if answer.status_code != RETRIED:
                assert answer.status_code == 200, f"seq {seq}: {answer.status_code} {answer.text}"
                assert answer.json()["seq"] == seq
                return answer.json()
        except httpx.TransportError:
            pass
        assert time.monotonic() < deadline, f"seq {seq} never acknowledged"
        on_retry()
        time.sleep(0.01)
