"""``slam-drive --model se2`` and ``--replay`` of SE(2) files.

The first tests hold the client to the service's SE(2) contract through a stand-in
transport (what is sent, in what order); the end-to-end ones run against a real
``slam-service`` process and need its SE(2) model (issue 12's service side)."""

from __future__ import annotations

import argparse
import io
import json
import math
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest

from clients.drive import drive as drive_plan
from clients.drive import parser, replayed, resolved, run, simulated
from slam_service.client import Client
from tests.conftest import ServiceFactory

from .se2_reference import relative as se2_relative


def drive(*argv: str) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    code = run(list(argv), out=out, err=err)
    return code, out.getvalue(), err.getvalue()


def args(*argv: str) -> argparse.Namespace:
    return resolved(parser().parse_args(list(argv)))


class StandIn:
    """Answers as the SE(2) contract says, with the truth as its estimate; keeps every request."""

    def __init__(self, poses: Any, landmarks: Any, closures: Any) -> None:
        self.requests: list[httpx.Request] = []
        self.poses, self.landmarks, self.closures = poses, landmarks, closures

    def __call__(self, request: httpx.Request) -> httpx.Response:
        self.requests.append(request)
        if request.url.path == "/sessions":
            return httpx.Response(201, json={"id": "s-1"})
        if request.url.path.endswith("/steps"):
            seq = json.loads(request.content)["seq"]
            return httpx.Response(200, json={"seq": seq, "pose": list(self.poses[seq + 1])})
        return httpx.Response(200, json={"steps": len(self.poses) - 1, "poses": self.poses,
                                         "landmarks": self.landmarks, "loop_closures": self.closures})


def test_se2_run_sends_the_contract_and_reports_ate_against_the_truth() -> None:
    plan = simulated(args("--model", "se2", "--steps", "300", "--seed", "3", "--false-loop-closures", "0.1",
                          "--robust", "cauchy:2"))
    assert plan.true_poses is not None and plan.true_landmarks is not None
    truth = [list(p) for p in plan.true_poses]
    closures = [(lc[0], k) for k, s in enumerate(plan.steps) for lc in s["loop_closures"]]
    estimate = [[x + 0.3, y - 0.4, t] for x, y, t in truth]  # 0.5 m off everywhere
    stand_in = StandIn(estimate, {i: list(p) for i, p in plan.true_landmarks.items()}, closures)
    with Client("http://127.0.0.1:8000", transport=httpx.MockTransport(stand_in)) as client:
        result = drive_plan(client, plan, None)
    create, *steps, estimate_request = stand_in.requests
    body = json.loads(create.content)
    assert body["model"] == "se2" and body["robust"] == {"kernel": "cauchy", "scale": 2.0}
    assert body["initial_pose"] == truth[0] and body["prior_noise"] == [1e-3] * 3
    assert body["motion_noise"] == [0.05, 0.05, 0.01] and body["measurement_noise"] == [0.2, 0.02]
    assert body["loop_closure_noise"] == [0.1, 0.1, 0.01] and body["world_size"] == 100.0
    assert [json.loads(r.content)["seq"] for r in steps] == list(range(300))
    assert all(r.url.params["landmarks"] == "none" for r in steps)  # long runs do not carry the map back
    assert [{k: v for k, v in json.loads(r.content).items() if k != "seq"} for r in steps] == plan.steps
    assert estimate_request.url.path == "/sessions/s-1/estimate"
    assert result.pose_rmse == pytest.approx(0.5)  # ATE: positions only, no alignment
    assert result.landmark_rmse == 0.0
    assert result.false_loop_closures is not None and result.loop_closures is not None
    assert len(result.false_loop_closures) > 0 and set(result.false_loop_closures) <= set(result.loop_closures)


