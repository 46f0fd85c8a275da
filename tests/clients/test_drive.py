"""``slam-drive`` end to end against a real ``slam-service`` process on loopback."""

from __future__ import annotations

import io
import json
import math
import os
import threading
import time
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest

from clients.drive import parser, run
from clients.robot import make_data
from slam_service.engine import GraphSLAM
from tests.conftest import ServiceFactory


def drive(*argv: str) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    code = run(list(argv), out=out, err=err)
    return code, out.getvalue(), err.getvalue()


def report(path: Path) -> dict[str, Any]:
    return json.loads(path.read_text())


def test_the_notebook_world_reconstructs_unmirrored(service: ServiceFactory, tmp_path: Path) -> None:
    url = service().url
    for seed in range(4):
        path = tmp_path / f"report-{seed}.json"
        code, out, _ = drive("--url", url, "--seed", str(seed), "--report", str(path))
        assert code == 0
        r = report(path)
        assert len(r["true_poses"]) == len(r["estimated_poses"]) == 20
        assert r["landmark_rmse"] < 2 * 2.0
        for ident, (tx, ty) in r["true_landmarks"].items():
            ex, ey = r["estimated_landmarks"][ident]
            # a mirror through the centre would put it near (100 - tx, 100 - ty)
            assert math.dist((ex, ey), (tx, ty)) < math.dist((ex, ey), (100 - tx, 100 - ty))
        fx, fy = r["estimated_poses"][-1]
        assert 0 <= fx <= 100 and 0 <= fy <= 100
        lines = out.splitlines()
        poses = lines[lines.index("Estimated Poses:") + 1 : lines.index("Estimated Landmarks:") - 1]
        assert poses == ["[{:.3f}, {:.3f}]".format(*tuple(p)) for p in r["estimated_poses"]]
        assert f"landmark RMSE {r['landmark_rmse']:.3f}" in out


def reference(world: Any, settings: dict[str, Any]) -> tuple[list[Any], dict[str, Any]]:
    """The same run through the engine in this process, uninterrupted."""
    slam = GraphSLAM(**settings)
    for measurements, motion in world.data:
        slam.step(measurements, motion)
    return slam.poses().tolist(), {str(k): list(v) for k, v in slam.landmarks().items()}


def test_a_long_run_survives_a_crash_and_restart_of_the_service(service: ServiceFactory, tmp_path: Path) -> None:
    svc = service()
    path = tmp_path / "report.json"
    result: list[Any] = []
    args = ["--url", svc.url, "--steps", "2000", "--seed", "3", "--report", str(path), "--retry-for", "60"]
    driver = threading.Thread(target=lambda: result.append(drive(*args)), daemon=True)
    driver.start()
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:  # wait for the middle of the run, then crash the service
        sessions = httpx.get(f"{svc.url}/sessions", timeout=5).json()
        first = sessions and httpx.get(f"{svc.url}/sessions/{sessions[0]['id']}", timeout=5).json()
        if first and first["counts"]["steps"] >= 1000:
            break
        time.sleep(0.05)
    else:
        pytest.fail("the run never reached step 1000")
    svc.kill()
    svc.restart()  # same port, same database
    driver.join(timeout=120)
    assert not driver.is_alive()
    code, _, err = result[0]
    assert code == 0, err
    assert "requests retried" in err  # it did go through the crash
    r = report(path)
    settings = {"world_size": 100.0, "motion_noise": 2.0, "measurement_noise": 2.0}
    poses, landmarks = reference(make_data(2001, seed=3), settings)
    assert len(r["estimated_poses"]) == 2001
    np.testing.assert_allclose(r["estimated_poses"], poses, rtol=0, atol=1e-9)
    assert r["estimated_landmarks"].keys() == landmarks.keys()
    for ident in landmarks:
        np.testing.assert_allclose(r["estimated_landmarks"][ident], landmarks[ident], rtol=0, atol=1e-9)


def test_replay_of_a_notebook_data_list_matches_the_simulated_run(service: ServiceFactory, tmp_path: Path) -> None:
    url = service().url
    data = tmp_path / "data.json"
    data.write_text(json.dumps(make_data(seed=5).data))
    simulated, replayed = tmp_path / "sim.json", tmp_path / "replay.json"
    assert drive("--url", url, "--seed", "5", "--report", str(simulated))[0] == 0
    code, out, _ = drive("--url", url, "--replay", str(data), "--report", str(replayed))
    assert code == 0
    sim, rep = report(simulated), report(replayed)
    assert rep["estimated_poses"] == sim["estimated_poses"]
    assert rep["estimated_landmarks"] == sim["estimated_landmarks"]
    assert rep["true_poses"] is None and rep["landmark_rmse"] is None
    assert "Estimated Landmarks:" in out and "RMSE" not in out


