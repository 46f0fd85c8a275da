"""A bounded load test on loopback: 50 sessions driven at once, 200 steps each, some sent twice.

One asyncio client with a connection per session. About one step in ten is
retried (the same seq and body) after its answer, and one in fifty is sent twice
at once: each must get the first answer again, byte for byte. At the end every
session holds exactly its 200 steps and the estimate an engine fed them here
gives. The throughput is printed, never asserted.
"""

from __future__ import annotations

import asyncio
import random
import time

import httpx

from clients.robot import make_data

from .common import SETTINGS, Reference, steps_of

SESSIONS = 50
STEPS = 200
SEED = 50


async def drive(http: httpx.AsyncClient, steps: list[dict], rng: random.Random) -> tuple[str, int]:
    """Create a session and post its steps in order; returns (its id, how many requests were retries)."""
    created = await http.post("/sessions", json=SETTINGS)
    assert created.status_code == 201, created.text
    sid = created.json()["id"]
    retries = 0
    for seq, step in enumerate(steps):
        body = {"seq": seq, **step}
        chance = rng.random()
        copies = 2 if chance < 0.02 else 1  # sent twice at once: a client that timed out and sent again
        answers = await asyncio.gather(*(http.post(f"/sessions/{sid}/steps", json=body) for _ in range(copies)))
        if chance > 0.9:  # sent again after its answer: the answer was lost on the way
            answers.append(await http.post(f"/sessions/{sid}/steps", json=body))
        retries += len(answers) - 1
        assert {a.status_code for a in answers} == {200}, [a.text for a in answers]
        assert len({a.content for a in answers}) == 1, f"seq {seq}: a retry answered otherwise"
        assert answers[0].json()["seq"] == seq
    return sid, retries


async def drive_all(url: str, worlds: list[list[dict]]) -> tuple[list[tuple[str, int]], float]:
    rng = random.Random(SEED)
    limits = httpx.Limits(max_connections=2 * SESSIONS, max_keepalive_connections=2 * SESSIONS)
    async with httpx.AsyncClient(base_url=url, timeout=60.0, limits=limits) as http:
        started = time.perf_counter()
        driven = await asyncio.gather(*(drive(http, steps, random.Random(rng.random())) for steps in worlds))
        return driven, time.perf_counter() - started


def test_fifty_sessions_in_parallel_lose_and_double_nothing(service, figure):
    worlds = [steps_of(make_data(N=STEPS + 1, num_landmarks=8, seed=SEED + i).data) for i in range(SESSIONS)]
    svc = service()
    driven, seconds = asyncio.run(drive_all(svc.url, worlds))
    with httpx.Client(base_url=svc.url, timeout=30.0) as http:
        for (sid, _), steps in zip(driven, worlds):
            assert http.get(f"/sessions/{sid}").json()["counts"]["steps"] == STEPS
            assert http.get(f"/sessions/{sid}/estimate").json() == Reference(steps).estimate()
    retries = sum(r for _, r in driven)
    steps_per_s = SESSIONS * STEPS / seconds
    figure(
        "load_steps_per_s", round(steps_per_s, 1),
        f"load: {SESSIONS} sessions x {STEPS} steps in parallel, {retries} retries, {seconds:.1f} s, "
        f"{steps_per_s:.0f} steps/s ({(SESSIONS * STEPS + retries) / seconds:.0f} requests/s) on loopback",
    )
