"""The client library (slam_service.client): its errors and retries against the real service, its header offline."""

from __future__ import annotations

import asyncio
from pathlib import Path
from typing import Any

import httpx
import pytest

from slam_service.client import (
    AsyncClient,
    Call,
    Client,
    Estimate,
    IdempotencyConflict,
    LimitExceeded,
    NotFound,
    QuotaExceeded,
    Rejected,
    SeqConflict,
    ServiceError,
    Session,
    Unauthorized,
    Unreachable,
)
from tests.conftest import ServiceFactory

SETTINGS = {"world_size": 100.0, "motion_noise": 2.0, "measurement_noise": 2.0}
STEP = {"measurements": [[1, 19.46, 23.84]], "motion": [-12.26, -15.80]}


def test_steps_retried_with_the_same_seq_are_applied_once(service: ServiceFactory) -> None:
    with Client(service().url) as client:
        sid = client.create_session(SETTINGS)["id"]
        first = client.post_step(sid, 0, STEP)
        assert client.post_step(sid, 0, STEP) == first
        assert client.session(sid)["counts"]["steps"] == 1


def test_errors_have_their_own_types(service: ServiceFactory) -> None:
    with Client(service().url) as client:
        sid = client.create_session(SETTINGS)["id"]
        client.post_step(sid, 0, STEP)
        with pytest.raises(SeqConflict) as conflict:
            client.post_step(sid, 0, {**STEP, "motion": [1.0, 1.0]})
        assert conflict.value.expected_seq == 1
        with pytest.raises(SeqConflict) as gap:
            client.post_step(sid, 5, STEP)
        assert gap.value.expected_seq == 1
        with pytest.raises(Rejected, match="motion"):
            client.post_step(sid, 1, {**STEP, "motion": [1.0]})
        with pytest.raises(NotFound):
            client.estimate("no-such-session")


def test_unreachable_after_the_retry_budget() -> None:
    with Client("http://127.0.0.1:9", retry_for=0.2) as client:  # port 9: nothing listens
        with pytest.raises(Unreachable, match=r"no answer within 0\.2 s"):
            client.health()
        assert client.retries > 0


def test_api_key_is_sent_as_a_bearer_token_and_refusal_is_typed() -> None:
    seen = []

    def handler(request: httpx.Request) -> httpx.Response:
        seen.append(request.headers.get("authorization"))
        return httpx.Response(401, json={"detail": "bad key"})

    transport = httpx.MockTransport(handler)
    with Client("http://127.0.0.1:8000", api_key="k-123", transport=transport) as client, \
            pytest.raises(Unauthorized, match="bad key"):
        client.health()
    assert seen == ["Bearer k-123"]


def test_unavailable_answers_are_retried_until_one_succeeds() -> None:
    answers = iter([httpx.Response(503, text="starting"), httpx.Response(502),
                    httpx.Response(200, json={"status": "ok"})])
    with Client("http://127.0.0.1:8000", transport=httpx.MockTransport(lambda r: next(answers))) as client:
        assert client.health() == {"status": "ok"}
        assert client.retries == 2


def test_each_problem_code_raises_its_own_type_with_what_the_caller_needs() -> None:
    problems: dict[str, tuple[int, dict[str, Any], type[ServiceError]]] = {
        "/a": (429, {"detail": "poses", "code": "quota_exceeded", "limit": "SLAM_MAX_POSES"}, QuotaExceeded),
        "/b": (413, {"detail": "big", "code": "limit_exceeded", "limit": "SLAM_MAX_BODY_BYTES"}, LimitExceeded),
        "/c": (409, {"detail": "key", "code": "idempotency_conflict"}, IdempotencyConflict),
        "/d": (409, {"detail": "seq", "code": "seq_conflict", "seq": 4, "expected_seq": 2}, SeqConflict),
        "/e": (415, {"detail": "json", "code": "unsupported_media_type"}, Rejected),
    }

    def handler(request: httpx.Request) -> httpx.Response:
        status, body, _ = problems[request.url.path]
        return httpx.Response(status, json=body)

    with Client("http://127.0.0.1:8000", transport=httpx.MockTransport(handler)) as client:
        for path, (status, body, kind) in problems.items():
            with pytest.raises(ServiceError) as raised:
                client.send(Call("GET", path, lambda r: r))
            assert type(raised.value) is kind and raised.value.status == status
            assert raised.value.code == body["code"] and raised.value.problem == body
            if isinstance(raised.value, SeqConflict):
                assert raised.value.expected_seq == 2
            if isinstance(raised.value, LimitExceeded):
                assert raised.value.limit == body["limit"]
    assert issubclass(QuotaExceeded, LimitExceeded)


