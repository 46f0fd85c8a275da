"""kill -9 of a real slam-service at random (seeded) points of a stream of steps, many times.

Each kill lands while a step is in flight: before it arrives, while it is
committed, or after its answer left. After each restart the session holds every
acknowledged step (and the in-flight one at most once), the robot sends the
in-flight step again with the same seq and goes on with the next, and at the end
the estimate is exactly an uninterrupted run's: an engine fed the same steps here.
"""

from __future__ import annotations

import contextlib
import random
import threading
import time
from collections.abc import Callable
from typing import Any

import httpx

from clients.robot import make_data
from slam_service.testing import SlamService
from tests.conftest import ServiceFactory
from tests.helpers import Reference, new_session, post_until_acknowledged, steps_of

KILLS = 20
SEED = 2026


def post_and_kill(svc: SlamService, http: httpx.Client, sid: str, seq: int, step: dict[str, Any], delay: float) -> bool:
    """Send step ``seq`` on a connection of its own, SIGKILL the server ``delay`` seconds later.

    True if it was acknowledged. ``http`` is made before the clock starts (a new
    client loads TLS certificates), and holds no connection afterwards.
    """
    answers: list[httpx.Response] = []

    def post() -> None:
        with contextlib.suppress(httpx.TransportError):  # the kill came first: no answer, as a robot would see it
            answers.append(http.post(f"/sessions/{sid}/steps", json={"seq": seq, **step}))

    sender = threading.Thread(target=post)
    sender.start()
    time.sleep(delay)
    svc.kill()
    sender.join()
    return bool(answers) and answers[0].status_code == 200


def read(svc: SlamService, http: httpx.Client, path: str) -> dict[str, Any]:
    answer = http.get(path)
    assert answer.status_code == 200, f"GET {path}: {answer.status_code} {answer.text}\n{svc.output()[-4000:]}"
    return answer.json()


def test_kill_9_at_random_points_of_a_stream_loses_nothing(
    service: ServiceFactory, figure: Callable[[str, object, str], None]
) -> None:
    rng = random.Random(SEED)
    steps = steps_of(make_data(N=161, num_landmarks=10, seed=SEED).data)  # 160 steps
    reference = Reference(steps)
    # seq 0 always: a session that has no step yet, rebuilt from nothing
    kills = {0, *rng.sample(range(1, len(steps)), KILLS - 1)}
    svc = service()
    # one client for the robot, one for the step in flight when the kill comes: a connection the
    # kill breaks fails its next request, which is retried (or read again) on a new one
    http = httpx.Client(base_url=svc.url, timeout=10.0)
    in_flight = httpx.Client(base_url=svc.url, timeout=10.0, limits=httpx.Limits(max_keepalive_connections=0))
    sid = new_session(http)
    survived, in_flight_stored, in_flight_answered = 0, 0, 0
    latency = 0.005  # seconds a step takes to be answered, a running mean
    for seq, step in enumerate(steps):
        if seq in kills:
            # anywhere from before the step arrives to after its answer left
            acknowledged = post_and_kill(svc, in_flight, sid, seq, step, rng.uniform(0.0, 2.0 * latency))
            svc.start()  # the same port and file
            http.close()  # its connections went with the process
            http = httpx.Client(base_url=svc.url, timeout=10.0)
            survived += 1
            stored = read(svc, http, f"/sessions/{sid}")["counts"]["steps"]
            # every acknowledged step is there; the one in flight at most once
            assert stored in ((seq + 1,) if acknowledged else (seq, seq + 1)), (seq, acknowledged, stored)
            assert read(svc, http, f"/sessions/{sid}/estimate") == reference.estimate(stored)
            in_flight_stored += stored - seq
            in_flight_answered += acknowledged
        # the in-flight step again with the same seq, then the next: each answered as if never killed
        started = time.perf_counter()
        answer = post_until_acknowledged(http, sid, seq, step, time.monotonic() + 60.0)
        latency = 0.8 * latency + 0.2 * (time.perf_counter() - started)
        assert answer == reference.answers[seq]
    assert read(svc, http, f"/sessions/{sid}/estimate") == reference.estimate()
    figure(
        "crashes_survived", survived,
        f"kill -9 survived: {survived} of {KILLS} (the step in flight: {KILLS - in_flight_stored} not yet stored, "
        f"{in_flight_stored - in_flight_answered} stored but not answered, {in_flight_answered} answered), "
        f"{len(steps)} steps, estimate exactly an uninterrupted run's",
    )