def test_the_robust_setting_is_tls_for_made_up_closures_unless_the_flag_says_otherwise(tmp_path: Path) -> None:
    def robust(*argv: str) -> Any:
        return simulated(args("--model", "se2", "--steps", "60", *argv)).settings["robust"]

    assert robust() is None
    assert robust("--false-loop-closures", "0.2") == {"kernel": "tls"}  # the service's probability, 0.99
    assert robust("--false-loop-closures", "0.2", "--robust", "tls:0.999") == {"kernel": "tls", "probability": 0.999}
    assert robust("--false-loop-closures", "0.2", "--robust", "cauchy") == {"kernel": "cauchy", "scale": 1.0}
    assert robust("--false-loop-closures", "0.2", "--robust", "none") is None
    header = {"model": "se2", "robust": {"kernel": "huber", "scale": 2.0}}
    path = tmp_path / "robust.jsonl"
    path.write_text("".join(json.dumps(line) + "\n" for line in [header, *SE2_LINES]))
    assert replayed(args("--replay", str(path))).settings["robust"] == header["robust"]
    assert replayed(args("--replay", str(path), "--robust", "none")).settings["robust"] is None
    with pytest.raises(SystemExit, match="2"):  # argparse's exit status for a bad flag
        parser().parse_args(["--model", "se2", "--false-loop-closures", "-1"])


def test_se2_flags_take_their_number_of_sigmas() -> None:
    assert args("--model", "se2", "--motion-noise", "0.1,0.2,0.03").motion_noise == [0.1, 0.2, 0.03]
    for argv, says in [(["--model", "se2", "--motion-noise", "0.1"], "--motion-noise takes 3 values"),
                       (["--model", "se2", "--measurement-noise", "1,2,3"], "--measurement-noise takes 2 values"),
                       (["--motion-noise", "1,2,3"], "--motion-noise takes 1 value for --model point")]:
        code, out, err = drive(*argv)
        assert code == 2 and says in err and out == ""


def test_replay_of_an_se2_jsonl_takes_the_header_settings(shared_data: Path) -> None:
    plan = replayed(args("--replay", str(shared_data / "se2" / "w100.jsonl"), "--robust", "huber"))
    assert plan.settings["model"] == "se2" and plan.settings["loop_closure_noise"] == [1.0, 1.0, 1.0]
    assert plan.settings["robust"] == {"kernel": "huber", "scale": 1.0}
    assert plan.world_size is None and len(plan.steps) == 99  # the map fits the data


def test_a_malformed_graph_file_fails_before_anything_is_sent(tmp_path: Path) -> None:
    bad = tmp_path / "bad.g2o"
    bad.write_text("EDGE_SE2 0 1 1 0 0 1 0 0 1 0 1\nEDGE_SE2 1 2 oops\n")
    code, out, err = drive("--url", "http://127.0.0.1:9", "--replay", str(bad))
    assert code == 2 and out == "" and f"{bad}:2: EDGE_SE2 takes" in err


# --- end to end, against the real service (needs its SE(2) model) ------------------------

def report(path: Path) -> dict[str, Any]:
    return json.loads(path.read_text())


def test_se2_drive_end_to_end_reconstructs_the_world(service: ServiceFactory, tmp_path: Path) -> None:
    path, picture = tmp_path / "r.json", tmp_path / "se2.png"
    code, out, err = drive("--url", service().url, "--model", "se2", "--steps", "400", "--seed", "1",
                           "--report", str(path), "--plot", str(picture))
    assert code == 0, err
    r = report(path)
    assert len(r["estimated_poses"]) == len(r["true_poses"]) == 401
    assert all(len(p) == 3 for p in r["estimated_poses"])
    np.testing.assert_allclose(r["estimated_poses"][0], r["true_poses"][0], atol=0.01)  # the prior holds it
    assert r["pose_rmse"] < 1.5 and r["landmark_rmse"] < 1.5  # metres, in a 100 m world
    assert len(r["loop_closures"]) > 50
    assert f"trajectory RMSE (ATE) {r['pose_rmse']:.3f}" in out and "no alignment" in out
    assert picture.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def made_up(plan: Any) -> set[tuple[int, int]]:
    """The loop closures that are not true, found from the truth: their measurement is metres from the true
    p_j⁻¹ p_k (a true one is within a few σ of 0.1 m)."""
    poses = plan.true_poses
    return {(lc[0], k) for k, step in enumerate(plan.steps) for lc in step["loop_closures"]
            if math.dist(lc[1:3], se2_relative(poses[lc[0]], poses[k])[:2]) > 1.0}


