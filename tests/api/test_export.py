"""GET /sessions/{id}/export: the TUM file as evo reads it, the g2o file as GTSAM reads it, the CSV.

The references are what the test sent (and the estimate the service answered), read
back by the other tools' own parsers: evo's ``read_tum_trajectory_file`` and GTSAM's
``readG2o``, both test dependencies.
"""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path
from typing import Any

import gtsam
import numpy as np
import pytest
from evo.tools import file_interface

from tests.conftest import AppFactory

SE2: dict[str, Any] = {"model": "se2", "motion_noise": [0.1, 0.2, 0.02], "measurement_noise": [0.5, 0.05],
       "loop_closure_noise": [0.3, 0.3, 0.03], "initial_pose": [1.0, 2.0, 0.5]}
SE2_STEPS: list[dict[str, Any]] = [
    {"measurements": [[7, 12.1, 0.42], ["tree", 5.0, -1.0, 0.25, 0.01]], "motion": [1.0, 0.0, 0.05]},
    {"measurements": [[7, 11.2, 0.40]], "motion": [1.0, 0.1, 7.0]},  # dθ 7 rad: sent, wrapped
    {"measurements": [], "loop_closures": [[0, 2.0, 0.1, 0.15]], "motion": [0.5, 0.0, -0.1],
     "motion_noise": [0.2, 0.2, 0.05]},
    {"measurements": [["tree", 4.0, 9.0]], "loop_closures": [[1, 1.0, 0.0, 0.1, 0.5, 0.6, 0.07]],
     "motion": [0.5, 0.0, 0.0]},
]
POINT: dict[str, Any] = {"world_size": 100.0, "motion_noise": 2.0, "measurement_noise": 3.0, "noise_model": "gaussian"}
POINT_STEPS: list[dict[str, Any]] = [
    {"measurements": [[1, 19.46, 23.84], ["b", -13.2, 11.71, 1.5]], "motion": [-12.26, -15.8]},
    {"measurements": [[1, 31.5, 39.1]], "motion": [-12.0, -15.0], "motion_noise": 4.0},
]


def _wrap(angle: float) -> float:
    return math.atan2(math.sin(angle), math.cos(angle))


def _session(client: Any, settings: dict[str, Any], steps: Any) -> tuple[str, dict[str, Any]]:
    sid = client.post("/sessions", json=settings).json()["id"]
    for seq, step in enumerate(steps):
        assert client.post(f"/sessions/{sid}/steps", json={"seq": seq, **step}).status_code == 200
    return sid, client.get(f"/sessions/{sid}/estimate").json()


def _export(client: Any, sid: str, fmt: str, tmp_path: Path) -> Path:
    answer = client.get(f"/sessions/{sid}/export", params={"format": fmt})
    assert answer.status_code == 200, answer.text
    path = tmp_path / f"map.{fmt}"
    path.write_text(answer.text)
    return path


def _factors(graph: Any) -> list[Any]:
    return [graph.at(i) for i in range(graph.size())]


def test_tum_loads_in_evo_one_pose_per_step_stamped_by_step(app: AppFactory, tmp_path: Path) -> None:
    client = app().client()
    for settings, steps in ((SE2, SE2_STEPS), (POINT, POINT_STEPS)):
        sid, estimate = _session(client, settings, steps)
        trajectory = file_interface.read_tum_trajectory_file(str(_export(client, sid, "tum", tmp_path)))
        poses = np.array(estimate["poses"])
        assert trajectory.num_poses == len(steps) + 1
        assert np.array_equal(trajectory.timestamps, np.arange(len(steps) + 1, dtype=float))
        assert np.array_equal(trajectory.positions_xyz[:, :2], poses[:, :2])
        assert np.all(trajectory.positions_xyz[:, 2] == 0.0)
        w, x, y, z = trajectory.orientations_quat_wxyz.T  # evo's order
        assert np.allclose(x, 0.0) and np.allclose(y, 0.0)
        headings = poses[:, 2] if poses.shape[1] == 3 else np.zeros(len(poses))
        assert np.allclose(2.0 * np.arctan2(z, w), headings, atol=1e-12)


