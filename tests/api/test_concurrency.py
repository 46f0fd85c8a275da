"""Clients racing on one session through a real slam-service process."""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import httpx

from clients.robot import make_data

SETTINGS = {"world_size": 100.0, "motion_noise": 2.0, "measurement_noise": 2.0}
THREADS = 8


def test_racing_appends_apply_one_at_a_time_in_the_order_answered(service):
    svc = service()
    data = make_data(N=161, num_landmarks=10, seed=5).data  # 160 steps, 20 a thread
    sid = httpx.post(f"{svc.url}/sessions", json=SETTINGS).json()["id"]

    def post_share(share: list) -> list[tuple[int, list]]:
        with httpx.Client(base_url=svc.url, timeout=30.0) as http:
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
    with httpx.Client(base_url=svc.url) as http:
        replay = http.post("/sessions", json=SETTINGS).json()["id"]
        expected = http.post(f"/sessions/{replay}/data", json=[step for _, step in applied]).json()
        assert http.get(f"/sessions/{sid}/estimate").json() == expected


def test_racing_retries_of_one_seq_apply_it_once(service):
    svc = service()
    sid = httpx.post(f"{svc.url}/sessions", json=SETTINGS).json()["id"]
    step = {"seq": 0, "measurements": [[1, 19.46, 23.84]], "motion": [-12.26, -15.80]}

    def post(_: int) -> httpx.Response:
        return httpx.post(f"{svc.url}/sessions/{sid}/steps", json=step, timeout=30.0)

    with ThreadPoolExecutor(THREADS) as pool:
        answers = list(pool.map(post, range(THREADS * 2)))
    assert {a.status_code for a in answers} == {200}
    assert len({a.content for a in answers}) == 1  # byte for byte the same answer
    assert httpx.get(f"{svc.url}/sessions/{sid}").json()["counts"]["steps"] == 1


def test_sessions_raced_in_parallel_each_get_their_own_steps(service):
    svc = service()
    data = make_data(N=41, num_landmarks=6, seed=9).data
    sids = [httpx.post(f"{svc.url}/sessions", json=SETTINGS).json()["id"] for _ in range(THREADS)]

    def drive(sid: str) -> dict:
        with httpx.Client(base_url=svc.url, timeout=30.0) as http:
            for seq, (measurements, motion) in enumerate(data):
                body = {"seq": seq, "measurements": measurements, "motion": motion}
                assert http.post(f"/sessions/{sid}/steps", json=body).status_code == 200
            return http.get(f"/sessions/{sid}/estimate").json()

    with ThreadPoolExecutor(THREADS) as pool:
        estimates = list(pool.map(drive, sids))
    reference = httpx.post(f"{svc.url}/sessions", json=SETTINGS).json()["id"]
    expected = httpx.post(f"{svc.url}/sessions/{reference}/data", json=data).json()
    assert all(estimate == expected for estimate in estimates)
