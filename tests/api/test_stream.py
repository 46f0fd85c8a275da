"""The WebSocket stream through a real server process: pipelined steps, answers as POST's, errors as messages."""

from __future__ import annotations

import json
import time
from typing import Any, cast

import httpx
import pytest
from websockets.exceptions import ConnectionClosed
from websockets.frames import Close
from websockets.sync.client import connect
from websockets.typing import Subprotocol

from clients.robot import make_data
from slam_service.testing import SlamService
from tests.conftest import ServiceFactory
from tests.helpers import Reference, steps_of

SETTINGS = {"world_size": 100.0, "motion_noise": 2.0, "measurement_noise": 2.0}
KEY = "s3cret"


def ws_url(svc: SlamService, sid: str, query: str = "") -> str:
    return f"{svc.url.replace('http://', 'ws://')}/sessions/{sid}/stream{query}"


def new_session(svc: SlamService, headers: dict[str, str] | None = None) -> str:
    return httpx.post(f"{svc.url}/sessions", json=SETTINGS, headers=headers).json()["id"]


def pipelined(url: str, bodies: list[dict[str, Any]], **options: Any) -> list[str]:
    """Send every body at once, then read as many answers (as text, to compare bytes)."""
    with connect(url, **options) as ws:
        for body in bodies:
            ws.send(json.dumps(body))
        return [ws.recv(timeout=60) for _ in bodies]


def test_pipelined_steps_are_answered_in_order_byte_for_byte_as_posts(service: ServiceFactory) -> None:
    svc = service()
    steps = steps_of(make_data(N=41, num_landmarks=6, seed=4).data)
    posted, streamed = new_session(svc), new_session(svc)
    expected = [httpx.post(f"{svc.url}/sessions/{posted}/steps?landmarks=sighted", json={"seq": i, **s}).text
                for i, s in enumerate(steps)]
    answers = pipelined(ws_url(svc, streamed, "?landmarks=sighted"), [{"seq": i, **s} for i, s in enumerate(steps)])
    assert answers == expected
    assert httpx.get(f"{svc.url}/sessions/{streamed}/estimate").json() == Reference(steps).estimate()


def test_a_bad_step_or_a_conflict_is_a_message_and_the_stream_goes_on(service: ServiceFactory) -> None:
    svc = service()
    steps = steps_of(make_data(N=6, num_landmarks=4, seed=2).data)
    sid = new_session(svc)
    surrogate = {"seq": 1, **steps[1], "measurements": [["\ud800", 1.0, 2.0]]}  # JSON, which pydantic-core refuses
    bodies = [{"seq": 0, **steps[0]}, {"seq": 1, **steps[1], "motion": [1.0]}, "not json", surrogate,
              {"seq": 1, **steps[1]}, {"seq": 5, **steps[2]}, {"seq": 0, **steps[0]}, {"seq": 2, **steps[2]}]
    with connect(ws_url(svc, sid)) as ws:
        for body in bodies:
            ws.send(body if isinstance(body, str) else json.dumps(body))
        answers = [json.loads(ws.recv(timeout=60)) for _ in bodies]
    assert [a.get("status", 200) for a in answers] == [200, 422, 422, 422, 200, 409, 200, 200]
    assert "motion" in answers[1]["detail"] and answers[1]["code"] == "invalid_input"
    assert "measurements[0][0]" in answers[3]["detail"]  # named, not "not valid JSON"
    assert answers[5]["expected_seq"] == 2 and answers[5]["code"] == "seq_conflict"
    assert answers[6] == answers[0]  # a retry: the first answer again
    assert httpx.get(f"{svc.url}/sessions/{sid}").json()["counts"]["steps"] == 3


