"""``slam-drive --unknown-ids`` end to end: every sighting sent without its id, scored against the ids left out.

The scores are recomputed here, pair by pair, from the ids the simulated robot (or the recording) had and the
ids the service answered, as the report gives them.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from clients.drive import session_name, simulated
from tests.conftest import ServiceFactory

from .test_drive_se2 import args, drive


def pairwise(truth: list[str], given: list[str | None]) -> tuple[float, float]:
    """Precision and recall over every pair of sightings, one pair at a time."""
    pairs = [(a, b) for a in range(len(truth)) for b in range(a)]
    same = {p for p in pairs if truth[p[0]] == truth[p[1]]}
    made = {p for p in pairs if given[p[0]] is not None and given[p[0]] == given[p[1]]}
    return len(same & made) / len(made), len(same & made) / len(same)


def true_ids(steps: list[dict[str, Any]]) -> list[str]:
    return [str(m[0]) for step in steps for m in step["measurements"]]


def check_scores(r: dict[str, Any], truth: list[str]) -> None:
    given = [g for step in r["associations"] for g in step]
    assert len(given) == len(truth)
    assert (r["association_precision"], r["association_recall"]) == pytest.approx(pairwise(truth, given))
    assert r["landmarks_found"] == len({g for g in given if g is not None})
    assert r["landmarks_true"] == len(set(truth)) and r["sightings_aside"] == given.count(None)


POINT = ("--steps", "40", "--landmarks", "12", "--seed", "2")


def test_the_point_robot_without_ids_is_scored_against_its_own_ids(service: ServiceFactory, tmp_path: Path) -> None:
    url = service().url
    truth = true_ids(simulated(args(*POINT)).steps)
    runs = {}
    for name, extra in (("known", []), ("posted", ["--unknown-ids"]), ("streamed", ["--unknown-ids", "--stream"])):
        path = tmp_path / f"{name}.json"
        code, out, err = drive("--url", url, *POINT, "--quiet", "--report", str(path), *extra)
        assert code == 0, err
        runs[name] = json.loads(path.read_text())
        if extra:
            check_scores(runs[name], truth)
            assert "associations (pairs of sightings, against the ids left out): precision" in out
    assert runs["posted"]["associations"] == runs["streamed"]["associations"]  # the same decisions either way
    unknown = runs["posted"]
    assert all(g is None or g.startswith("~") for step in unknown["associations"] for g in step)  # the service's
    assert unknown["association_precision"] == 1.0 and unknown["association_recall"] > 0.9
    assert abs(unknown["landmarks_found"] - unknown["landmarks_true"]) <= 2
    assert unknown["pose_rmse"] < 2 * runs["known"]["pose_rmse"] + 1.0  # metres, world of 100
    assert runs["known"]["associations"] is None  # not asked for


def test_a_replay_without_ids_is_scored_against_the_file_s_ids(service: ServiceFactory, tmp_path: Path) -> None:
    plan = simulated(args(*POINT))
    path = tmp_path / "run.jsonl"
    header = {**plan.settings, "name": "a recorded point run"}
    path.write_text("".join(json.dumps(line) + "\n" for line in [header, *plan.steps]))
    report = tmp_path / "r.json"
    code, _, err = drive("--url", service().url, "--replay", str(path), "--unknown-ids", "--quiet",
                           "--report", str(report))
    assert code == 0, err
    r = json.loads(report.read_text())
    check_scores(r, true_ids(plan.steps))
    assert r["true_landmarks"] is None and r["landmark_rmse"] is None  # a recording has no truth but its ids


def test_the_se2_robot_without_ids_is_scored_against_its_own_ids(service: ServiceFactory, tmp_path: Path) -> None:
    flags = ("--model", "se2", "--steps", "150", "--landmarks", "20", "--seed", "4")
    truth = true_ids(simulated(args(*flags)).steps)
    path = tmp_path / "r.json"
    code, _, err = drive("--url", service().url, *flags, "--unknown-ids", "--quiet", "--report", str(path))
    assert code == 0, err
    r = json.loads(path.read_text())
    check_scores(r, truth)
    assert all(g is None or g.startswith("~") for step in r["associations"] for g in step)
    assert r["association_precision"] > 0.9 and r["association_recall"] > 0.8
    assert np.isfinite(r["pose_rmse"])


def test_a_run_without_ids_is_named_so() -> None:
    assert session_name(args("--unknown-ids")) == "slam-drive point seed 0 --unknown-ids"
    assert session_name(args("--model", "se2", "--false-loop-closures", "0.1", "--robust", "tls:0.999")) == \
        "slam-drive se2 seed 0 --false-loop-closures 0.1 --robust tls:0.999"
