"""Pose-graph files (g2o, TORO, GTSAM's victoria_park.txt) read as SE(2) steps.

The standard files are checked against the JSON lines of data/se2, which
were made from the same files by GTSAM's own load2D; the small files here against
poses composed with 3x3 matrices."""

from __future__ import annotations

import importlib.util
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from clients.formats import RecordingError, load_pose_graph
from clients.recording import load

from .se2_reference import relative


def gtsam_data() -> Path:
    spec = importlib.util.find_spec("gtsam")
    if spec is None or spec.origin is None:
        pytest.skip("gtsam (the bench extra) is not installed: its data files come with it")
    return Path(spec.origin).parent / "Data"


def jsonl(path: Path) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    header, *steps = (json.loads(line) for line in path.read_text().splitlines())
    return header, steps


def assert_same_steps(ours: list[dict[str, Any]], theirs: list[dict[str, Any]]) -> None:
    assert len(ours) == len(theirs)
    for k, (a, b) in enumerate(zip(ours, theirs, strict=False)):
        np.testing.assert_allclose(a["motion"], b["motion"], rtol=0, atol=1e-9, err_msg=f"step {k}")
        for key in ("measurements", "loop_closures"):
            assert [m[0] for m in a[key]] == [m[0] for m in b[key]], f"step {k} {key}"
            if a[key]:
                np.testing.assert_allclose([m[1:] for m in a[key]], [m[1:] for m in b[key]],
                                           rtol=0, atol=1e-9, err_msg=f"step {k} {key}")


@pytest.mark.parametrize("source, recorded", [
    ("w100.graph", "w100"), ("example.graph", "example"), ("victoria_park.txt", "victoria_park"),
    ("w10000.graph", "w10000"),
])
def test_gtsam_files_give_the_steps_gtsam_read(shared_data: Path, source: str, recorded: Any) -> None:
    rec = load(gtsam_data() / source)
    header, steps = jsonl(shared_data / "se2" / f"{recorded}.jsonl")
    assert_same_steps(rec.steps, steps)
    assert set(rec.settings) == {k for k in header if k in rec.settings}
    for key, value in rec.settings.items():
        assert value == pytest.approx(header[key], rel=1e-12) if key != "model" else value == "se2"
    dropped = header["dropped_at_last_pose"]
    for what, count in (("loop closure", dropped["loop_closures"]), ("sighting", dropped["measurements"])):
        assert any(note.startswith(f"{count} {what}") for note in rec.notes) == (count > 0)


TRUTH = [(0.0, 0.0, 0.0), (1.0, 0.2, 0.3), (1.8, 1.1, 1.2), (1.0, 2.0, 2.9), (0.1, 1.0, -2.5)]


def edge(tag: str, a: int, b: int, noise: str) -> str:
    return f"{tag} {a} {b} " + " ".join(repr(v) for v in relative(TRUTH[a], TRUTH[b])) + " " + noise


def test_edges_either_way_read_as_motion_and_loop_closures_from_older_to_newer(tmp_path: Path) -> None:
    info = "100 0 0 400 0 2500"  # g2o: I11 I12 I13 I22 I23 I33 -> sigmas 0.1, 0.05, 0.02
    lines = ["VERTEX_SE2 0 0 0 0", edge("EDGE_SE2", 0, 1, info), edge("EDGE_SE2", 2, 1, info),
             edge("EDGE_SE2", 2, 3, info), edge("EDGE_SE2", 0, 3, info),  # a loop closure, stored old -> new
             edge("EDGE_SE2", 3, 4, info), edge("EDGE_SE2", 3, 1, info)]  # and one stored new -> old
    path = tmp_path / "g.g2o"
    path.write_text("\n".join(lines) + "\n")
    rec = load(path)
    assert len(rec.steps) == 4
    for k, step in enumerate(rec.steps):
        np.testing.assert_allclose(step["motion"], relative(TRUTH[k], TRUTH[k + 1]), atol=1e-12)
    assert [lc[0] for lc in rec.steps[3]["loop_closures"]] == [0, 1]
    for lc in rec.steps[3]["loop_closures"]:
        np.testing.assert_allclose(lc[1:], relative(TRUTH[lc[0]], TRUTH[3]), atol=1e-12)
    assert rec.settings["motion_noise"] == pytest.approx([0.1, 0.05, 0.02])
    assert rec.settings["loop_closure_noise"] == pytest.approx([0.1, 0.05, 0.02])
    assert rec.settings["initial_pose"] == [0.0, 0.0, 0.0] and rec.notes == ()


