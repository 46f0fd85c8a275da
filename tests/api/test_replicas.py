"""Replicas of the service on one PostgreSQL: any request may go to any of them, in any order.

Each test compares the final estimate exactly with the engine fed the same steps
in this process (what an undisturbed single process answers), and checks that
every acknowledged step is there.
"""

from __future__ import annotations

import json
import random
import threading
import time
from collections.abc import Callable
from typing import Any

import httpx
import pytest

from clients.robot import make_data
from slam_service.engine import create
from slam_service.testing import SlamService
from slam_service.testing_pg import PostgresCluster
from tests.conftest import ServiceFactory

SETTINGS = {"world_size": 100.0, "motion_noise": 2.0, "measurement_noise": 2.0}


def steps_of(n: int, seed: int) -> list[dict[str, Any]]:
    return [{"measurements": m, "motion": d} for m, d in make_data(N=n + 1, num_landmarks=6, seed=seed).data]


def reference(steps: list[dict[str, Any]]) -> dict[str, Any]:
    """The estimate of an undisturbed run, as /estimate answers it."""
    slam = create(SETTINGS)
    for step in steps:
        slam.step(step)
    return json.loads(json.dumps({"steps": slam.steps, "poses": slam.poses().tolist(), "landmarks": slam.landmarks()}))


Replicas = Callable[..., list[SlamService]]  # n -> n replicas


@pytest.fixture
def replicas(service: ServiceFactory, postgres_url: str) -> Replicas:
    """Start ``n`` replicas on one new database."""
    return lambda n=2: [service(db_path=postgres_url) for _ in range(n)]


def post(url: str, path: str, body: object, deadline: float, **headers: str) -> httpx.Response:
    """POST until a replica answers with something other than a 503 (or the deadline passes)."""
    while True:
        try:
            answer = httpx.post(f"{url}{path}", json=body, headers=headers, timeout=10.0)
            if answer.status_code != 503:
                return answer
        except httpx.TransportError:
            pass
        assert time.monotonic() < deadline, f"no answer from {url}{path}"
        time.sleep(0.05)


def test_steps_sent_to_random_replicas_give_the_single_process_estimate(replicas: Replicas) -> None:
    a, b = replicas()
    steps = steps_of(40, seed=3)
    chance = random.Random(7)
    sid = httpx.post(f"{a.url}/sessions", json=SETTINGS).json()["id"]
    answers = []
    for seq, step in enumerate(steps):
        answers.append(httpx.post(f"{chance.choice((a, b)).url}/sessions/{sid}/steps", json={"seq": seq, **step}))
        assert answers[-1].status_code == 200, answers[-1].text
    expected = reference(steps)
    for svc in (a, b):
        assert httpx.get(f"{svc.url}/sessions/{sid}/estimate").json() == expected
    # a retry to either replica gets the first answer; a seq ahead or taken is 409 with expected_seq from either
    for seq in (len(steps) - 1, 5):
        for svc in (a, b):
            retry = httpx.post(f"{svc.url}/sessions/{sid}/steps", json={"seq": seq, **steps[seq]})
            assert retry.json() == answers[seq].json()
    other = {"measurements": [], "motion": [1.0, 1.0]}
    for svc in (a, b):
        for seq in (3, len(steps) + 2):
            conflict = httpx.post(f"{svc.url}/sessions/{sid}/steps", json={"seq": seq, **other})
            assert conflict.status_code == 409 and conflict.json()["expected_seq"] == len(steps)


def test_a_delete_through_one_replica_is_seen_by_the_other(replicas: Replicas) -> None:
    a, b = replicas()
    sid = httpx.post(f"{a.url}/sessions", json=SETTINGS).json()["id"]
    step = steps_of(1, seed=1)[0]
    assert httpx.post(f"{b.url}/sessions/{sid}/steps", json={"seq": 0, **step}).status_code == 200  # b holds it
    assert httpx.delete(f"{a.url}/sessions/{sid}").status_code == 204
    for answer in (httpx.post(f"{b.url}/sessions/{sid}/steps", json={"seq": 1, **step}),
                   httpx.post(f"{b.url}/sessions/{sid}/steps", json={"seq": 0, **step}),
                   httpx.get(f"{b.url}/sessions/{sid}/estimate")):
        assert answer.status_code == 404 and answer.json()["code"] == "not_found", answer.text


def test_kill_9_of_a_replica_three_times_mid_stream_loses_nothing(replicas: Replicas) -> None:
    a, b = replicas()
    steps = steps_of(60, seed=5)
    sid = httpx.post(f"{a.url}/sessions", json=SETTINGS).json()["id"]
    deadline = time.monotonic() + 120
    current, spare = a, b
    for seq, step in enumerate(steps):
        if seq in (10, 25, 40):  # the replica in use dies; the client moves to the other, which comes back later
            current.kill()
            current, spare = spare, current
            spare.start()
        answer = post(current.url, f"/sessions/{sid}/steps", {"seq": seq, **step}, deadline)
        assert answer.status_code == 200 and answer.json()["seq"] == seq, answer.text
    expected = reference(steps)
    for svc in (a, b):
        assert httpx.get(f"{svc.url}/sessions/{sid}/estimate").json() == expected


