"""Outlier decisions through a real server process: the estimate's ``outliers``, each step's ``rejected``, the
stream, the follow push and the Python client.

The reference is the world the test builds: exact odometry, loop closures and sightings of a robot driving
laps of a circle, plus one loop closure and one sighting made wrong by metres at σ of centimetres. Every other
factor fits the truth exactly, so the outliers are the two made wrong, and nothing else.
"""

from __future__ import annotations

import json
import math
from typing import Any

import httpx
import pytest
from websockets.sync.client import connect

from slam_service.client import Client, Outliers
from tests.conftest import ServiceFactory

PER_LAP = 40
TURN = 2 * math.pi / PER_LAP
STEPS = 90
LANDMARKS = {"a": (3.0, 4.0), "b": (-2.0, 6.0), "c": (1.0, 9.0)}
FALSE_CLOSURE = (10, 45)  # p_45 sits where p_5 does, about 4 m from p_10; it is sent as "p_10 itself"
WRONG_SIGHTING = (70, "a")  # 3 m too far
TLS = {"model": "se2", "robust": {"kernel": "tls"}, "motion_noise": [0.05, 0.05, 0.01],
       "measurement_noise": [0.05, 0.01], "loop_closure_noise": [0.05, 0.05, 0.01]}


def truth() -> list[tuple[float, float, float]]:
    """p_{k+1} = p_k ∘ (1, 0, TURN): laps of a circle, written out."""
    poses = [(0.0, 0.0, 0.0)]
    for _ in range(STEPS):
        x, y, t = poses[-1]
        poses.append((x + math.cos(t), y + math.sin(t), t + TURN))
    return poses


def relative(a: tuple[float, float, float], b: tuple[float, float, float]) -> list[float]:
    """a⁻¹ ∘ b."""
    c, s = math.cos(a[2]), math.sin(a[2])
    dx, dy = b[0] - a[0], b[1] - a[1]
    return [c * dx + s * dy, -s * dx + c * dy, math.atan2(math.sin(b[2] - a[2]), math.cos(b[2] - a[2]))]


def steps() -> list[dict[str, Any]]:
    poses = truth()
    out = []
    for k in range(STEPS):
        x, y, t = poses[k]
        sightings = []
        for name, (lx, ly) in LANDMARKS.items():
            r = math.hypot(lx - x, ly - y) + (3.0 if (k, name) == WRONG_SIGHTING else 0.0)
            b = math.atan2(ly - y, lx - x) - t
            sightings.append([name, r, math.atan2(math.sin(b), math.cos(b))])
        closures = [[k - PER_LAP, *relative(poses[k - PER_LAP], poses[k])]] if k >= PER_LAP and k % 5 == 0 else []
        if k == FALSE_CLOSURE[1]:
            closures.append([FALSE_CLOSURE[0], 0.0, 0.0, 0.0])
        out.append({"measurements": sightings, "loop_closures": closures, "motion": [1.0, 0.0, TURN]})
    return out


def rejected_at(k: int) -> dict[str, list[Any]]:
    """What step k's answer must say: the wrong factor it brought, if any."""
    return {"loop_closures": [list(FALSE_CLOSURE)] if k == FALSE_CLOSURE[1] else [],
            "measurements": [list(WRONG_SIGHTING)] if k == WRONG_SIGHTING[0] else []}


def test_the_world_is_what_the_test_says() -> None:
    poses = truth()
    j, k = FALSE_CLOSURE
    assert math.dist(poses[j][:2], poses[k][:2]) > 3.0  # 60 σ away from what it claims
    assert math.dist(poses[k][:2], poses[k - PER_LAP][:2]) < 1e-9  # a lap later, the same place


