"""The HTTP client: its errors and retries against the real service, its header offline."""

from __future__ import annotations

import httpx
import pytest

from clients.service import (
    NotFound,
    Rejected,
    SeqConflict,
    ServiceClient,
    Unauthorized,
    Unreachable,
)

SETTINGS = {"world_size": 100.0, "motion_noise": 2.0, "measurement_noise": 2.0}
STEP = {"measurements": [[1, 19.46, 23.84]], "motion": [-12.26, -15.80]}


def test_steps_retried_with_the_same_seq_are_applied_once(service):
    with ServiceClient(service().url) as client:
        sid = client.create_session(**SETTINGS)["id"]
        first = client.post_step(sid, 0, STEP)
        assert client.post_step(sid, 0, STEP) == first
        assert client.session(sid)["counts"]["steps"] == 1


def test_errors_have_their_own_types(service):
    with ServiceClient(service().url) as client:
        sid = client.create_session(**SETTINGS)["id"]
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


def test_unreachable_after_the_retry_budget():
    with ServiceClient("http://127.0.0.1:9", retry_for=0.2) as client:  # port 9: nothing listens
        with pytest.raises(Unreachable, match=r"no answer within 0\.2 s"):
            client.health()
        assert client.retries > 0


def test_api_key_is_sent_as_a_bearer_token_and_refusal_is_typed():
    seen = []

    def handler(request: httpx.Request) -> httpx.Response:
        seen.append(request.headers.get("authorization"))
        return httpx.Response(401, json={"detail": "bad key"})

    transport = httpx.MockTransport(handler)
    with ServiceClient("http://127.0.0.1:8000", api_key="k-123", transport=transport) as client, \
            pytest.raises(Unauthorized, match="bad key"):
        client.health()
    assert seen == ["Bearer k-123"]


def test_unavailable_answers_are_retried_until_one_succeeds():
    answers = iter([httpx.Response(503, text="starting"), httpx.Response(502),
                    httpx.Response(200, json={"status": "ok"})])
    with ServiceClient("http://127.0.0.1:8000", transport=httpx.MockTransport(lambda r: next(answers))) as client:
        assert client.health() == {"status": "ok"}
        assert client.retries == 2