def test_keys_at_the_handshake_by_header_or_subprotocol_never_the_url(service: ServiceFactory) -> None:
    svc = service(env={"SLAM_API_KEYS": f"alice:{KEY}"})
    sid = new_session(svc, {"Authorization": f"Bearer {KEY}"})
    step = {"seq": 0, **steps_of(make_data(N=2, num_landmarks=2, seed=1).data)[0]}
    for options in ({}, {"additional_headers": {"Authorization": "Bearer wrong"}}):
        with connect(ws_url(svc, sid), **cast(Any, options)) as ws, pytest.raises(ConnectionClosed) as closed:
            ws.recv(timeout=30)
        assert cast(Close, closed.value.rcvd).code == 4401
    with connect(ws_url(svc, sid), subprotocols=[Subprotocol("slam.v1"), Subprotocol(f"bearer.{KEY}")]) as ws:
        assert ws.subprotocol == "slam.v1"
        ws.send(json.dumps(step))
        assert json.loads(ws.recv(timeout=30))["seq"] == 0
    answer = pipelined(ws_url(svc, sid), [{**step, "seq": 1}], additional_headers={"Authorization": f"Bearer {KEY}"})
    assert json.loads(answer[0])["seq"] == 1


def test_a_session_unknown_or_deleted_mid_stream_closes_with_4404(service: ServiceFactory) -> None:
    svc = service()
    with connect(ws_url(svc, "f" * 32)) as ws, pytest.raises(ConnectionClosed) as closed:
        ws.recv(timeout=30)
    assert cast(Close, closed.value.rcvd).code == 4404
    sid = new_session(svc)
    steps = steps_of(make_data(N=4, num_landmarks=2, seed=3).data)
    with connect(ws_url(svc, sid)) as ws:
        ws.send(json.dumps({"seq": 0, **steps[0]}))
        assert json.loads(ws.recv(timeout=30))["seq"] == 0
        assert httpx.delete(f"{svc.url}/sessions/{sid}").status_code == 204
        ws.send(json.dumps({"seq": 1, **steps[1]}))
        assert json.loads(ws.recv(timeout=30))["code"] == "not_found"
        with pytest.raises(ConnectionClosed) as closed:
            ws.recv(timeout=30)
    assert cast(Close, closed.value.rcvd).code == 4404


def test_streams_past_the_tenants_limit_are_closed_with_4429(service: ServiceFactory) -> None:
    svc = service(env={"SLAM_MAX_STREAMS": "1"})
    sid = new_session(svc)
    with connect(ws_url(svc, sid)) as first:
        first.send(json.dumps({"seq": 0, **steps_of(make_data(N=2, num_landmarks=2, seed=1).data)[0]}))
        first.recv(timeout=30)  # the first is open and served
        with connect(ws_url(svc, sid)) as second, pytest.raises(ConnectionClosed) as closed:
            second.recv(timeout=30)
    assert cast(Close, closed.value.rcvd).code == 4429 and "SLAM_MAX_STREAMS" in cast(Close, closed.value.rcvd).reason


@pytest.mark.parametrize("sync", ["normal", "full"])
def test_kill_9_mid_stream_then_resume_from_expected_seq_gives_the_uninterrupted_estimate(
    service: ServiceFactory, sync: str
) -> None:
    svc = service(env={"SLAM_SYNC": sync})
    steps = steps_of(make_data(N=121, num_landmarks=8, seed=7).data)
    sid = new_session(svc)
    acknowledged = 0
    with connect(ws_url(svc, sid, "?landmarks=none")) as ws:
        for seq, step in enumerate(steps[:80]):
            ws.send(json.dumps({"seq": seq, **step}))
        for _ in range(40):
            acknowledged = json.loads(ws.recv(timeout=60))["seq"] + 1
        svc.kill()
    svc.start()
    deadline = time.monotonic() + 60
    with connect(ws_url(svc, sid, "?landmarks=none")) as ws:
        ws.send(json.dumps({"seq": len(steps), **steps[0]}))  # ahead: the 409 says where to resume
        resume = json.loads(ws.recv(timeout=60))["expected_seq"]
        assert acknowledged <= resume <= 80  # every acknowledged step is there; some in flight may be too
        for seq in range(resume, len(steps)):
            ws.send(json.dumps({"seq": seq, **steps[seq]}))
        answers = [json.loads(ws.recv(timeout=60)) for _ in range(resume, len(steps))]
    assert time.monotonic() < deadline and [a["seq"] for a in answers] == list(range(resume, len(steps)))
    assert httpx.get(f"{svc.url}/sessions/{sid}/estimate").json() == Reference(steps).estimate()