def test_a_tls_session_answers_its_outliers_on_each_step_the_stream_the_push_and_the_estimate(
    service: ServiceFactory
) -> None:
    svc = service()
    sent = steps()
    sid = httpx.post(f"{svc.url}/sessions", json=TLS).json()["id"]
    ws_url = svc.url.replace("http://", "ws://")
    with connect(f"{ws_url}/sessions/{sid}/follow") as follow:
        assert json.loads(follow.recv(timeout=10)) == {"steps": 0}
        answers = [httpx.post(f"{svc.url}/sessions/{sid}/steps", params={"landmarks": "none"},
                              json={"seq": k, **s}, timeout=60).json() for k, s in enumerate(sent)]
        pushed = [json.loads(follow.recv(timeout=60)) for _ in sent]
    assert [a["rejected"] for a in answers] == [rejected_at(k) for k in range(STEPS)]
    assert [p["rejected"] for p in pushed] == [rejected_at(k) for k in range(STEPS)]

    estimate = httpx.get(f"{svc.url}/sessions/{sid}/estimate").json()
    assert estimate["outliers"] == {"loop_closures": [list(FALSE_CLOSURE)], "measurements": [list(WRONG_SIGHTING)]}
    for got, want in zip(estimate["poses"], truth(), strict=True):  # the wrong ones pull nothing
        assert math.dist(got[:2], want[:2]) < 1e-6

    for k in (FALSE_CLOSURE[1], STEPS - 1):  # a retry, of an older step (replayed) and of the last one
        again = httpx.post(f"{svc.url}/sessions/{sid}/steps", params={"landmarks": "none"},
                           json={"seq": k, **sent[k]}, timeout=60)
        assert again.json() == answers[k]

    streamed = httpx.post(f"{svc.url}/sessions", json=TLS).json()["id"]
    with connect(f"{ws_url}/sessions/{streamed}/stream?landmarks=none") as ws:
        for k, s in enumerate(sent):
            ws.send(json.dumps({"seq": k, **s}))
        assert [json.loads(ws.recv(timeout=60)) for _ in sent] == answers  # what POST answers, step by step

    data = httpx.post(f"{svc.url}/sessions", json=TLS).json()["id"]
    appended = httpx.post(f"{svc.url}/sessions/{data}/data", params={"landmarks": "none"}, json=sent, timeout=120)
    assert appended.json()["outliers"] == estimate["outliers"]  # /data answers as /estimate does

    with Client(svc.url) as client:
        typed = client.estimate(sid)
        assert typed.outliers == Outliers(loop_closures=[FALSE_CLOSURE], measurements=[WRONG_SIGHTING])
        again_sid = client.create_session(TLS)["id"]
        heard: list[Any] = []
        client.stream_steps(again_sid, sent, answered=heard.append)
        assert [a["rejected"] for a in heard] == [rejected_at(k) for k in range(STEPS)]
        assert client.post_step(again_sid, 45, sent[45], landmarks="none") == answers[45]


@pytest.mark.parametrize("settings", [{"model": "se2"}, {"model": "se2", "robust": {"kernel": "cauchy", "scale": 1}},
                                      {}], ids=["se2", "se2-cauchy", "point"])
def test_sessions_that_decide_no_outliers_answer_neither_field(
    module_service: ServiceFactory, settings: dict[str, Any]
) -> None:
    svc = module_service()
    sid = httpx.post(f"{svc.url}/sessions", json=settings).json()["id"]
    step = steps()[0] if settings else {"measurements": [[1, 2.0, 3.0]], "motion": [1.0, 0.0]}
    answer = httpx.post(f"{svc.url}/sessions/{sid}/steps", json={"seq": 0, **step}).json()
    assert "rejected" not in answer and "seq" in answer
    assert "outliers" not in httpx.get(f"{svc.url}/sessions/{sid}/estimate").json()
    with Client(svc.url) as client:
        assert client.estimate(sid).outliers is None


def test_bad_tls_settings_are_refused_naming_the_field(module_service: ServiceFactory) -> None:
    svc = module_service()
    for robust, field in [({"kernel": "tls", "probability": 1.5}, "robust.probability"),
                          ({"kernel": "tls", "scale": 1.0}, "robust"),
                          ({"kernel": "tlss"}, "robust.kernel")]:
        refused = httpx.post(f"{svc.url}/sessions", json={"model": "se2", "robust": robust})
        assert refused.status_code == 422 and field in refused.json()["detail"], refused.text
    made = httpx.post(f"{svc.url}/sessions", json={"model": "se2", "robust": {"kernel": "tls", "probability": 0.999}})
    assert made.status_code == 201 and made.json()["robust"] == {"kernel": "tls", "probability": 0.999}
