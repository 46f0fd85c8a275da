"""API keys: tenants, rotation, 401s, open mode; the app in process, a real process for what it prints."""

from __future__ import annotations

import hmac
import io
import os
import subprocess
from pathlib import Path
from typing import Any

import httpx
import pytest
from httpx import Client

from clients.drive import run
from slam_service.access import Keys
from slam_service.cli import refusal
from slam_service.config import Config, ConfigError
from slam_service.errors import Unauthorized
from slam_service.testing import InProcess, SlamService, slam_service_command
from tests.conftest import AppFactory, ServiceFactory

ALICE, ALICE_NEW, BOB = "alice-secret-1", "alice-secret-2", "bob-secret"
KEYS = f"alice:{ALICE}, alice:{ALICE_NEW}, bob:{BOB}"
STEP = {"measurements": [[1, 19.46, 23.84]], "motion": [-12.26, -15.80]}


def auth(secret: str) -> dict[str, str]:
    return {"Authorization": f"Bearer {secret}"}


@pytest.fixture(scope="module")
def keyed(module_app: AppFactory) -> InProcess:
    """The app in process with the keys; each test makes sessions of its own."""
    return module_app(env={"SLAM_API_KEYS": KEYS})


@pytest.fixture(scope="module")
def keyed_process(module_service: ServiceFactory) -> SlamService:
    """A real process with the keys: for what it prints, and for slam-drive, which needs a URL."""
    return module_service(env={"SLAM_API_KEYS": KEYS})


@pytest.fixture
def alice(keyed: InProcess) -> httpx.Client:
    return keyed.client(headers=auth(ALICE), timeout=30.0)


@pytest.fixture
def bob(keyed: InProcess) -> httpx.Client:
    return keyed.client(headers=auth(BOB), timeout=30.0)


def new_session(client: httpx.Client) -> str:
    created = client.post("/sessions", json={"name": "mine"})
    assert created.status_code == 201, created.text
    return created.json()["id"]


@pytest.mark.parametrize("headers", [
    {}, auth("wrong"), auth(ALICE + "x"), auth(ALICE[:-1]), {"Authorization": ALICE},
    {"Authorization": f"Basic {ALICE}"}, {"Authorization": "Bearer"},
])
def test_no_key_or_a_wrong_one_is_401_on_every_data_route(
    keyed: InProcess, alice: Client, headers: dict[str, str]
) -> None:
    sid = new_session(alice)
    requests = [("GET", "/sessions"), ("POST", "/sessions"), ("GET", f"/sessions/{sid}"),
                ("DELETE", f"/sessions/{sid}"), ("POST", f"/sessions/{sid}/steps"),
                ("POST", f"/sessions/{sid}/data"), ("GET", f"/sessions/{sid}/estimate"),
                ("GET", f"/sessions/{sid}/information")]
    anyone = keyed.client(headers=headers)
    for method, path in requests:
        answer = anyone.request(method, path, json={})
        assert answer.status_code == 401, (method, path, answer.text)
        assert answer.headers["WWW-Authenticate"] == "Bearer" and "key" in answer.json()["detail"]
    assert alice.get(f"/sessions/{sid}").json()["counts"]["steps"] == 0


