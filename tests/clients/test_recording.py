"""Loading recorded runs for --replay."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from clients.formats import RecordingError
from clients.recording import load


def test_notebook_data_list(tmp_path: Path) -> None:
    data = [[[[0, 1.5, -2.0]], [3.0, 4.0]], [[], [-1.0, 0.5]]]
    path = tmp_path / "run.json"
    path.write_text(json.dumps(data, indent=2))
    rec = load(path)
    assert rec.steps == [
        {"measurements": [[0, 1.5, -2.0]], "motion": [3.0, 4.0]},
        {"measurements": [], "motion": [-1.0, 0.5]},
    ]
    assert rec.settings == {}


def test_json_lines_header_gives_gaussian_settings(tmp_path: Path) -> None:
    header = {"name": "t", "steps": 2, "initial_pose": [1.0, 2.0], "motion_noise": 0.1,
              "measurement_noise": 0.6}
    steps = [{"measurements": [[5, 1.0, 1.0]], "motion": [1.0, 0.0]},
             {"measurements": [], "motion": [0.0, 1.0], "motion_noise": 0.2}]
    path = tmp_path / "run.jsonl"
    path.write_text("\n".join(json.dumps(x) for x in [header, *steps]) + "\n")
    rec = load(path)
    assert rec.steps == steps
    assert rec.settings == {"noise_model": "gaussian", "motion_noise": 0.1,
                            "measurement_noise": 0.6, "initial_pose": [1.0, 2.0]}
    assert rec.name == "t"


@pytest.mark.parametrize("text, message", [
    ('{"steps": 2}\n{"measurements": [], "motion": [0, 0]}\n', "says 2 steps"),
    ('{"steps": 1}\n{"motion": [0, 0]}\n', ":2: a step must have"),
    ('{"measurements": [], "motion": [0, 0]}\n', "first line must be the header"),
    ('{"steps": 1}\nnot json\n', ":2: not JSON"),
    ('[[[], [1, 2]], [[]]]', r"data\[1\]"),
    ('[[[], [1, 2]]', "not a JSON list"),
    ('hello', ":1: hello is not a record replay reads"),
    ('42', "expected JSON lines starting with a header, a JSON list"),
])
def test_bad_files_say_where(tmp_path: Path, text: str, message: str) -> None:
    path = tmp_path / "bad"
    path.write_text(text)
    with pytest.raises(RecordingError, match=message):
        load(path)


def test_victoria_park_loads(shared_data: Path) -> None:
    rec = load(shared_data / "victoria_park_linear.jsonl")
    assert len(rec.steps) == 6968
    assert rec.settings["initial_pose"] == [0.0, 0.0]
    assert len({i for s in rec.steps for i, _, _ in s["measurements"]}) == 151
