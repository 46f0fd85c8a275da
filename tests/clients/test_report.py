"""RMSE, the report document and the print-outs."""

from __future__ import annotations

import io
import math
from typing import Any

from clients.progress import Progress
from clients.report import Result, notebook_printout, rmse, summary


def result(**kwargs: Any) -> Result:
    base = {
        "session": "s1",
        "estimated_poses": [(50.0, 50.0), (53.0, 54.0)],
        "estimated_landmarks": {"10": (1.0, 2.0), "2": (3.0, 4.0)},
        "true_poses": [(50.0, 50.0), (50.0, 50.0)],
        "true_landmarks": {"2": (3.0, 4.0), "10": (1.0, 1.0)},
    }
    return Result(**{**base, **kwargs})


def test_rmse_is_root_mean_squared_distance() -> None:
    assert rmse([(0, 0), (0, 0)], [(3, 4), (0, 0)]) == math.sqrt(25 / 2)
    assert math.isnan(rmse([], []))


def test_result_rmses_and_json() -> None:
    r = result()
    assert r.pose_rmse == math.sqrt(25 / 2)
    assert r.landmark_rmse == math.sqrt(1 / 2)
    doc = r.to_json()
    assert doc["session"] == "s1" and doc["pose_rmse"] == r.pose_rmse
    assert set(doc) == {"session", "true_poses", "estimated_poses", "true_landmarks",
                        "estimated_landmarks", "pose_rmse", "landmark_rmse", "loop_closures",
                        "false_loop_closures"}


def test_without_ground_truth_only_estimates() -> None:
    r = result(true_poses=None, true_landmarks=None)
    assert r.pose_rmse is None and r.landmark_rmse is None
    assert "RMSE" not in summary(r)


def test_notebook_printout_pairs_to_three_decimals_in_id_order() -> None:
    text = notebook_printout(result(estimated_poses=[(50.0, 50.0), (1.23456, -7.0)]))
    assert text.splitlines() == ["", "Estimated Poses:", "[50.000, 50.000]", "[1.235, -7.000]",
                                 "", "Estimated Landmarks:", "[3.000, 4.000]", "[1.000, 2.000]"]


def test_summary_shows_true_and_estimated_side_by_side() -> None:
    lines = summary(result()).splitlines()
    row = next(line for line in lines if line.split()[:1] == ["10"])
    assert "[1.000, 1.000]" in row and "[1.000, 2.000]" in row and row.endswith("1.000")
    assert any(line.startswith("final pose: estimated [53.000, 54.000], true [50.000, 50.000]")
               for line in lines)


def test_progress_draws_only_when_the_line_changes() -> None:
    out = io.StringIO()
    bar = Progress(1000, out, width=10)
    for _ in range(1000):
        bar.advance()
    bar.finish()
    drawn = out.getvalue().split("\r")[1:]
    assert len(drawn) == 100  # once per percent, not once per step
    assert drawn[-1].strip() == "steps 1000/1000 [##########] 100%"
    assert out.getvalue().endswith("\n")


def test_brief_summary_is_the_counts_final_pose_and_rmses_only() -> None:
    lines = summary(result(), brief=True).splitlines()
    assert lines == ["session s1: 2 poses, 2 landmarks", "",
                     "final pose: estimated [53.000, 54.000], true [50.000, 50.000]",
                     f"pose RMSE {math.sqrt(25 / 2):.3f}, landmark RMSE {math.sqrt(1 / 2):.3f}"]
