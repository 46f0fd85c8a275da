"""Nothing on the event loop waits for a lock or the disk: a slow commit holds up only its own request."""

from __future__ import annotations

import asyncio
import threading
from pathlib import Path
from typing import Any

import httpx

from slam_service.api import create_app
from slam_service.config import Config
from slam_service.store import SQLiteStore

STEP = {"measurements": [[1, 19.46, 23.84]], "motion": [-12.26, -15.80]}
PATIENCE = 10.0  # seconds: what "not delayed" allows on a loaded machine; the slow commit waits far longer


class SlowStore(SQLiteStore):
    """A real SQLite store whose writes for one session (or its creation) wait until released."""

    def __init__(self, path: Path) -> None:
        super().__init__(path)
        self.slow: str | None = None  # a session id, or "create"
        self.entered = threading.Event()
        self.release = threading.Event()

    def _hold(self, what: str) -> None:
        if self.slow == what:
            self.entered.set()
            assert self.release.wait(60), "the test never released the write"

    def append_steps(self, session_id: str, first_seq: int, steps: Any, idempotency_key: str | None = None) -> Any:
        self._hold(session_id)
        return super().append_steps(session_id, first_seq, steps, idempotency_key)

    def create_session(self, record: Any, idempotency_key: str | None = None) -> Any:
        self._hold("create")
        return super().create_session(record, idempotency_key)


async def _while_held(store: SlowStore, slow_request: Any, others: Any) -> list[httpx.Response]:
    """Start ``slow_request``; once its write is held, ``others`` must all be answered; then release it."""
    held = asyncio.create_task(slow_request)
    assert await asyncio.to_thread(store.entered.wait, PATIENCE)
    try:
        answers = await asyncio.wait_for(asyncio.gather(*others), PATIENCE)
        assert not held.done()  # the slow one was still waiting all along
    finally:
        store.release.set()
    return [await held, *answers]


def run(tmp_path: Path, scenario: Any) -> None:
    store = SlowStore(tmp_path / "slam.db")

    async def main() -> None:
        app = create_app(Config(db=str(tmp_path / "slam.db"), access_log=False), store=store)
        client = httpx.AsyncClient(transport=httpx.ASGITransport(app=app), base_url="http://t")
        async with app.router.lifespan_context(app), client:
            await scenario(client, store)

    asyncio.run(main())


def test_a_slow_commit_delays_neither_healthz_nor_another_session(tmp_path: Path) -> None:
    async def scenario(client: httpx.AsyncClient, store: SlowStore) -> None:
        slow, other = [(await client.post("/sessions", json={})).json()["id"] for _ in range(2)]
        store.slow = slow
        answers = await _while_held(store, client.post(f"/sessions/{slow}/steps", json={"seq": 0, **STEP}), [
            client.get("/healthz"),
            client.post(f"/sessions/{other}/steps", json={"seq": 0, **STEP}),
            client.get(f"/sessions/{other}/estimate"),
        ])
        assert [a.status_code for a in answers] == [200] * 4
        assert answers[0].json()["seq"] == 0 and answers[2].json()["seq"] == 0

    run(tmp_path, scenario)


def test_a_slow_create_delays_no_step(tmp_path: Path) -> None:
    async def scenario(client: httpx.AsyncClient, store: SlowStore) -> None:
        sid = (await client.post("/sessions", json={})).json()["id"]
        store.slow = "create"
        answers = await _while_held(store, client.post("/sessions", json={}), [
            client.post(f"/sessions/{sid}/steps", json={"seq": 0, **STEP}),
            client.get("/sessions"),
        ])
        assert [a.status_code for a in answers] == [201, 200, 200]

    run(tmp_path, scenario)
