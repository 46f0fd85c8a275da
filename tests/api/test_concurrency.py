"""Clients racing on one session, from threads of their own, the app in process.

Their requests meet on the app's one event loop and its thread pool, as under
uvicorn: what is raced here is the sessions' locking, not the sockets.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from typing import Any

import httpx

from clients.robot import make_data
from tests.conftest import AppFactory
from tests.helpers import new_session

THREADS = 8


def test_racing_appends_apply_one_at_a_time_in_the_order_answered(app: AppFactory) -> None:
    served = app()
    data = make_data(N=161, num_landmarks=10, seed=5).data  # 160 steps, 20 a thread
    sid = new_session(served.client())

    def post_share(share: list[Any]) -> list[tuple[int, list[Any]]]:
        with served.client(timeout=30.0) as http:
            done = []
            for measurements, motion in share:
                answer = http.post(f"/sessions/{sid}/steps", json={"measurements": measurements, "motion": motion})
                assert answer.status_code == 200, answer.text
                done.append((answer.json()["seq"], [measurements, motion]))
            return done

    with ThreadPoolExecutor(THREADS) as pool:
        shares = pool.map(post_share, [data[i::THREADS] for i in range(THREADS)])
        applied = sorted(item for share in shares for item in share)

    assert [seq for seq, _ in applied] == list(range(len(data)))  # each seq once, none lost
    # Replayed in the order of the seqs answered, the steps give the very same estimate:
    # so each was applied whole, one at a time, in that order.
    with served.client() as http:
        replay = new_session(http)
        expected = http.post(f"/sessions/{replay}/data", json=[step for _, step in applied]).json()
        assert http.get(f"/sessions/{sid}/estimate").json() == expected


def test_racing_retries_of_one_seq_apply_it_once(app: AppFactory) -> None:
    served = app()
    sid = new_session(served.client())
    step = {"seq": 0, "measurements": [[1, 19.46, 23.84]], "motion": [-12.26, -15.80]}

    def post(_: int) -> httpx.Response:
        with served.client(timeout=30.0) as http:  # a client each, as robots that retry have
            return http.post(f"/sessions/{sid}/steps", json=step)

    with ThreadPoolExecutor(THREADS) as pool:
        answers = list(pool.map(post, range(THREADS * 2)))
    assert {a.status_code for a in answers} == {200}
    assert len({a.content for a in answers}) == 1  # byte for byte the same answer
    assert served.client().get(f"/sessions/{sid}").json()["counts"]["steps"] == 1


def test_sessions_raced_in_parallel_each_get_their_own_steps(app: AppFactory) -> None:
    served = app()
    data = make_data(N=41, num_landmarks=6, seed=9).data
    sids = [new_session(served.client()) for _ in range(THREADS)]

    def drive(sid: str) -> dict[str, Any]:
        with served.client(timeout=30.0) as http:
            for seq, (measurements, motion) in enumerate(data):
                body = {"seq": seq, "measurements": measurements, "motion": motion}
                assert http.post(f"/sessions/{sid}/steps", json=body).status_code == 200
            return http.get(f"/sessions/{sid}/estimate").json()

    with ThreadPoolExecutor(THREADS) as pool:
        estimates = list(pool.map(drive, sids))
    http = served.client()
    expected = http.post(f"/sessions/{new_session(http)}/data", json=data).json()
    assert all(estimate == expected for estimate in estimates)