def test_follow_pushes_what_each_step_changed(service: ServiceFactory) -> None:
    svc = service()
    sid = new_session(svc)
    steps = steps_of(make_data(N=4, num_landmarks=3, seed=5).data)
    with connect(f"{svc.url.replace('http://', 'ws://')}/sessions/{sid}/follow") as follower:
        assert json.loads(follower.recv(timeout=30)) == {"steps": 0}
        for seq, step in enumerate(steps):
            answer = httpx.post(f"{svc.url}/sessions/{sid}/steps?landmarks=sighted", json={"seq": seq, **step}).json()
            update = json.loads(follower.recv(timeout=30))
            assert update["steps"] == seq + 1 and update["pose"] == answer["pose"]
            assert update["landmarks"] == answer["landmarks"] and update["loop_closures"] == []
    with connect(f"{svc.url.replace('http://', 'ws://')}/sessions/{'f' * 32}/follow") as ws, \
            pytest.raises(ConnectionClosed) as closed:
        ws.recv(timeout=30)
    assert cast(Close, closed.value.rcvd).code == 4404


def test_a_binary_frame_gets_a_problem_then_close_1003_after_the_steps_before_it(service: ServiceFactory) -> None:
    svc = service()
    steps = steps_of(make_data(N=4, num_landmarks=3, seed=1).data)
    sid = new_session(svc)
    with connect(ws_url(svc, sid)) as ws:
        ws.send(json.dumps({"seq": 0, **steps[0]}))
        ws.send(b"\x00\x01 not a step")
        ws.send(json.dumps({"seq": 1, **steps[1]}))  # after the binary frame: not read
        first, problem = json.loads(ws.recv(timeout=60)), json.loads(ws.recv(timeout=60))
        with pytest.raises(ConnectionClosed) as closed:
            ws.recv(timeout=60)
    assert first["seq"] == 0
    assert problem["status"] == 415 and problem["code"] == "unsupported_media_type" and "text" in problem["detail"]
    assert closed.value.rcvd is not None and closed.value.rcvd.code == 1003
    assert httpx.get(f"{svc.url}/sessions/{sid}").json()["counts"]["steps"] == 1


def test_ordinary_disconnects_leave_no_traceback_in_the_server_log(service: ServiceFactory) -> None:
    svc = service()
    steps = steps_of(make_data(N=30, num_landmarks=5, seed=3).data)
    sid = new_session(svc)
    follow = ws_url(svc, sid).replace("/stream", "/follow")
    for _ in range(3):  # map pages that close (1001, "going away", as a browser's tab)
        with connect(follow) as page:
            page.recv(timeout=60)
            page.close(1001)
    with connect(ws_url(svc, sid)) as ws:  # a stream client that sends and leaves without reading
        for seq, step in enumerate(steps):
            ws.send(json.dumps({"seq": seq, **step}))
    with connect(ws_url(svc, sid)) as ws:
        ws.close(1001)
    deadline = time.monotonic() + 30
    while httpx.get(f"{svc.url}/sessions/{sid}").json()["counts"]["steps"] == 0:  # answered, or tried to
        assert time.monotonic() < deadline
        time.sleep(0.05)
    time.sleep(1.0)  # what the server would print for the rest
    log = svc.output()
    for fault in ("Traceback", "Task exception was never retrieved", "Exception in ASGI application"):
        assert fault not in log, log


def test_a_client_that_offers_compression_gets_the_messages_uncompressed(service: ServiceFactory) -> None:
    """permessage-deflate is declined (serve says why): the client's offer, websockets' default, finds no extension
    agreed, and the messages read as sent."""
    svc = service()
    sid = new_session(svc)
    steps = steps_of(make_data(N=3, num_landmarks=4, seed=5).data)
    with connect(ws_url(svc, sid), compression="deflate") as ws:
        assert ws.protocol.extensions == []
        ws.send(json.dumps({"seq": 0, **steps[0]}))
        assert json.loads(ws.recv(timeout=60))["seq"] == 0
