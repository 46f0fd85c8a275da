"""kill -9 of a real slam-service, restart, and nothing acknowledged is lost."""

from __future__ import annotations

import threading
import time

import httpx

from clients.robot import make_data
from slam_service.engine import parse_settings
from slam_service.store import SQLiteStore

SETTINGS = {"world_size": 100.0, "motion_noise": 2.0, "measurement_noise": 2.0}


def steps_of(data: list) -> list[dict]:
    return [{"measurements": measurements, "motion": motion} for measurements, motion in data]


def uninterrupted(svc, steps: list[dict]) -> tuple[list[dict], dict]:
    """Every step's answer and the final estimate from a run nobody disturbed."""
    with httpx.Client(base_url=svc.url, timeout=30.0) as http:
        sid = http.post("/sessions", json=SETTINGS).json()["id"]
        answers = [http.post(f"/sessions/{sid}/steps", json={"seq": i, **s}).json() for i, s in enumerate(steps)]
        return answers, http.get(f"/sessions/{sid}/estimate").json()


def post_until_acknowledged(http: httpx.Client, sid: str, seq: int, step: dict, deadline: float) -> dict:
    """What a robot does: repeat the same seq until the service answers it."""
    while True:
        try:
            answer = http.post(f"/sessions/{sid}/steps", json={"seq": seq, **step})
        except httpx.TransportError:
            assert time.monotonic() < deadline, f"seq {seq} never acknowledged"
            time.sleep(0.01)
            continue
        assert answer.status_code == 200, answer.text  # a 409 here would mean a lost or doubled step
        return answer.json()


def test_kill_9_mid_stream_then_restart_loses_nothing(service):
    steps = steps_of(make_data(N=301, num_landmarks=12, world_size=100.0, seed=7).data)
    expected_answers, expected_estimate = uninterrupted(service(), steps)

    svc = service()
    sids = [httpx.post(f"{svc.url}/sessions", json=SETTINGS).json()["id"] for _ in range(2)]
    answers: dict[str, list[dict]] = {sid: [] for sid in sids}
    deadline = time.monotonic() + 120.0
    failures: list[BaseException] = []

    def drive() -> None:
        try:
            with httpx.Client(base_url=svc.url, timeout=10.0) as http:  # the port survives restarts
                for seq, step in enumerate(steps):
                    for sid in sids:  # two sessions, interleaved
                        answers[sid].append(post_until_acknowledged(http, sid, seq, step, deadline))
        except BaseException as error:  # reported by the main thread
            failures.append(error)

    driver = threading.Thread(target=drive)
    driver.start()
    for crash_at in (60, 180):  # kill while the driver keeps posting, so a step is in flight
        while len(answers[sids[-1]]) < crash_at and driver.is_alive():
            time.sleep(0.005)
        svc.kill()
        svc.restart()
    driver.join(timeout=150.0)
    assert not driver.is_alive() and not failures, failures

    with httpx.Client(base_url=svc.url) as http:
        for sid in sids:
            assert answers[sid] == expected_answers  # every answer, exactly, across both crashes
            assert http.get(f"/sessions/{sid}/estimate").json() == expected_estimate
            assert http.get(f"/sessions/{sid}").json()["counts"]["steps"] == len(steps)
    svc.kill()
    svc.restart()  # and once more from cold, every session replayed from the file
    with httpx.Client(base_url=svc.url) as http:
        assert sorted(s["id"] for s in http.get("/sessions").json()) == sorted(sids)
        for sid in sids:
            assert http.get(f"/sessions/{sid}/estimate").json() == expected_estimate
            assert http.post(f"/sessions/{sid}/steps", json={"seq": len(steps), **steps[0]}).status_code == 200


def test_a_step_committed_just_before_the_crash_answers_its_retry(service):
    """The window between commit and answer: the step is in the file, the client never heard."""
    steps = steps_of(make_data(N=21, num_landmarks=5, seed=2).data)
    expected_answers, expected_estimate = uninterrupted(service(), steps)

    svc = service()
    sid = httpx.post(f"{svc.url}/sessions", json=SETTINGS).json()["id"]
    with httpx.Client(base_url=svc.url) as http:
        for seq, step in enumerate(steps[:-1]):
            assert http.post(f"/sessions/{sid}/steps", json={"seq": seq, **step}).status_code == 200
    svc.kill()
    # What the service had committed when it died: the last step, written as it writes it.
    store = SQLiteStore(svc.db)
    step = parse_settings(SETTINGS).parse_step(steps[-1])
    store.append_steps(sid, len(steps) - 1, [step.to_json()])
    store.close()
    svc.restart()

    retry = httpx.post(f"{svc.url}/sessions/{sid}/steps", json={"seq": len(steps) - 1, **steps[-1]})
    assert retry.status_code == 200 and retry.json() == expected_answers[-1]
    assert httpx.get(f"{svc.url}/sessions/{sid}/estimate").json() == expected_estimate
