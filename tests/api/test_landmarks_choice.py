"""?landmarks= on /steps and /data: every landmark (the default), those sighted in the new steps, or none."""

from __future__ import annotations

from tests.conftest import AppFactory


def test_an_answer_carries_the_landmarks_asked_for_and_the_estimate_is_the_same(app: AppFactory) -> None:
    first = {"measurements": [[1, 10.0, 5.0], [2, -3.0, 4.0]], "motion": [1.0, 1.0]}
    second = {"measurements": [[2, -4.0, 3.0], [3, 2.0, 2.0]], "motion": [1.0, 0.0]}
    client = app().client()
    sid = client.post("/sessions", json={}).json()["id"]
    one = client.post(f"/sessions/{sid}/steps?landmarks=none", json={"seq": 0, **first}).json()
    assert set(one) == {"seq", "pose"}
    two = client.post(f"/sessions/{sid}/steps?landmarks=sighted", json={"seq": 1, **second}).json()
    every = client.get(f"/sessions/{sid}/estimate").json()["landmarks"]
    assert set(every) == {"1", "2", "3"} and two["landmarks"] == {k: every[k] for k in ("2", "3")}
    retry = client.post(f"/sessions/{sid}/steps", json={"seq": 1, **second}).json()
    assert retry["landmarks"] == every and retry["pose"] == two["pose"]  # the choice is the answer's only
    data = client.post(f"/sessions/{sid}/data?landmarks=sighted", json=[first]).json()
    assert set(data["landmarks"]) == {"1", "2"} and len(data["poses"]) == 4
    bad = client.post(f"/sessions/{sid}/steps?landmarks=some", json=first)
    assert bad.status_code == 422 and "landmarks" in bad.json()["detail"]
