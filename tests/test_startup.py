"""What slam-service says when it starts, or cannot: one line, never a traceback."""

from __future__ import annotations

import os
import socket
import subprocess
from pathlib import Path

from slam_service.testing import slam_service_command
from tests.conftest import ServiceFactory


def run(argv: list[str], **env: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(argv, env={**os.environ, **env}, capture_output=True, text=True, timeout=60)


def test_a_port_in_use_is_one_line_and_exit_2(tmp_path: Path) -> None:
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        done = run([*slam_service_command(tmp_path / "slam.db"), "--port", str(port)])
    assert done.returncode == 2, done.stderr
    words = f"port {port} on 127.0.0.1 is in use: stop what holds it, or choose another with --port"
    assert done.stderr.strip() == f"slam-service: {words}"


def test_api_keys_set_to_blanks_are_refused(tmp_path: Path) -> None:
    for blank in (" ", " , "):
        done = run([*slam_service_command(tmp_path / "slam.db"), "--port", "0"], SLAM_API_KEYS=blank)
        assert done.returncode == 2 and "SLAM_API_KEYS" in done.stderr and "Traceback" not in done.stderr, done.stderr


def test_the_start_line_counts_tenants_in_words(service: ServiceFactory) -> None:
    one = service(env={"SLAM_API_KEYS": "alice:s1,alice:s2"})
    two = service(env={"SLAM_API_KEYS": "alice:s1,bob:s2"})
    assert "API keys of 1 tenant required" in one.output()
    assert "API keys of 2 tenants required" in two.output()