def test_two_clients_racing_on_one_session_through_two_replicas(replicas: Replicas) -> None:
    a, b = replicas()
    steps = steps_of(30, seed=9)
    sid = httpx.post(f"{a.url}/sessions", json=SETTINGS).json()["id"]
    acknowledged: dict[str, list[int]] = {"a": [], "b": []}

    def drive(name: str, url: str) -> None:
        # both send the same run; each seq is applied once, and the loser's send is a retry or a 409 to skip
        deadline = time.monotonic() + 120
        for seq, step in enumerate(steps):
            answer = post(url, f"/sessions/{sid}/steps", {"seq": seq, **step}, deadline)
            assert answer.status_code in (200, 409), answer.text
            if answer.status_code == 200:
                acknowledged[name].append(answer.json()["seq"])

    threads = [threading.Thread(target=drive, args=(n, s.url)) for n, s in (("a", a), ("b", b))]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    assert sorted(set(acknowledged["a"]) | set(acknowledged["b"])) == list(range(len(steps)))
    assert httpx.get(f"{b.url}/sessions/{sid}/estimate").json() == reference(steps)


def test_postgresql_stopped_mid_stream_is_503_with_retry_after_and_loses_nothing(
    replicas: Replicas, postgres_cluster: PostgresCluster
) -> None:
    (a,) = replicas(1)
    steps = steps_of(20, seed=11)
    sid = httpx.post(f"{a.url}/sessions", json=SETTINGS).json()["id"]
    for seq, step in enumerate(steps[:10]):
        assert httpx.post(f"{a.url}/sessions/{sid}/steps", json={"seq": seq, **step}).status_code == 200
    postgres_cluster.stop("immediate")
    try:
        down = httpx.post(f"{a.url}/sessions/{sid}/steps", json={"seq": 10, **steps[10]}, timeout=30.0)
        assert down.status_code == 503 and down.headers["Retry-After"], down.text
        assert down.json()["code"] == "storage_unavailable"
    finally:
        postgres_cluster.start()
    deadline = time.monotonic() + 60
    for seq, step in enumerate(steps[10:], 10):
        assert post(a.url, f"/sessions/{sid}/steps", {"seq": seq, **step}, deadline).status_code == 200
    assert httpx.get(f"{a.url}/sessions/{sid}/estimate").json() == reference(steps)


def test_an_idempotency_key_makes_one_session_and_one_append_across_replicas(replicas: Replicas) -> None:
    a, b = replicas()
    first = httpx.post(f"{a.url}/sessions", json=SETTINGS, headers={"Idempotency-Key": "k1"})
    again = httpx.post(f"{b.url}/sessions", json=SETTINGS, headers={"Idempotency-Key": "k1"})
    assert first.status_code == again.status_code == 201 and again.json() == first.json()
    assert len(httpx.get(f"{a.url}/sessions").json()) == 1
    sid = first.json()["id"]
    data = [[s["measurements"], s["motion"]] for s in steps_of(5, seed=2)]
    one = httpx.post(f"{a.url}/sessions/{sid}/data", json=data, headers={"Idempotency-Key": "d1"})
    httpx.post(f"{a.url}/sessions/{sid}/steps", json={"measurements": [], "motion": [1.0, 0.0]})  # a step after it
    two = httpx.post(f"{b.url}/sessions/{sid}/data", json=data, headers={"Idempotency-Key": "d1"})
    assert one.status_code == two.status_code == 200 and two.json() == one.json()
    assert httpx.get(f"{b.url}/sessions/{sid}").json()["counts"]["steps"] == 6
    reused = httpx.post(f"{b.url}/sessions", json={**SETTINGS, "world_size": 50.0}, headers={"Idempotency-Key": "k1"})
    assert reused.status_code == 409 and reused.json()["code"] == "idempotency_conflict"


def test_readiness_says_whether_the_database_answers_while_liveness_stays(
    replicas: Replicas, postgres_cluster: PostgresCluster
) -> None:
    (a,) = replicas(1)
    assert httpx.get(f"{a.url}/readyz").json()["status"] == "ready"
    postgres_cluster.stop("immediate")
    try:
        down = httpx.get(f"{a.url}/readyz", timeout=30.0)
        assert down.status_code == 503 and down.json()["code"] == "storage_unavailable" and down.headers["Retry-After"]
        assert httpx.get(f"{a.url}/healthz").status_code == 200
    finally:
        postgres_cluster.start()
    deadline = time.monotonic() + 30
    while httpx.get(f"{a.url}/readyz", timeout=30.0).status_code != 200:
        assert time.monotonic() < deadline
        time.sleep(0.1)