def test_toro_information_order_and_covariances_and_notes(tmp_path: Path) -> None:
    # TORO: I11 I12 I22 I33 I13 I23; a non-zero I12 is dropped, with a note
    toro = "\n".join([edge("EDGE2", 1, 0, "100 5 400 2500 0 0"), edge("EDGE2", 2, 1, "100 0 400 2500 0 0"),
                      edge("EDGE2", 3, 2, "4 0 4 4 0 0")])
    graph = load_pose_graph(toro, "t.graph")
    assert graph.settings["motion_noise"] == pytest.approx([0.1, 0.05, 0.02])
    assert any("not diagonal" in n for n in graph.notes)
    assert any("1 of 3 odometry edges have other sigmas" in n for n in graph.notes)
    # GTSAM's ODOMETRY lines carry a covariance (g2o order); LANDMARK x, y becomes range and bearing
    odometry = "\n".join([edge("ODOMETRY", 0, 1, "0.0001 0 0 4e-06 0 4e-06"), "LANDMARK 0 7 3.0 -4.0 0.4 0 0.4",
                          edge("ODOMETRY", 1, 2, "0.0001 0 0 4e-06 0 4e-06")])
    graph = load_pose_graph(odometry, "vp.txt")
    assert graph.settings["motion_noise"] == pytest.approx([0.01, 0.002, 0.002])
    assert graph.settings["measurement_noise"] == pytest.approx([math.sqrt(0.4), 0.2])
    assert graph.steps[0]["measurements"] == [[7, 5.0, math.atan2(-4.0, 3.0)]]


def test_bearing_range_records_are_wrapped_and_sparse_ids_renumbered(tmp_path: Path) -> None:
    text = "\n".join([edge("EDGE2", 0, 1, "1 0 1 1 0 0").replace(" 1 ", " 10 ", 1),
                      "BR 10 3 4.0 2.5 0.03 0.1",
                      edge("EDGE2", 1, 2, "1 0 1 1 0 0").replace("EDGE2 1 2", "EDGE2 10 20")])
    graph = load_pose_graph(text, "br.graph")
    assert len(graph.steps) == 2  # poses 0, 10, 20 -> 0, 1, 2
    assert graph.steps[1]["measurements"] == [[3, 2.5, pytest.approx(4.0 - 2 * math.pi)]]
    assert graph.settings["measurement_noise"] == [0.1, 0.03]


@pytest.mark.parametrize("text, says", [
    ("EDGE_SE2 0 1 1 0 0 1 0 0 1 0\n", ":1: EDGE_SE2 takes i j dx dy dtheta and 6 noise values (11 numbers), got 10"),
    ("EDGE_SE2 0 1 1 0 0 1 0 0 1 0 1\nEDGE_SE2 1 2 1 0 x 1 0 0 1 0 1\n", ":2: EDGE_SE2 takes"),
    ("EDGE2 0 1 1 0 nan 1 0 1 1 0 0\n", ":1: EDGE2 takes non-negative ids and finite numbers"),
    ("EDGE2 0 0 1 0 0 1 0 1 1 0 0\n", ":1: EDGE2 joins pose 0 to itself"),
    ("EDGE2 0 1 1 0 0 1 0 0 1 0 0\n", ":1: EDGE2's information matrix needs a positive diagonal"),
    ("EDGE_SE2 0 1 1 0 0 1 0 0 1 0 1\nEDGE_SE3:QUAT 0 1\n", ":2: EDGE_SE3:QUAT is not a record replay reads"),
    ("EDGE2 0 1 1 0 0 1 0 1 1 0 0\nEDGE2 2 3 1 0 0 1 0 1 1 0 0\n", "no edge joins poses 1 and 2"),
    ("VERTEX2 0 0 0 0\n", "no EDGE_SE2, EDGE2 or ODOMETRY line"),
    ("BR 0 1 0.1 -2 0.1 0.1\n", ":1: BR needs a positive range"),
    ("BR 0 1 0.1 0 0.1 0.1\n", ":1: BR needs a positive range"),
    ("LANDMARK 0 1 0 0 1 0 1\n", ":1: LANDMARK at (0, 0)"),
])
def test_malformed_files_name_the_line(tmp_path: Path, text: str, says: str) -> None:
    path = tmp_path / "bad.g2o"
    path.write_text(text)
    with pytest.raises(RecordingError, match=f"^{path}.*" + says.replace("(", r"\(").replace(")", r"\)")):
        load(path)
