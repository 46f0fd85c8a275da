"""A database made by the code before resolved steps (commit fa37369) opens, migrates and replays unchanged.

The old code itself writes the database, in a process of its own, from a copy of
its tree taken out of git: the schema and the rows are what it made, not what a
test remembers of it.
"""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path
from typing import Any

import pytest

from slam_service.engine import parse_settings
from slam_service.sessions import Registry
from slam_service.store import StoredStep, open_store

ROOT = Path(__file__).resolve().parents[2]
BEFORE = "fa37369"  # the last commit whose steps had no resolved column
POINT = {"world_size": 100.0, "motion_noise": 2.0, "measurement_noise": 2.0}
SE2 = {"model": "se2", "motion_noise": [0.1, 0.1, 0.02], "measurement_noise": [0.5, 0.05]}
# Sightings, re-sightings, and for SE(2) a loop closure back to pose 0.
POINT_STEPS = [{"measurements": [[i % 3, 10.0 - i, 5.0 + i], ["x", 1.0, -2.0]], "motion": [1.5, -0.5]}
               for i in range(8)]
SE2_STEPS = [{"measurements": [["a", 4.0 - 0.3 * i, 0.2 * i]], "motion": [1.0, 0.0, 0.5],
              "loop_closures": [[0, 0.1, -0.1, 0.05]] if i == 6 else []} for i in range(8)]

OLD = textwrap.dedent(
    """
    import json, sys
    from slam_service.engine import parse_settings
    from slam_service.sessions import Registry
    from slam_service.store import open_store

    target, sessions = sys.argv[1], json.loads(sys.stdin.read())
    store = open_store(target)
    registry, made = Registry(store), []
    for settings, steps in sessions:
        live = registry.create(parse_settings(settings))
        answers = [live.step(seq, live.parse_step(raw), include_poses=True) for seq, raw in enumerate(steps)]
        made.append({"id": live.id, "poses": [a.poses.tolist() for a in answers],
                     "landmarks": [a.landmarks for a in answers],
                     "bodies": store.load_steps(live.id)})
    store.close()
    print(json.dumps(made))
    """
)


def made_by_the_old_code(target: str, tmp_path: Path, sessions: list[Any]) -> list[dict[str, Any]]:
    tree = tmp_path / BEFORE
    tree.mkdir()
    archive = subprocess.run(["git", "-C", str(ROOT), "archive", BEFORE, "slam_service"], capture_output=True)
    if archive.returncode != 0:
        pytest.skip(f"commit {BEFORE} is not in this clone: {archive.stderr.decode().strip()}")
    subprocess.run(["tar", "-x", "-C", str(tree)], input=archive.stdout, check=True)
    old = subprocess.run([sys.executable, "-c", OLD, target], input=json.dumps(sessions), capture_output=True,
                         text=True, cwd=tree, env={"PYTHONPATH": str(tree), "PATH": "/usr/bin:/bin"}, timeout=120)
    assert old.returncode == 0, old.stderr
    return json.loads(old.stdout)


def test_a_database_of_the_old_code_opens_and_every_session_replays_to_the_very_floats(
    target: str, tmp_path: Path
) -> None:
    sessions = [(POINT, POINT_STEPS), (SE2, SE2_STEPS)]
    made = made_by_the_old_code(target, tmp_path, sessions)
    store = open_store(target)  # migrates: the resolved column, NULL for every old step
    try:
        registry = Registry(store)
        for (settings, steps), old in zip(sessions, made, strict=True):
            assert store.load_steps(old["id"]) == [StoredStep(body, None) for body in old["bodies"]]
            live = registry.get(old["id"])
            estimate = live.estimate()
            assert estimate.poses.tolist() == old["poses"][-1]  # bit for bit: replayed as the old code applied
            model = parse_settings(settings)
            for seq in (0, len(steps) - 1):  # retries, compared with what the old code stored as sent
                retry = live.step(seq, model.parse_step(steps[seq]), include_poses=True)
                assert retry.poses is not None and retry.landmarks is not None
                landmarks = {i: list(xy) for i, xy in retry.landmarks.items()}  # as JSON carried the old answer
                assert retry.poses.tolist() == old["poses"][seq] and landmarks == old["landmarks"][seq]
            live.step(len(steps), model.parse_step(steps[0]))  # and the session takes new steps
            assert store.get_step(old["id"], len(steps)) == StoredStep(model.parse_step(steps[0]).to_json(), None)
    finally:
        store.close()
    open_store(target).close()  # a migrated database opens again as it is
