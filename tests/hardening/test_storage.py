"""The disk full under the database, or the database made read-only, while the service runs.

Both as root, as CI runs: a full disk is a small tmpfs mounted under the
database, grown again to recover; read-only is ``chattr +i`` on the database and
its WAL (root writes through ``chmod 0444``, not through the immutable flag), on
a filesystem where that stops a file already open (ext4 does, tmpfs does not).
Every write is then a 503 with ``Retry-After`` that changes nothing, reads go on,
and once the disk is back the robot's same seq is taken and it goes on; a kill -9
and restart afterwards shows that every acknowledged step was on the disk. And a
database locked by another process makes its step wait, but no other request.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import tempfile
import time
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from pathlib import Path

import httpx
import pytest

from clients.robot import make_data
from slam_service.testing import SlamService
from tests.conftest import ServiceFactory
from tests.helpers import SETTINGS, Reference, eventually, new_session, post_until_acknowledged, steps_of, write_locked

STEPS = steps_of(make_data(N=601, num_landmarks=12, seed=8).data)
REFERENCE = Reference(STEPS)


def succeeds(*argv: str) -> bool:
    try:
        return subprocess.run(argv, capture_output=True).returncode == 0
    except FileNotFoundError:  # the tool is not installed
        return False


def run_or_skip(*argv: str) -> None:
    """Run a root tool; without it (or without root) skip, except in CI, where that is a failure."""
    if not succeeds(*argv):
        unavailable(f"{' '.join(argv)} failed (root, and a filesystem that allows it, are needed)")


def unavailable(message: str) -> None:
    if os.environ.get("CI"):
        pytest.fail(message)
    pytest.skip(message)


@contextmanager
def small_disk(where: Path, size: str) -> Iterator[Path]:
    where.mkdir()
    run_or_skip("mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(where))
    try:
        yield where
    finally:
        subprocess.run(["umount", "-l", str(where)], check=True)  # lazy: a killed server's files may linger


@contextmanager
def immutable(*paths: Path) -> Iterator[None]:
    # not the -shm file: SQLite maps it into memory, and a write to it would be a SIGBUS
    run_or_skip("chattr", "+i", *map(str, paths))
    try:
        yield
    finally:
        subprocess.run(["chattr", "-i", *map(str, paths)], check=True)


def stops_open_files(where: Path) -> bool:
    """Whether ``chattr +i`` here stops writes through a file already open, as ext4's does (tmpfs's does not)."""
    probe = where / "probe"
    with probe.open("wb", buffering=0) as handle:
        if not succeeds("chattr", "+i", str(probe)):
            return False
        try:
            handle.write(b"x")
        except PermissionError:
            return True
        finally:
            subprocess.run(["chattr", "-i", str(probe)], check=True)
    return False


@pytest.fixture
def immutable_capable(tmp_path: Path) -> Iterator[Path]:
    """A directory where ``chattr +i`` makes a database read-only: in tmp_path, or in the checkout."""
    for parent in (tmp_path, Path(__file__).parent):  # the checkout: where /tmp is a tmpfs
        where = Path(tempfile.mkdtemp(prefix=".immutable-", dir=parent))
        if stops_open_files(where):
            break
        shutil.rmtree(where)
    else:
        unavailable("no filesystem here where chattr +i stops writes to a file already open")
    yield where
    shutil.rmtree(where)


def post_step(http: httpx.Client, sid: str, seq: int) -> httpx.Response:
    return http.post(f"/sessions/{sid}/steps", json={"seq": seq, **STEPS[seq]})


def assert_every_write_refused(http: httpx.Client, sid: str, acknowledged: int) -> None:
    """A 503 that says so for each writing route, and the session as it was."""
    writes = [
        post_step(http, sid, acknowledged),
        http.post(f"/sessions/{sid}/data", json=[[m, d] for m, d in (s.values() for s in STEPS[acknowledged:][:2])]),
        http.post("/sessions", json=SETTINGS),
        http.delete(f"/sessions/{sid}"),
    ]
    for answer in writes:
        where = f"{answer.request.method} {answer.request.url.path}"
        assert answer.status_code == 503, f"{where}: {answer.status_code} {answer.text}"
        assert "storage failed" in answer.json()["detail"] and answer.headers["retry-after"].isdigit()
    assert http.get(f"/sessions/{sid}").json()["counts"]["steps"] == acknowledged
    assert http.get(f"/sessions/{sid}/estimate").json() == REFERENCE.estimate(acknowledged)
    assert [s["id"] for s in http.get("/sessions").json()] == [sid]


def assert_recovers(svc: SlamService, sid: str, acknowledged: int, more: int) -> None:
    """The robot sends the refused seq again and goes on; after a kill -9 all of it is still there."""
    with httpx.Client(base_url=svc.url, timeout=10.0) as http:
        for seq in range(acknowledged, acknowledged + more):
            answer = post_until_acknowledged(http, sid, seq, STEPS[seq], time.monotonic() + 30.0)
            assert answer == REFERENCE.answers[seq]
    svc.kill()
    svc.start()
    estimate = httpx.get(f"{svc.url}/sessions/{sid}/estimate", timeout=10.0).json()
    assert estimate == REFERENCE.estimate(acknowledged + more)


def test_a_full_disk_is_a_503_that_loses_nothing_and_passes(service: ServiceFactory, tmp_path: Path) -> None:
    with small_disk(tmp_path / "disk", "192k") as disk:
        svc = service(db_path=disk / "slam.db")
        with httpx.Client(base_url=svc.url, timeout=10.0) as http:
            sid = new_session(http)
            acknowledged = 0
            while (answer := post_step(http, sid, acknowledged)).status_code == 200:
                assert answer.json() == REFERENCE.answers[acknowledged]
                acknowledged += 1
                assert acknowledged < len(STEPS) - 50, "the disk never filled up"
            assert answer.status_code == 503, answer.text
            assert "full" in answer.json()["detail"]
            assert_every_write_refused(http, sid, acknowledged)
        subprocess.run(["mount", "-o", "remount,size=8m", str(disk)], check=True)
        assert_recovers(svc, sid, acknowledged, 40)
        svc.kill()


@pytest.mark.parametrize("sync", ["normal", "full"])  # full: steps commit from the thread pool, not the event loop
def test_a_read_only_database_is_a_503_until_it_is_writable_again(
    service: ServiceFactory, immutable_capable: Path, sync: str
) -> None:
    svc = service(db_path=immutable_capable / "slam.db", args=("--sync", sync))
    with httpx.Client(base_url=svc.url, timeout=10.0) as http:
        sid = new_session(http)
        for seq in range(10):
            assert post_step(http, sid, seq).json() == REFERENCE.answers[seq]
        db = Path(svc.db)
        with immutable(db, db.with_name(db.name + "-wal")):
            assert_every_write_refused(http, sid, 10)
            assert_every_write_refused(http, sid, 10)  # and again: a failure leaves no half-open transaction
    assert_recovers(svc, sid, 10, 20)


def test_a_database_locked_by_another_process_holds_up_no_other_request(service: ServiceFactory) -> None:
    """A backup or an operator's sqlite3 holding the write lock: the step waits for it, the service does not."""
    svc = service(env={"SLAM_LOCK_TIMEOUT": "0.05"})  # a request on the waiting step's session: a 503 at once
    with httpx.Client(base_url=svc.url, timeout=30.0) as http, ThreadPoolExecutor(1) as pool:
        sid, another = new_session(http), new_session(http)
        assert post_step(http, sid, 0).json() == REFERENCE.answers[0]
        with write_locked(svc.db):
            waiting = pool.submit(post_step, httpx.Client(base_url=svc.url, timeout=30.0), sid, 1)
            # the step is in the service, waiting for the lock, once its session is busy
            eventually(lambda: http.get(f"/sessions/{sid}/estimate").status_code == 503, "the step holding its session")
            # while it waits (it may wait 5 s), the service answers others
            assert http.get("/healthz").status_code == 200
            assert http.get(f"/sessions/{another}/estimate").json() == REFERENCE.estimate(0)
            assert not waiting.done(), f"the step did not wait for the lock: {waiting.result().text}"
        assert waiting.result().status_code == 200 and waiting.result().json() == REFERENCE.answers[1]
