"""The app's thread pool (deps.Pool): calls run in its threads, the event loop free meanwhile."""

from __future__ import annotations

import asyncio
import threading
import time
from typing import Any

import pytest

from slam_service.api.deps import Pool


def test_a_call_answers_or_raises_in_a_thread_of_the_pool_while_the_loop_goes_on() -> None:
    release = threading.Event()
    ticks: list[float] = []

    def waits() -> str:
        assert release.wait(5)
        return threading.current_thread().name

    async def ticking() -> None:
        for _ in range(5):
            ticks.append(time.monotonic())
            await asyncio.sleep(0.01)
        release.set()

    def fails() -> None:
        raise KeyError("from the thread")

    async def main(pool: Pool) -> str:
        name, _ = await asyncio.gather(pool.run(waits), ticking())
        with pytest.raises(KeyError, match="from the thread"):
            await pool.run(fails)
        return name

    pool = Pool(4, name="tested")
    try:
        name = asyncio.run(main(pool))
    finally:
        pool.shutdown()
    assert name.startswith("tested-") and name != threading.current_thread().name
    assert len(ticks) == 5  # the loop ticked while the call waited


def test_no_more_threads_than_asked_run_at_once_and_every_call_is_answered() -> None:
    running, most = 0, 0
    lock = threading.Lock()

    def busy(i: int) -> int:
        nonlocal running, most
        with lock:
            running += 1
            most = max(most, running)
        time.sleep(0.02)
        with lock:
            running -= 1
        return i * i

    async def main(pool: Pool) -> list[int]:
        return list(await asyncio.gather(*(pool.run(busy, i) for i in range(12))))

    pool = Pool(3, name="counted")
    try:
        assert asyncio.run(main(pool)) == [i * i for i in range(12)]
        assert asyncio.run(main(pool)) == [i * i for i in range(12)]  # a second loop, the same threads
    finally:
        pool.shutdown()
    assert most == 3
    assert len([t for t in threading.enumerate() if t.name.startswith("counted-")]) == 0  # all ended


def test_a_call_given_up_by_its_caller_still_runs_to_its_end_and_nothing_is_reported() -> None:
    started, finish, ended = threading.Event(), threading.Event(), threading.Event()
    reported: list[dict[str, Any]] = []

    def slow() -> None:
        started.set()
        assert finish.wait(5)
        ended.set()

    async def main(pool: Pool) -> None:
        asyncio.get_running_loop().set_exception_handler(lambda loop, context: reported.append(context))
        waiting = asyncio.ensure_future(pool.run(slow))
        await asyncio.to_thread(started.wait, 5)
        waiting.cancel()
        finish.set()
        await asyncio.to_thread(ended.wait, 5)
        await asyncio.sleep(0.05)  # the answer's callback has run on the loop by now

    pool = Pool(2)
    try:
        asyncio.run(main(pool))
    finally:
        pool.shutdown()
    assert ended.is_set() and reported == []


def test_shutdown_lets_the_calls_under_way_end_and_takes_no_more() -> None:
    done: list[int] = []

    def step(i: int) -> None:
        time.sleep(0.01)
        done.append(i)

    async def start(pool: Pool) -> None:
        calls = [asyncio.ensure_future(pool.run(step, i)) for i in range(6)]
        await asyncio.sleep(0)  # every call is queued
        await asyncio.to_thread(pool.shutdown)
        await asyncio.gather(*calls)
        with pytest.raises(RuntimeError, match="shut down"):
            await pool.run(step, 99)

    asyncio.run(start(Pool(2)))
    assert sorted(done) == list(range(6))


def test_calls_one_after_another_are_all_run_by_one_thread() -> None:
    """A thread is idle again by the time its caller has the answer: the next call starts no thread (which
    the loop would wait for)."""

    async def main(pool: Pool) -> set[str]:
        return {await pool.run(lambda: threading.current_thread().name) for _ in range(200)}

    pool = Pool(40, name="sequential")
    try:
        assert asyncio.run(main(pool)) == {"sequential-0"}
    finally:
        pool.shutdown()
