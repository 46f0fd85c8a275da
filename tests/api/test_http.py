"""The API through a real slam-service process on loopback."""

from __future__ import annotations

import httpx

STEP = {"measurements": [[1, 19.46, 23.84], [2, -13.20, 11.71]], "motion": [-12.26, -15.80]}


def test_a_session_takes_steps_and_reports_them(service):
    svc = service()
    with httpx.Client(base_url=svc.url) as http:
        created = http.post("/sessions", json={"world_size": 100.0, "motion_noise": 2.0, "measurement_noise": 2.0})
        assert created.status_code == 201
        sid = created.json()["id"]
        assert isinstance(sid, str) and created.json()["counts"] == {"steps": 0, "poses": 1, "landmarks": 0}

        answer = http.post(f"/sessions/{sid}/steps", json={"seq": 0, **STEP})
        assert answer.status_code == 200
        body = answer.json()
        assert body["seq"] == 0 and set(body["landmarks"]) == {"1", "2"}
        # one sighting each and the seed noise model: the landmarks sit at p0 + d exactly
        assert body["landmarks"]["1"] == [50.0 + 19.46, 50.0 + 23.84]
        assert body["pose"] == [50.0 - 12.26, 50.0 - 15.80]

        detail = http.get(f"/sessions/{sid}").json()
        assert detail["counts"] == {"steps": 1, "poses": 2, "landmarks": 2}
        assert [s["id"] for s in http.get("/sessions").json()] == [sid]
        estimate = http.get(f"/sessions/{sid}/estimate").json()
        assert estimate["steps"] == 1 and len(estimate["poses"]) == 2

        assert http.delete(f"/sessions/{sid}").status_code == 204
        assert http.get(f"/sessions/{sid}").status_code == 404
        assert http.get("/sessions").json() == []
