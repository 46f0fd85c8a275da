"""The slam-service command as a process."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

import httpx

from slam_service.testing import slam_service_command
from tests.conftest import ServiceFactory


def test_sigterm_and_ctrl_c_stop_it_cleanly(service: ServiceFactory) -> None:
    svc = service(forked=False)
    assert svc.stop() == 0
    svc.start()
    assert svc.interrupt() == 0
    assert svc.output().count("slam-service: stopped") == 2


def test_flags_win_over_the_environment(service: ServiceFactory, tmp_path: Path) -> None:
    env = {"SLAM_DB": str(tmp_path / "env.db"), "SLAM_SYNC": "full"}
    svc = service(db_path=tmp_path / "flag.db", env=env, forked=False)
    httpx.post(f"{svc.url}/sessions", json={})
    assert "sessions in " + str(tmp_path / "flag.db") + " (sync full)" in svc.output()
    assert (tmp_path / "flag.db").exists() and not (tmp_path / "env.db").exists()


def test_bad_settings_exit_2_with_a_message(tmp_path: Path) -> None:
    bad = [
        (slam_service_command(tmp_path / "no" / "dir" / "slam.db"), {}, "cannot open"),
        (slam_service_command(tmp_path / "slam.db"), {"SLAM_SYNC": "sometimes"}, "SLAM_SYNC"),
    ]
    for argv, env, message in bad:
        done = subprocess.run([*argv, "--port", "0"], env={**os.environ, **env},
                              capture_output=True, text=True, timeout=60)
        assert done.returncode == 2 and message in done.stderr, done.stderr
