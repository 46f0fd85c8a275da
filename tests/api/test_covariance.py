"""GET /estimate?covariance=true against the dense inverse of Ω, the app in process.

Ω is built here from the very steps the test posted (tests/engine/reference.py,
which never imports the engine), and inverted densely, as the notebook would.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import httpx
import numpy as np
import pytest
from httpx import Client

from clients.robot import make_data
from tests.conftest import AppFactory
from tests.engine.reference import dense_solve


@pytest.fixture
def http(app: AppFactory) -> httpx.Client:
    return app().client(timeout=30.0)


def post_steps(http: httpx.Client, settings: dict[str, Any], data: list[Any]) -> str:
    sid = http.post("/sessions", json=settings).json()["id"]
    for seq, (measurements, motion, *own) in enumerate(data):
        step = {"seq": seq, "measurements": measurements, "motion": motion}
        if own:
            step["motion_noise"] = own[0]
        answer = http.post(f"/sessions/{sid}/steps", json=step)
        assert answer.status_code == 200, answer.text
    return sid


def dense_covariances(settings: dict[str, Any], data: list[Any]) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """(newest pose's 2x2, landmark id -> 2x2) from a dense inverse of Ω."""
    start = (settings["world_size"] / 2, settings["world_size"] / 2)
    _, omega, _, ids = dense_solve(
        data, start, settings["motion_noise"], settings["measurement_noise"], settings["noise_model"]
    )
    sigma = np.linalg.inv(omega)
    n = len(data) + 1
    block: Callable[[int], np.ndarray] = lambda v: sigma[2 * v : 2 * v + 2, 2 * v : 2 * v + 2]  # noqa: E731
    return block(n - 1), {str(ident): block(n + j) for j, ident in enumerate(ids)}


@pytest.mark.parametrize("noise_model", ["seed", "gaussian"])
def test_covariances_are_the_dense_inverse_of_omega(http: Client, noise_model: str) -> None:
    settings = {"world_size": 100.0, "motion_noise": 1.5, "measurement_noise": 3.0, "noise_model": noise_model}
    data = make_data(N=30, num_landmarks=6, motion_noise=1.5, measurement_noise=3.0, seed=11).data
    # A sighting with its own noise, a motion with its own noise, a landmark seen only once:
    # each changes Ω in its own way.
    data[4][0].append([0, 1.0, -2.0, 0.5])
    data[7].append(4.0)
    data[9][0].append(["lonely", 3.0, 3.0])
    sid = post_steps(http, settings, data)

    answer = http.get(f"/sessions/{sid}/estimate", params={"covariance": "true"}).json()
    pose, landmarks = dense_covariances(settings, data)
    np.testing.assert_allclose(answer["covariance"]["pose"], pose, rtol=1e-9, atol=1e-12)
    assert set(answer["covariance"]["landmarks"]) == set(landmarks) == set(answer["landmarks"])
    for ident, expected in landmarks.items():
        np.testing.assert_allclose(answer["covariance"]["landmarks"][ident], expected, rtol=1e-9, atol=1e-12)


def test_covariances_shrink_as_a_landmark_is_seen_again(http: Client) -> None:
    settings = {"world_size": 100.0, "motion_noise": 2.0, "measurement_noise": 2.0, "noise_model": "seed"}
    sid = post_steps(http, settings, [[[[1, 10.0, 10.0]], [0.0, 0.0]]])
    once = http.get(f"/sessions/{sid}/estimate?covariance=true").json()["covariance"]["landmarks"]["1"]
    http.post(f"/sessions/{sid}/steps", json={"measurements": [[1, 10.0, 10.0]], "motion": [0.0, 0.0]})
    twice = http.get(f"/sessions/{sid}/estimate?covariance=true").json()["covariance"]["landmarks"]["1"]
    assert twice[0][0] < once[0][0] and twice[0][1] == twice[1][0] == 0.0


def test_the_plain_estimate_has_no_covariance(http: Client) -> None:
    sid = post_steps(http, {"world_size": 100.0}, [[[[1, 10.0, 10.0]], [1.0, 0.0]]])
    assert "covariance" not in http.get(f"/sessions/{sid}/estimate").json()
    assert "covariance" not in http.get(f"/sessions/{sid}/estimate?covariance=false").json()
