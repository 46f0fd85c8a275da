"""What tests share: a session's settings, steps from a world, the reference run, a robot's retry loop."""

from __future__ import annotations

import sqlite3
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any, TypeVar

import httpx

from slam_service.engine import GraphSLAM

T = TypeVar("T")
SETTINGS: dict[str, Any] = {"world_size": 100.0, "motion_noise": 2.0, "measurement_noise": 2.0}
RETRIED = 503  # "come back later": the step was not stored, so the same seq may be sent again


def steps_of(data: list[Any]) -> list[dict[str, Any]]:
    """The notebook's ``[measurements, motion]`` pairs as the bodies ``POST .../steps`` takes."""
    return [{"measurements": measurements, "motion": motion} for measurements, motion in data]


class Reference:
    """An engine fed the same steps here, in the test: what the service must answer, exactly."""

    def __init__(self, steps: list[dict[str, Any]]) -> None:
        self.steps = steps
        self.answers = []  # each step's answer, as POST /steps gives it
        slam = GraphSLAM(**SETTINGS)
        for seq, step in enumerate(steps):
            pose = slam.step(step["measurements"], step["motion"])
            self.answers.append({"seq": seq, "pose": list(pose), "landmarks": _landmarks(slam)})

    def estimate(self, count: int | None = None) -> dict[str, Any]:
        """``GET /estimate`` after the first ``count`` steps (all by default)."""
        slam = GraphSLAM(**SETTINGS)
        for step in self.steps[:count]:
            slam.step(step["measurements"], step["motion"])
        return {"steps": slam.steps, "poses": slam.poses().tolist(), "landmarks": _landmarks(slam)}


def _landmarks(slam: GraphSLAM) -> dict[str, list[float]]:
    return {str(i): list(xy) for i, xy in slam.landmarks().items()}


def new_session(http: httpx.Client, **settings: object) -> str:
    """A session with :data:`SETTINGS` (``settings`` override them); its id."""
    answer = http.post("/sessions", json={**SETTINGS, **settings})
    assert answer.status_code == 201, answer.text
    return answer.json()["id"]


def post_until_acknowledged(
    http: httpx.Client, sid: str, seq: int, step: dict[str, Any], deadline: float,
    on_retry: Callable[[], None] = lambda: None,
) -> dict[str, Any]:
    """What a robot does: send the same seq with the same step until the service answers it.

    No answer or a 503 is tried again (``on_retry`` is called first); anything but
    a 200 after that fails the test: a 409 would mean a step lost or doubled.
    """
    while True:
        try:
            answer = http.post(f"/sessions/{sid}/steps", json={"seq": seq, **step})
            if answer.status_code != RETRIED:
                assert answer.status_code == 200, f"seq {seq}: {answer.status_code} {answer.text}"
                assert answer.json()["seq"] == seq
                return answer.json()
        except httpx.TransportError:
            pass
        assert time.monotonic() < deadline, f"seq {seq} never acknowledged"
        on_retry()
        time.sleep(0.01)


def eventually(check: Callable[[], T], what: str, timeout: float = 10.0) -> T:
    """``check()`` again and again until it returns something true, which it returns.

    For a condition another thread or process brings about: the wait ends when
    it holds, and the test fails (saying ``what`` it waited for) if it never does.
    """
    deadline = time.monotonic() + timeout
    while not (found := check()):
        assert time.monotonic() < deadline, f"{what}: not within {timeout:g} s"
        time.sleep(0.005)
    return found


@contextmanager
def write_locked(db: str | Path) -> Iterator[None]:
    """The database's write lock held by another connection, as a backup or an operator's sqlite3 would."""
    other = sqlite3.connect(db, isolation_level=None)
    try:
        other.execute("BEGIN IMMEDIATE")
        yield
    finally:
        other.close()  # ends the transaction: the lock is free again
