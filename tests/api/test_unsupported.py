"""What a session's model has not, asked for: a typed error that says so, not a limit."""

from __future__ import annotations

from tests.conftest import AppFactory

SE2 = {"model": "se2", "motion_noise": [0.1, 0.1, 0.02], "measurement_noise": [0.5, 0.05]}
INFORMATION = "/sessions/{session_id}/information"


def test_information_of_an_se2_session_is_409_unsupported_by_model_whatever_its_size(app: AppFactory) -> None:
    client = app({"SLAM_INFORMATION_LIMIT": "1"}).client()  # an empty session is within no limit either
    sid = client.post("/sessions", json=SE2).json()["id"]
    assert client.post(f"/sessions/{sid}/steps", json={"motion": [1.0, 0.0, 0.0]}).status_code == 200
    answer = client.get(f"/sessions/{sid}/information")
    body = answer.json()
    assert answer.status_code == 409 and body["code"] == "unsupported_by_model" and body["model"] == "se2"
    assert "no linear Ω and ξ" in body["detail"] and "limit" not in body
    assert "SLAM_INFORMATION_LIMIT" not in body["detail"]
    documented = client.get("/openapi.json").json()["paths"][INFORMATION]["get"]["responses"]
    assert "unsupported_by_model" in documented["409"]["description"]


def test_information_of_a_point_session_is_still_served(app: AppFactory) -> None:
    client = app().client()
    sid = client.post("/sessions", json={}).json()["id"]
    assert client.get(f"/sessions/{sid}/information").status_code == 200