def test_se2_false_loop_closures_are_rejected_under_tls_and_scored_against_the_truth(
    service: ServiceFactory, tmp_path: Path
) -> None:
    url = service().url
    flags = ("--model", "se2", "--steps", "300", "--seed", "1", "--false-loop-closures", "0.1", "--quiet")
    false = made_up(simulated(args(*flags)))
    assert len(false) >= 3
    results, printed = {}, {}
    for name, extra in (("plain", ["--robust", "none"]), ("tls", [])):  # tls: the default with made-up closures
        path = tmp_path / f"{name}.json"
        code, printed[name], err = drive("--url", url, *flags, "--report", str(path), *extra)
        assert code == 0, err
        results[name] = report(path)
    tls, plain = results["tls"], results["plain"]
    assert {tuple(pair) for pair in tls["false_loop_closures"]} == false
    rejected = {tuple(pair) for pair in tls["rejected_loop_closures"]}
    assert tls["rejection_precision"] == len(rejected & false) / len(rejected)
    assert tls["rejection_recall"] == len(rejected & false) / len(false) >= 0.75
    assert tls["pose_rmse"] < 1.0 and plain["pose_rmse"] > 3 * tls["pose_rmse"]
    assert plain["rejected_loop_closures"] is None and "outliers:" not in printed["plain"]  # no decisions made
    assert f"({len(rejected & false)} of the {len(false)} made up): precision" in printed["tls"]


@pytest.mark.parametrize("source, poses, closures", [("w100.graph", 100, 197), ("example.graph", 95, 0)])
def test_replay_of_gtsam_graph_files_end_to_end(
    service: ServiceFactory, tmp_path: Path, source: str, poses: Any, closures: Any
) -> None:
    gtsam_data = pytest.importorskip("gtsam").__file__
    path = tmp_path / "r.json"
    code, _, err = drive("--url", service().url, "--replay", str(Path(gtsam_data).parent / "Data" / source),
                         "--quiet", "--report", str(path))
    assert code == 0, err
    r = report(path)
    assert len(r["estimated_poses"]) == poses and len(r["loop_closures"]) == closures
    assert r["pose_rmse"] is None  # a recording has no truth
    assert "left out" in err  # what was sensed at the last pose, said


def test_replay_of_victoria_park_se2_end_to_end(service: ServiceFactory, tmp_path: Path, shared_data: Path) -> None:
    path = tmp_path / "vp.json"
    code, out, err = drive("--url", service().url, "--replay", str(shared_data / "se2" / "victoria_park.jsonl"),
                           "--quiet", "--report", str(path))
    assert code == 0, err
    r = report(path)
    assert len(r["estimated_poses"]) == 6969 and len(r["estimated_landmarks"]) == 151
    assert len(out.splitlines()) <= 5
    xs = [p[0] for p in r["estimated_poses"]]
    assert max(xs) - min(xs) > 100  # the park is some 270 m across, not a square of 100
    assert math.isfinite(sum(xs))


# --- the first week's rough edges ---------------------------------------------------------

SE2_LINES = [{"measurements": [[1, 5.0, 0.3]], "loop_closures": [], "motion": [1.0, 0.0, 0.1]},
             {"measurements": [[1, 4.2, 0.35]], "loop_closures": [], "motion": [1.0, 0.0, 0.1]},
             {"measurements": [], "loop_closures": [[0, 2.0, 0.2, 0.2]], "motion": [1.0, 0.0, 0.1]}]