def test_replay_of_victoria_park_completes(service: ServiceFactory, tmp_path: Path, shared_data: Path) -> None:
    victoria = shared_data / "victoria_park_linear.jsonl"
    svc = service()
    path = tmp_path / "vp.json"
    code, _, err = drive("--url", svc.url, "--replay", str(victoria), "--report", str(path))
    assert code == 0, err
    r = report(path)
    assert len(r["estimated_poses"]) == 6969
    assert len(r["estimated_landmarks"]) == 151
    assert r["estimated_poses"][0] == pytest.approx([0.0, 0.0], abs=0.5)  # the header's initial pose
    session = httpx.get(f"{svc.url}/sessions/{r['session']}", timeout=5).json()
    assert session["noise_model"] == "gaussian"
    assert session["counts"]["steps"] == 6968


def test_the_plot_is_written(service: ServiceFactory, tmp_path: Path) -> None:
    image = pytest.importorskip("matplotlib.image")
    from matplotlib.colors import to_rgb
    path = tmp_path / "world.png"
    code, _, _ = drive("--url", service().url, "--plot", str(path))
    assert code == 0
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    rgb = np.asarray(image.imread(path))[..., :3]

    def share(colour: str) -> float:
        return float(np.mean(np.all(np.abs(rgb - to_rgb(colour)) < 0.06, axis=-1)))

    # as the notebook: a grey world, a red robot, purple landmarks
    assert share("#EAEAF2") > 0.2
    assert share("red") > 0.0002 and share("purple") > 0.0002  # some hundred pixels each


def test_a_malformed_step_of_a_data_list_fails_before_anything_is_sent(service: ServiceFactory, tmp_path: Path) -> None:
    data = tmp_path / "bad.json"
    data.write_text(json.dumps([[[[0, 1.0, 2.0]], [1.0, 1.0]], [[[0, 1.0]], [1.0, 1.0]]]))
    svc = service()
    code, out, err = drive("--url", svc.url, "--replay", str(data))
    assert code == 2 and out == ""
    assert f"{data}: data[1]: measurements[0]" in err
    assert httpx.get(f"{svc.url}/sessions").json() == []


def test_a_step_the_service_refuses_mid_run_fails_the_run(service: ServiceFactory, tmp_path: Path) -> None:
    data = tmp_path / "crowded.json"  # step 1 sights two landmarks, above this service's limit of one
    data.write_text(json.dumps([[[[0, 1.0, 2.0]], [1.0, 1.0]], [[[0, 1.0, 2.0], [1, 2.0, 1.0]], [1.0, 1.0]]]))
    code, out, err = drive("--url", service(env={"SLAM_MAX_MEASUREMENTS": "1"}).url, "--replay", str(data))
    assert code == 1 and out == ""
    assert "SLAM_MAX_MEASUREMENTS" in err and "1 of 2 steps acknowledged" in err


def test_no_service_no_success(tmp_path: Path) -> None:
    code, out, err = drive("--url", "http://127.0.0.1:9", "--retry-for", "0.2")
    assert code == 1 and "no answer" in err and out == ""


def test_bad_arguments_exit_2(tmp_path: Path) -> None:
    assert drive("--replay", str(tmp_path / "missing.json"))[0] == 2
    assert drive("--distance", "500")[0] == 2
    with pytest.raises(SystemExit) as exit_:
        drive("--motion-noise", "0")
    assert exit_.value.code == 2


def test_api_key_comes_from_the_flag_or_the_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("SLAM_API_KEY", "from-env")
    assert parser().parse_args([]).api_key == "from-env"
    assert parser().parse_args(["--api-key", "from-flag"]).api_key == "from-flag"
    monkeypatch.delenv("SLAM_API_KEY")
    assert parser().parse_args([]).api_key is None


@pytest.mark.parametrize("url, says", [
    ("notaurl", "give http://HOST:PORT"),
    ("ftp://127.0.0.1/", "give http://HOST:PORT"),
    ("localhost:8000", "give http://HOST:PORT"),
    ("http://[::1", "is not a URL"),
    ("http://127.0.0.1:99999", "port 99999"),
    ("http://no-such-host.invalid:8000", "does not resolve"),
])
def test_a_url_no_retry_can_fix_fails_at_once(url: str, says: str) -> None:
    started = time.monotonic()
    code, out, err = drive("--url", url, "--retry-for", "60")
    assert time.monotonic() - started < 5  # not the 60 s retry window
    assert code == 2 and out == ""
    assert says in err and len(err.splitlines()) == 1 and "Traceback" not in err