def test_a_step_is_judged_in_order_key_then_media_type_then_query_then_body(keyed: InProcess, alice: Client) -> None:
    """POST /steps reads its own arguments (routes.serve_step): without a key any body is a 401, even one that
    is not JSON; with one, a body not sent as JSON is a 415, then a bad query and a bad body are 422s naming
    their field. Nothing is stored by any of them."""
    sid = new_session(alice)
    anyone = keyed.client()
    path = f"/sessions/{sid}/steps"
    json_type = {"content-type": "application/json"}
    assert anyone.post(path, content=b"{not json", headers=json_type).status_code == 401
    refused = alice.post(f"{path}?landmarks=bogus", content=b"{not json", headers={"content-type": "text/plain"})
    assert refused.status_code == 415 and refused.json()["code"] == "unsupported_media_type"
    bad_query = alice.post(f"{path}?landmarks=bogus", content=b"{not json", headers=json_type)
    assert bad_query.status_code == 422 and bad_query.json()["detail"].startswith("landmarks: ")
    not_json = alice.post(path, content=b"{not json", headers=json_type)
    assert not_json.status_code == 422 and "body is not valid JSON" in not_json.json()["detail"]
    bad_seq = alice.post(path, json={**STEP, "seq": "0"})
    assert bad_seq.status_code == 422 and bad_seq.json()["detail"].startswith("seq: ")
    assert alice.get(f"/sessions/{sid}").json()["counts"]["steps"] == 0
    taken = alice.post(f"{path}?landmarks=none", json={**STEP, "seq": 0}).json()
    assert taken["seq"] == 0 and "landmarks" not in taken  # the query as sent, read by the same handler


def test_what_holds_no_data_needs_no_key(keyed: InProcess, alice: Client) -> None:
    sid = new_session(alice)
    anyone = keyed.client()
    for path in ["/healthz", "/docs", "/openapi.json", "/", f"/sessions/{sid}/view", "/static/api.js"]:
        assert anyone.get(path).status_code == 200, path
    scheme = anyone.get("/openapi.json").json()["components"]["securitySchemes"]
    assert scheme == {"HTTPBearer": {"type": "http", "scheme": "bearer",
                                     "description": "a secret of SLAM_API_KEYS, unless the service runs open"}}


def test_another_tenants_session_does_not_exist_for_it(alice: Client, bob: Client) -> None:
    sid = new_session(alice)
    assert alice.post(f"/sessions/{sid}/steps", json={"seq": 0, **STEP}).status_code == 200
    before = alice.get(f"/sessions/{sid}/estimate").json()
    missing = bob.get("/sessions/0123456789abcdef0123456789abcdef")
    attempts = [bob.get(f"/sessions/{sid}"), bob.get(f"/sessions/{sid}/estimate"),
                bob.get(f"/sessions/{sid}/information"), bob.post(f"/sessions/{sid}/steps", json={"seq": 1, **STEP}),
                bob.post(f"/sessions/{sid}/steps", json=STEP), bob.post(f"/sessions/{sid}/data", json=[]),
                bob.delete(f"/sessions/{sid}")]
    for answer in attempts:
        assert answer.status_code == 404, answer.text
        # the very answer a session that never existed gets, but for its id
        detail = missing.json()["detail"].replace("0123456789abcdef" * 2, sid)
        assert answer.json() == {**missing.json(), "detail": detail}
    assert sid not in [s["id"] for s in bob.get("/sessions").json()]
    assert sid in [s["id"] for s in alice.get("/sessions").json()]
    assert alice.get(f"/sessions/{sid}/estimate").json() == before
    theirs = new_session(bob)
    assert alice.get(f"/sessions/{theirs}").status_code == 404
    assert theirs not in [s["id"] for s in alice.get("/sessions").json()]


def test_a_tenants_secrets_are_one_tenant_so_a_secret_can_be_rotated(keyed: InProcess, alice: Client) -> None:
    sid = new_session(alice)
    with keyed.client(headers=auth(ALICE_NEW), timeout=30.0) as rotated:
        assert rotated.post(f"/sessions/{sid}/steps", json={"seq": 0, **STEP}).status_code == 200
        assert sid in [s["id"] for s in rotated.get("/sessions").json()]
        assert rotated.delete(f"/sessions/{sid}").status_code == 204
    assert alice.get(f"/sessions/{sid}").status_code == 404