def test_the_async_client_drives_a_session_as_the_sync_one(service: ServiceFactory) -> None:
    url = service().url
    steps = [{"measurements": [[1, 19.46 - i, 23.84]], "motion": [-1.0, -1.5]} for i in range(40)]

    async def drive() -> tuple[Session, Estimate, str, list[int]]:
        async with AsyncClient(url) as client:
            sid = (await client.create_session(SETTINGS, name="async"))["id"]
            first = await client.post_step(sid, 0, steps[0])
            assert await client.post_step(sid, 0, steps[0]) == first  # a retry: applied once
            with pytest.raises(SeqConflict) as conflict:
                await client.post_step(sid, 5, steps[0])
            assert conflict.value.expected_seq == 1
            advanced: list[int] = []
            await client.stream_steps(sid, steps, advanced=lambda: advanced.append(1))  # resumes at seq 1
            detail = await client.session(sid)
            return detail, await client.estimate(sid), await client.export(sid, "csv"), advanced

    detail, estimate, text, advanced = asyncio.run(drive())
    assert detail["counts"]["steps"] == 40 and detail["name"] == "async" and len(advanced) == 39
    with Client(url) as client:  # the same session as the sync client reads it
        assert client.estimate(detail["id"]) == estimate
        assert client.export(detail["id"], "csv") == text
        with pytest.raises(NotFound):
            asyncio.run(AsyncClient(url).export("no-such-session", "tum"))


def test_a_stream_refused_for_its_key_raises_unauthorized(service: ServiceFactory) -> None:
    svc = service(env={"SLAM_API_KEYS": "me:right"})
    with Client(svc.url, api_key="right") as client:
        sid = client.create_session(SETTINGS)["id"]
    with Client(svc.url, api_key="wrong", retry_for=1.0) as client, pytest.raises(Unauthorized):
        client.stream_steps(sid, [STEP])


def test_the_example_of_docs_client_md_runs_against_a_real_service(
    service: ServiceFactory, capsys: pytest.CaptureFixture[str]
) -> None:
    text = (Path(__file__).resolve().parents[2] / "docs" / "client.md").read_text()
    example = text.split("```python\n", 1)[1].split("```", 1)[0]
    url = service().url
    exec(compile(example.replace("http://127.0.0.1:8000", url), "docs/client.md", "exec"), {})
    printed = capsys.readouterr().out
    assert printed.startswith("7 poses; 6.0 ")  # 6 steps: 3 posted, 3 streamed; the TUM line of pose 6
    with Client(url) as client:
        (session,) = client.sessions()
        assert session["name"] == "my robot" and client.session(session["id"])["counts"]["steps"] == 6


def test_the_blocking_stream_works_where_an_event_loop_already_runs(service: ServiceFactory) -> None:
    """As in a notebook, whose cells run inside an event loop."""
    url = service().url
    steps = [{"measurements": [[1, 19.46, 23.84]], "motion": [-1.0, -1.5]}] * 5

    async def cell() -> int:
        with Client(url) as client:
            sid = client.create_session(SETTINGS)["id"]
            client.stream_steps(sid, steps)
            return client.session(sid)["counts"]["steps"]

    assert asyncio.run(cell()) == 5


def test_a_create_retried_after_a_lost_answer_carries_one_idempotency_key_and_makes_one_session(
    service: ServiceFactory
) -> None:
    seen: list[str | None] = []
    answers = iter([httpx.Response(503, text="restarting"), httpx.Response(502)])

    def handler(request: httpx.Request) -> httpx.Response:
        seen.append(request.headers.get("idempotency-key"))
        return next(answers, httpx.Response(201, json={"id": "s-1"}))

    with Client("http://127.0.0.1:8000", transport=httpx.MockTransport(handler)) as client:
        assert client.create_session(SETTINGS)["id"] == "s-1"
        client.create_session(SETTINGS)
    assert len(seen) == 4 and seen[0] and seen[0] == seen[1] == seen[2] != seen[3]  # a new key per session
    url = service().url  # and the service makes one session of a request sent twice with its key
    with Client(url) as client:
        first = client.create_session(SETTINGS, idempotency_key="k-1")
        assert client.create_session(SETTINGS, idempotency_key="k-1")["id"] == first["id"]
        assert len(client.sessions()) == 1


def test_the_async_client_retries_unavailable_answers_too() -> None:
    answers = iter([httpx.Response(503, text="starting"), httpx.Response(200, json={"status": "ok", "version": "x"})])

    async def ask() -> tuple[dict[str, Any], int]:
        async with AsyncClient("http://127.0.0.1:8000", transport=httpx.MockTransport(lambda r: next(answers))) as c:
            return dict(await c.health()), c.retries

    assert asyncio.run(ask()) == ({"status": "ok", "version": "x"}, 1)
