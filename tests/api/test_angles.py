"""A range of 0 is refused, naming the field, and angles of any size are wrapped: the same on every path
(POST /steps, the stream, POST /data, the engine itself)."""

from __future__ import annotations

import json
import math
from typing import Any

import httpx
import numpy as np
import pytest
from websockets.sync.client import connect

from slam_service.engine import create
from slam_service.errors import InvalidInput
from slam_service.testing import SlamService
from tests.conftest import ServiceFactory

SE2 = {"model": "se2"}
GOOD = {"measurements": [[1, 4.0, 0.3]], "motion": [1.0, 0.0, 0.1]}
AT_THE_SENSOR = {"measurements": [[1, 0.0, 0.3]], "motion": [1.0, 0.0, 0.1]}
SAYS = "measurements[0][1] (range) must be positive"
BIG = [  # a bearing of 10 rad, a dθ of 1000, a loop closure's dθ of -50
    {"measurements": [[1, 4.0, 10.0]], "motion": [1.0, 0.0, 1000.0]},
    {"measurements": [[1, 3.5, 10.2]], "motion": [1.0, 0.0, 0.2]},
    {"measurements": [], "loop_closures": [[0, 1.5, 0.5, -50.0]], "motion": [1.0, 0.0, 0.1]},
]


def _wrap(angle: float) -> float:
    """(-π, π], apart from the engine's math.remainder."""
    return math.atan2(math.sin(angle), math.cos(angle))


WRAPPED = [
    {"measurements": [[1, 4.0, _wrap(10.0)]], "motion": [1.0, 0.0, _wrap(1000.0)]},
    {"measurements": [[1, 3.5, _wrap(10.2)]], "motion": [1.0, 0.0, 0.2]},
    {"measurements": [], "loop_closures": [[0, 1.5, 0.5, _wrap(-50.0)]], "motion": [1.0, 0.0, 0.1]},
]


@pytest.fixture(scope="module")
def svc(module_service: ServiceFactory) -> SlamService:
    return module_service()


def _session(svc: SlamService) -> str:
    return httpx.post(f"{svc.url}/sessions", json=SE2).json()["id"]


def _stream(svc: SlamService, sid: str, steps: list[dict[str, Any]]) -> list[dict[str, Any]]:
    with connect(f"{svc.url.replace('http://', 'ws://')}/sessions/{sid}/stream") as ws:
        for seq, step in enumerate(steps):
            ws.send(json.dumps({"seq": seq, **step}))
        return [json.loads(ws.recv(timeout=60)) for _ in steps]


def test_a_range_of_zero_is_refused_naming_the_field_on_every_path_and_changes_nothing(svc: SlamService) -> None:
    sid = _session(svc)
    posted = httpx.post(f"{svc.url}/sessions/{sid}/steps", json={"seq": 0, **AT_THE_SENSOR})
    assert posted.status_code == 422 and SAYS in posted.json()["detail"]
    (streamed,) = _stream(svc, sid, [AT_THE_SENSOR])
    assert streamed["status"] == 422 and SAYS in streamed["detail"]
    data = httpx.post(f"{svc.url}/sessions/{sid}/data", json=[GOOD, AT_THE_SENSOR])
    assert data.status_code == 422 and f"data[1].{SAYS}" in data.json()["detail"]
    assert httpx.get(f"{svc.url}/sessions/{sid}").json()["counts"]["steps"] == 0
    engine = create(SE2)
    with pytest.raises(InvalidInput, match=SAYS.replace("[", r"\[").replace("(", r"\(").replace(")", r"\)")):
        engine.step(AT_THE_SENSOR)
    assert engine.steps == 0


def test_angles_of_any_size_are_wrapped_alike_on_every_path(svc: SlamService) -> None:
    engine = create(SE2)
    for step in WRAPPED:
        engine.step(step)
    reference = engine.poses()  # the wrapped steps, sent to the engine itself
    estimates = []
    for send in ("steps", "stream", "data", "engine"):
        if send == "engine":
            big = create(SE2)
            for step in BIG:
                big.step(step)
            estimates.append(big.poses())
            continue
        sid = _session(svc)
        if send == "steps":
            for seq, step in enumerate(BIG):
                assert httpx.post(f"{svc.url}/sessions/{sid}/steps", json={"seq": seq, **step}).status_code == 200
        elif send == "stream":
            assert all("status" not in a for a in _stream(svc, sid, BIG))
        else:
            assert httpx.post(f"{svc.url}/sessions/{sid}/data", json=BIG).status_code == 200
        estimates.append(np.array(httpx.get(f"{svc.url}/sessions/{sid}/estimate").json()["poses"]))
    for poses in estimates:
        assert np.allclose(poses, reference, atol=1e-9)
        assert np.all(np.abs(poses[:, 2]) <= math.pi)
