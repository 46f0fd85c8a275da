"""kill -9 of a real slam-service, restart, and nothing acknowledged is lost."""

from __future__ import annotations

import threading
import time
from functools import partial
from typing import Any

import httpx

from clients.robot import make_data
from slam_service.engine import parse_settings
from slam_service.store import SQLiteStore, StoredStep
from tests.conftest import AppFactory, ServiceFactory
from tests.helpers import SETTINGS, eventually, post_until_acknowledged, steps_of


def uninterrupted(http: httpx.Client, steps: list[dict[str, Any]]) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """Every step's answer and the final estimate from a run nobody disturbed (the app in process)."""
    sid = http.post("/sessions", json=SETTINGS).json()["id"]
    answers = [http.post(f"/sessions/{sid}/steps", json={"seq": i, **s}).json() for i, s in enumerate(steps)]
    return answers, http.get(f"/sessions/{sid}/estimate").json()


def test_kill_9_mid_stream_then_restart_loses_nothing(service: ServiceFactory, app: AppFactory) -> None:
    steps = steps_of(make_data(N=301, num_landmarks=12, world_size=100.0, seed=7).data)
    expected_answers, expected_estimate = uninterrupted(app().client(), steps)

    svc = service()
    sids = [httpx.post(f"{svc.url}/sessions", json=SETTINGS).json()["id"] for _ in range(2)]
    answers: dict[str, list[dict[str, Any]]] = {sid: [] for sid in sids}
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
    def reached(step: int) -> bool:
        return len(answers[sids[-1]]) >= step or not driver.is_alive()

    for crash_at in (60, 180):  # kill while the driver keeps posting, so a step is in flight
        eventually(partial(reached, crash_at), f"step {crash_at} answered", 120.0)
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


def test_a_step_committed_just_before_the_crash_answers_its_retry(service: ServiceFactory, app: AppFactory) -> None:
    """The window between commit and answer: the step is in the file, the client never heard."""
    steps = steps_of(make_data(N=21, num_landmarks=5, seed=2).data)
    expected_answers, expected_estimate = uninterrupted(app().client(), steps)

    svc = service()
    sid = httpx.post(f"{svc.url}/sessions", json=SETTINGS).json()["id"]
    with httpx.Client(base_url=svc.url) as http:
        for seq, step in enumerate(steps[:-1]):
            assert http.post(f"/sessions/{sid}/steps", json={"seq": seq, **step}).status_code == 200
    svc.kill()
    # What the service had committed when it died: the last step, written as it writes it.
    store = SQLiteStore(svc.db)
    parsed = parse_settings(SETTINGS).parse_step(steps[-1])
    store.append_steps(sid, len(steps) - 1, [StoredStep(parsed.to_json())])
    store.close()
    svc.restart()

    retry = httpx.post(f"{svc.url}/sessions/{sid}/steps", json={"seq": len(steps) - 1, **steps[-1]})
    assert retry.status_code == 200 and retry.json() == expected_answers[-1]
    assert httpx.get(f"{svc.url}/sessions/{sid}/estimate").json() == expected_estimate