def test_se2_g2o_loads_in_gtsam_and_equals_what_was_sent(app: AppFactory, tmp_path: Path) -> None:
    client = app().client()
    sid, estimate = _session(client, SE2, SE2_STEPS)
    graph, values = gtsam.readG2o(str(_export(client, sid, "g2o", tmp_path)), False)
    poses, landmarks = estimate["poses"], estimate["landmarks"]
    number = {ident: len(poses) + i for i, ident in enumerate(landmarks)}  # the documented numbering

    # what was sent, as (keys, measured, sigmas); defaults from SE2
    between: dict[tuple[int, ...], Any] = {}
    bearing_range: dict[tuple[int, ...], Any] = {}
    for k, step in enumerate(SE2_STEPS):
        between[(k, k + 1)] = (step["motion"], step.get("motion_noise", SE2["motion_noise"]))
        for j, *rest in step.get("loop_closures", []):
            between[(j, k)] = (rest[:3], rest[3:] or SE2["loop_closure_noise"])
        for ident, rng, bearing, *sigmas in step["measurements"]:
            s_range, s_bearing = sigmas or SE2["measurement_noise"]
            bearing_range[(k, number[str(ident)])] = (bearing, rng, [s_bearing, s_range])

    factors = _factors(graph)
    assert len(factors) == len(between) + len(bearing_range)
    for f in factors:
        if isinstance(f, gtsam.BetweenFactorPose2):
            (dx, dy, dt), sigmas = between.pop(tuple(f.keys()))
            m = f.measured()
            assert (m.x(), m.y()) == (dx, dy) and m.theta() == pytest.approx(_wrap(dt), abs=1e-15)
            assert np.allclose(f.noiseModel().sigmas(), sigmas, rtol=1e-14)
        else:
            pose, landmark = f.keys()
            bearing, rng, sigmas = bearing_range.pop((pose, gtsam.symbolIndex(landmark)))
            assert f.measured().range() == rng
            assert f.measured().bearing().theta() == pytest.approx(_wrap(bearing), abs=1e-15)
            assert np.allclose(f.noiseModel().sigmas(), sigmas, rtol=1e-14)
    assert not between and not bearing_range
    for k, (x, y, theta) in enumerate(poses):  # the vertices: the estimate
        p = values.atPose2(k)
        assert (p.x(), p.y()) == (x, y) and p.theta() == pytest.approx(theta, abs=1e-15)
    for ident, point in landmarks.items():
        assert list(values.atPoint2(gtsam.symbol("l", number[ident]))) == point


def test_point_g2o_is_se2_with_heading_zero_and_its_sightings_as_sent(app: AppFactory, tmp_path: Path) -> None:
    client = app().client()
    sid, estimate = _session(client, POINT, POINT_STEPS)
    graph, values = gtsam.readG2o(str(_export(client, sid, "g2o", tmp_path)), False)
    poses, landmarks = estimate["poses"], estimate["landmarks"]
    number = {ident: len(poses) + i for i, ident in enumerate(landmarks)}
    sent_motions: dict[tuple[int, ...], Any] = {}
    sent_sightings: dict[tuple[int, ...], Any] = {}
    for k, step in enumerate(POINT_STEPS):
        sigma = step.get("motion_noise", POINT["motion_noise"])  # gaussian: information 1/σ²
        sent_motions[(k, k + 1)] = (step["motion"], sigma)
        for ident, dx, dy, *noise in step["measurements"]:
            sent_sightings[(k, number[str(ident)])] = (dx, dy, noise[0] if noise else POINT["measurement_noise"])
    factors = _factors(graph)
    assert len(factors) == len(sent_motions) + len(sent_sightings)
    for f in factors:
        if isinstance(f, gtsam.BetweenFactorPose2):
            (dx, dy), sigma = sent_motions.pop(tuple(f.keys()))
            assert (f.measured().x(), f.measured().y(), f.measured().theta()) == (dx, dy, 0.0)
            assert np.allclose(f.noiseModel().sigmas(), [sigma] * 3, rtol=1e-14)
        else:  # GTSAM reads LANDMARK's (x, y) as a bearing and a range
            pose, landmark = f.keys()
            dx, dy, sigma = sent_sightings.pop((pose, gtsam.symbolIndex(landmark)))
            assert f.measured().range() == pytest.approx(math.hypot(dx, dy), rel=1e-15)
            assert f.measured().bearing().theta() == pytest.approx(math.atan2(dy, dx), abs=1e-15)
            assert f.noiseModel().sigmas()[1] == pytest.approx(sigma)  # σrange = √v, GTSAM's reading
    assert not sent_motions and not sent_sightings
    for k, (x, y) in enumerate(poses):
        p = values.atPose2(k)
        assert (p.x(), p.y(), p.theta()) == (x, y, 0.0)


def test_csv_has_every_pose_and_landmark(app: AppFactory, tmp_path: Path) -> None:
    client = app().client()
    sid, estimate = _session(client, SE2, SE2_STEPS)
    rows = list(csv.DictReader(io.StringIO(client.get(f"/sessions/{sid}/export?format=csv").text)))
    poses = [[float(r["x"]), float(r["y"]), float(r["theta"])] for r in rows if r["kind"] == "pose"]
    assert poses == estimate["poses"]
    assert [int(r["id"]) for r in rows if r["kind"] == "pose"] == list(range(len(SE2_STEPS) + 1))
    found = {r["id"]: [float(r["x"]), float(r["y"])] for r in rows if r["kind"] == "landmark"}
    assert found == estimate["landmarks"] and all(r["theta"] == "" for r in rows if r["kind"] == "landmark")


def test_an_unknown_format_is_refused_naming_it(app: AppFactory) -> None:
    client = app().client()
    sid, _ = _session(client, POINT, POINT_STEPS)
    answer = client.get(f"/sessions/{sid}/export?format=ply")
    assert answer.status_code == 422 and "format" in answer.json()["detail"]
    assert client.get("/sessions/nope/export?format=tum").status_code == 404
