"""A bounded load test on loopback: 50 sessions driven at once, 200 steps each, some sent twice.

One asyncio client, with a connection per session. About one step in ten is
retried (the same seq and body) after its answer, and one in fifty is sent twice
at once: each must get the first answer again, byte for byte. At the end every
session holds exactly its 200 steps and the estimate an engine fed them here
gives. The throughput is printed, never asserted, for three deployments: one
process on SQLite, one on PostgreSQL, and two replicas on one PostgreSQL (each
session's steps to one replica, its step sent twice at once to both).
"""

from __future__ import annotations

import asyncio
import json
import random
import time
from collections.abc import Callable
from typing import Any

import httpx
import pytest

from clients.robot import make_data
from tests.conftest import ServiceFactory
from tests.helpers import SETTINGS, Reference, steps_of

SESSIONS = 50
STEPS = 200
SEED = 50


class Connection:
    """One keep-alive HTTP/1.1 connection, with as little client as a load test can have.

    httpx's asyncio client spends about twice the service's CPU time per request,
    so on 2 cores the throughput would measure the client, not the service.
    """

    def __init__(self, url: str) -> None:
        self.host, port = url.removeprefix("http://").split(":")
        self.port = int(port)

    async def __aenter__(self) -> Connection:
        self.reader, self.writer = await asyncio.open_connection(self.host, self.port)
        return self

    async def __aexit__(self, *exc: object) -> None:
        self.writer.close()

    async def post(self, path: str, body: dict[str, Any]) -> tuple[int, bytes]:
        content = json.dumps(body).encode()
        head = f"POST {path} HTTP/1.1\r\nHost: {self.host}\r\nContent-Type: application/json\r\n"
        self.writer.write(f"{head}Content-Length: {len(content)}\r\n\r\n".encode() + content)
        lines = (await self.reader.readuntil(b"\r\n\r\n")).split(b"\r\n")
        length = next(int(line.split(b":")[1]) for line in lines if line.lower().startswith(b"content-length:"))
        return int(lines[0].split()[1]), await self.reader.readexactly(length)


async def drive(url: str, other: str, steps: list[dict[str, Any]], rng: random.Random) -> tuple[str, int]:
    """Create a session and post its steps in order through ``url`` (a twin sent at once through ``other``);
    returns (its id, how many requests were retries)."""
    async with Connection(url) as http:
        status, created = await http.post("/sessions", SETTINGS)
        assert status == 201, created
        sid = json.loads(created)["id"]
        retries = 0
        for seq, step in enumerate(steps):
            body = {"seq": seq, **step}
            path = f"/sessions/{sid}/steps"
            chance = rng.random()
            if chance < 0.02:  # sent twice at once: a client that timed out and sent it again
                async with Connection(other) as again:  # made here: uvicorn closes a connection idle for 5 s
                    answers = list(await asyncio.gather(http.post(path, body), again.post(path, body)))
            else:
                answers = [await http.post(path, body)]
            if chance > 0.9:  # sent again after its answer: the answer was lost on the way
                answers.append(await http.post(path, body))
            retries += len(answers) - 1
            assert {status for status, _ in answers} == {200}, answers
            assert len({content for _, content in answers}) == 1, f"seq {seq}: a retry answered otherwise"
            assert json.loads(answers[0][1])["seq"] == seq
    return sid, retries


async def drive_all(urls: list[str], worlds: list[list[dict[str, Any]]]) -> tuple[list[tuple[str, int]], float]:
    rng = random.Random(SEED)
    started = time.perf_counter()
    driven = await asyncio.gather(*(
        drive(urls[i % len(urls)], urls[(i + 1) % len(urls)], steps, random.Random(rng.random()))
        for i, steps in enumerate(worlds)
    ))
    return driven, time.perf_counter() - started


@pytest.mark.parametrize("deployment", ["1 on SQLite", "1 on PostgreSQL", "2 on PostgreSQL"])
def test_fifty_sessions_in_parallel_lose_and_double_nothing(
    service: ServiceFactory, figure: Callable[[str, object, str], None], request: pytest.FixtureRequest, deployment: str
) -> None:
    worlds = [steps_of(make_data(N=STEPS + 1, num_landmarks=8, seed=SEED + i).data) for i in range(SESSIONS)]
    replicas, backend = deployment.split(" on ")
    db = request.getfixturevalue("postgres_url") if backend == "PostgreSQL" else None
    services = [service(db_path=db) for _ in range(int(replicas))]
    driven, seconds = asyncio.run(drive_all([svc.url for svc in services], worlds))
    with httpx.Client(base_url=services[-1].url, timeout=30.0) as http:
        for (sid, _), steps in zip(driven, worlds, strict=True):
            assert http.get(f"/sessions/{sid}").json()["counts"]["steps"] == STEPS
            assert http.get(f"/sessions/{sid}/estimate").json() == Reference(steps).estimate()
    retries = sum(r for _, r in driven)
    steps_per_s = SESSIONS * STEPS / seconds
    figure(
        f"load_steps_per_s ({deployment})", round(steps_per_s, 1),
        f"load, {deployment}: {SESSIONS} sessions x {STEPS} steps in parallel, {retries} retries, {seconds:.1f} s, "
        f"{steps_per_s:.0f} steps/s ({(SESSIONS * STEPS + retries) / seconds:.0f} requests/s) on loopback",
    )