def _jsonl(path: Path, header: dict[str, Any], steps: list[Any]) -> Path:
    path.write_text("".join(json.dumps(record) + "\n" for record in [header, *steps]))
    return path


def test_replay_of_a_header_naming_only_the_model_takes_the_service_defaults(
    service: ServiceFactory, tmp_path: Path
) -> None:
    url = service().url
    code, _, err = drive("--url", url, "--quiet", "--replay", str(_jsonl(tmp_path / "bare.jsonl", {"model": "se2"},
                                                                          SE2_LINES)))
    assert code == 0, err
    with Client(url) as client:
        (listed,) = client.sessions()
        assert client.session(listed["id"])["counts"]["steps"] == 3
        assert listed["motion_noise"] == [0.1, 0.1, 0.02] and listed["initial_pose"] == [0.0, 0.0, 0.0]


def test_a_malformed_jsonl_line_fails_the_run_naming_it_and_leaves_no_session(
    service: ServiceFactory, tmp_path: Path
) -> None:
    url = service().url
    bad = [SE2_LINES[0], {**SE2_LINES[1], "motion": [1.0, 0.0]}, SE2_LINES[2]]  # line 3: a 2-number motion
    path = _jsonl(tmp_path / "bad.jsonl", {"model": "se2"}, bad)
    code, out, err = drive("--url", url, "--replay", str(path))
    assert code == 2 and out == ""
    assert f"{path}:3: motion must have 3 elements" in err and "Traceback" not in err
    closure_ahead = [SE2_LINES[0], {**SE2_LINES[1], "loop_closures": [[1, 1.0, 0.0, 0.0]]}]  # j = k: not earlier
    code, _, err = drive("--url", url, "--replay", str(_jsonl(tmp_path / "ahead.jsonl", {"model": "se2"},
                                                              closure_ahead)))
    assert code == 2 and "ahead.jsonl:3: loop_closures[0]" in err
    with Client(url) as client:
        assert client.sessions() == []


def test_sessions_from_different_flags_have_different_names(service: ServiceFactory) -> None:
    url = service().url
    runs = [("--steps", "30"), ("--steps", "30", "--false-loop-closures", "0.2"),
            ("--steps", "30", "--robust", "cauchy:2")]
    for flags in runs:
        assert drive("--url", url, "--model", "se2", "--quiet", *flags)[0] == 0
    with Client(url) as client:
        names = [s["name"] for s in client.sessions()]
    assert names == ["slam-drive se2 seed 0 --steps 30",
                     "slam-drive se2 seed 0 --steps 30 --false-loop-closures 0.2",
                     "slam-drive se2 seed 0 --steps 30 --robust cauchy:2"]


def test_export_writes_the_map_in_the_format_its_suffix_names(service: ServiceFactory, tmp_path: Path) -> None:
    from evo.tools import file_interface  # a test dependency (pyproject's test extra)

    url = service().url
    for suffix in (".tum", ".g2o", ".csv"):
        target = tmp_path / f"map{suffix}"
        code, _, err = drive("--url", url, "--model", "se2", "--steps", "40", "--quiet", "--export", str(target))
        assert code == 0, err
        with Client(url) as client:
            sid = client.sessions()[-1]["id"]
            assert target.read_text() == client.export(sid, suffix[1:])  # type: ignore[arg-type]
    assert file_interface.read_tum_trajectory_file(str(tmp_path / "map.tum")).num_poses == 41
    # docs/export.md's command; HOME of its own: evo writes its settings there
    evo_traj = Path(sys.executable).parent / "evo_traj"
    shown = subprocess.run([str(evo_traj), "tum", str(tmp_path / "map.tum")], capture_output=True, text=True,
                           env={**os.environ, "HOME": str(tmp_path)}, timeout=120, check=True)
    assert "41 poses" in shown.stdout
    code, _, err = drive("--url", "http://127.0.0.1:9", "--export", str(tmp_path / "map.ply"))
    assert code == 2 and "--export" in err and ".g2o" in err