def test_slam_drive_with_a_key_drives_its_tenants_session(keyed_process: SlamService) -> None:
    url = keyed_process.url
    out, err = io.StringIO(), io.StringIO()
    assert run(["--url", url, "--steps", "5", "--api-key", ALICE_NEW], out=out, err=err) == 0, err.getvalue()
    sid = out.getvalue().split()[1].rstrip(":")
    assert httpx.get(f"{url}/sessions/{sid}", headers=auth(ALICE)).json()["counts"]["steps"] == 5
    assert httpx.get(f"{url}/sessions/{sid}", headers=auth(BOB)).status_code == 404
    assert run(["--url", url, "--steps", "5"], out=out, err=err) == 1
    assert "401" in err.getvalue() or "key" in err.getvalue()


def test_the_process_never_prints_a_secret(keyed_process: SlamService) -> None:
    assert httpx.post(f"{keyed_process.url}/sessions", json={}, headers=auth(ALICE)).status_code == 201
    assert httpx.get(f"{keyed_process.url}/sessions", headers=auth("a-wrong-secret")).status_code == 401
    printed = keyed_process.output()
    assert "API keys of 2 tenants required" in printed
    for secret in (ALICE, ALICE_NEW, BOB, "a-wrong-secret"):
        assert secret not in printed
    assert ALICE not in repr(Config(api_keys=KEYS)) and ALICE not in repr(Config(api_keys=KEYS).keys)


def test_every_secret_is_compared_in_constant_time(monkeypatch: pytest.MonkeyPatch) -> None:
    compared: list[Any] = []

    def compare_digest(a: Any, b: Any) -> bool:
        compared.append(b)
        return a == b

    monkeypatch.setattr(hmac, "compare_digest", compare_digest)  # as access.py calls it
    keys = Keys.parse(KEYS)
    compared.clear()
    assert keys.tenant(f"Bearer {ALICE}") == "alice"
    assert compared == [ALICE.encode(), ALICE_NEW.encode(), BOB.encode()]  # not stopping at the match
    with pytest.raises(Unauthorized):
        keys.tenant("Bearer nobody")


@pytest.mark.parametrize("text", ["alice", "alice:", ":secret", "a:s,b:s"])
def test_unreadable_keys_are_refused_without_showing_a_secret(text: str) -> None:
    with pytest.raises(ConfigError, match="SLAM_API_KEYS") as error:
        Config.from_env({"SLAM_API_KEYS": text})
    assert "secret" not in str(error.value).replace("tenant:secret", "").replace("a secret", "")


def test_open_mode_listens_beyond_loopback_only_when_told_to() -> None:
    assert refusal(Config(host="127.0.0.1")) is None and refusal(Config(host="localhost")) is None
    assert refusal(Config(host="::1")) is None
    for host in ("0.0.0.0", "::", "192.0.2.1"):
        assert "SLAM_ALLOW_OPEN=1" in str(refusal(Config(host=host)))
        assert refusal(Config(host=host, allow_open=True)) is None
        assert refusal(Config(host=host, api_keys="alice:s")) is None


def test_the_command_refuses_0_0_0_0_without_keys_and_says_why(tmp_path: Path) -> None:
    argv = [*slam_service_command(tmp_path / "slam.db"), "--host", "0.0.0.0", "--port", "0"]
    done = subprocess.run(argv, env={**os.environ, "SLAM_API_KEYS": ""}, capture_output=True, text=True, timeout=60)
    assert done.returncode == 2 and "SLAM_ALLOW_OPEN=1" in done.stderr and "SLAM_API_KEYS" in done.stderr
    assert not (tmp_path / "slam.db").exists()


def test_open_on_loopback_says_so_and_serves_without_a_key(service: ServiceFactory) -> None:
    svc = service()
    assert "no API keys (SLAM_API_KEYS): open to anyone who reaches 127.0.0.1" in svc.output()
    assert httpx.post(f"{svc.url}/sessions", json={}).status_code == 201
    assert httpx.get(f"{svc.url}/sessions", headers=auth("anything")).status_code == 200