def test_a_refused_connection_is_still_retried_for_the_window() -> None:
    started = time.monotonic()
    code, _, err = drive("--url", "http://127.0.0.1:9", "--retry-for", "1")
    assert code == 1 and "no answer within 1 s" in err
    # retried, because a restarting service refuses too (it gives up before a sleep that would overrun)
    assert time.monotonic() - started >= 0.5


def sessions_on(url: str) -> list[Any]:
    return httpx.get(f"{url}/sessions", timeout=5).json()


@pytest.mark.parametrize("flag, name, says", [
    ("--report", "missing/report.json", "No such file or directory"),
    ("--plot", "missing/world.png", "No such file or directory"),
    ("--report", ".", "Is a directory"),
    ("--report", "a-file/report.json", "Not a directory"),
    ("--plot", "world.nosuchformat", "not .nosuchformat"),
])
def test_output_paths_are_checked_before_the_first_step_is_sent(
    service: ServiceFactory, tmp_path: Path, flag: str, name: str, says: str
) -> None:
    if flag == "--plot":
        pytest.importorskip("matplotlib")
    outputs = tmp_path / "outputs"
    outputs.mkdir()
    (outputs / "a-file").write_text("")
    svc = service()
    code, out, err = drive("--url", svc.url, "--steps", "50", flag, str(outputs / name))
    assert code == 2 and out == ""
    assert says in err and flag in err and len(err.splitlines()) == 1
    assert sessions_on(svc.url) == []  # nothing was sent, not even the session
    assert sorted(p.name for p in outputs.iterdir()) == ["a-file"]  # and nothing left behind


def test_an_existing_report_is_overwritten_not_refused(service: ServiceFactory, tmp_path: Path) -> None:
    path = tmp_path / "report.json"
    path.write_text("old")
    code, _, err = drive("--url", service().url, "--report", str(path))
    assert code == 0, err
    assert "estimated_poses" in report(path)


def test_quiet_prints_only_the_summary(service: ServiceFactory, tmp_path: Path) -> None:
    url = service().url
    path = tmp_path / "r.json"
    code, quiet, err = drive("--url", url, "--steps", "300", "--seed", "2", "--quiet", "--report", str(path))
    assert code == 0
    r = report(path)
    assert len(quiet.splitlines()) <= 5
    assert f"landmark RMSE {r['landmark_rmse']:.3f}" in quiet and "final pose" in quiet
    assert "Estimated Poses:" not in quiet
    assert len(err.splitlines()) == 1 and "300 steps acknowledged" in err
    _, loud, _ = drive("--url", url, "--steps", "300", "--seed", "2")
    assert len(loud.splitlines()) > 300  # every pose, without --quiet


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into a read-only directory anyway")
def test_a_report_into_a_read_only_directory_is_refused_before_the_first_step(
    service: ServiceFactory, tmp_path: Path
) -> None:
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    svc = service()
    try:
        code, _, err = drive("--url", svc.url, "--report", str(locked / "r.json"))
    finally:
        locked.chmod(0o700)
    assert code == 2 and "Permission denied" in err
    assert sessions_on(svc.url) == []


def test_slam_drive_stream_sends_the_run_over_the_websocket_and_resumes_after_kill_9(
    service: ServiceFactory, tmp_path: Path
) -> None:
    """The same run streamed gives the same estimate as posted; a kill -9 mid-stream is survived."""
    svc = service()
    posted, streamed = tmp_path / "posted.json", tmp_path / "streamed.json"
    run = ("--steps", "1000", "--seed", "3", "--world-size", "300", "--landmarks", "30", "--quiet")
    code, _, err = drive("--url", svc.url, *run, "--report", str(posted))
    assert code == 0, err

    def applied() -> int:
        text = httpx.get(f"{svc.url}/metrics").text
        return int(next(line.split()[1] for line in text.splitlines() if line.startswith("slam_steps_applied_total")))

    def crash() -> None:  # once the stream is under way (past 1000 + 200 steps), kill the service, bring it back
        deadline = time.monotonic() + 60
        while applied() < 1200 and time.monotonic() < deadline:
            time.sleep(0.01)
        svc.kill()
        svc.start()

    killer = threading.Thread(target=crash)
    killer.start()
    code, _, err = drive("--url", svc.url, *run, "--stream", "--report", str(streamed))
    killer.join()
    assert code == 0, err
    assert applied() < 1000  # the service that answered the end had restarted: the crash was mid-stream
    a, b = (json.loads(path.read_text()) for path in (posted, streamed))
    assert a["estimated_poses"] == b["estimated_poses"] and a["estimated_landmarks"] == b["estimated_landmarks"]
