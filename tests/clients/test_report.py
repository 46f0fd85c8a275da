"""RMSE, the report document and the print-outs."""

from __future__ import annotations

import io
import math
from typing import Any

from clients.progress import Progress
from clients.report import Associations, Result, notebook_printout, rmse, summary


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
                        "false_loop_closures", "rejected_loop_closures", "rejected_measurements",
                        "rejection_precision", "rejection_recall", "associations", "association_precision",
                        "association_recall", "landmarks_found", "landmarks_true", "sightings_aside"}
    assert doc["rejection_precision"] is None and doc["association_precision"] is None  # nothing decided


def test_rejection_is_scored_against_the_closures_made_up() -> None:
    r = result(loop_closures=[(0, 30), (5, 40), (2, 45), (9, 50)], false_loop_closures=[(5, 40), (2, 45)],
               rejected_loop_closures=[(5, 40), (9, 50), (1, 60)], rejected_measurements=[(3, "2")])
    assert r.rejection == (1 / 3, 1 / 2)  # 1 of the 3 rejected is made up; 1 of the 2 made up is rejected
    doc = r.to_json()
    assert (doc["rejection_precision"], doc["rejection_recall"]) == (1 / 3, 1 / 2)
    assert "outliers: 3 loop closures rejected (1 of the 2 made up): precision 0.333, recall 0.500; " \
           "1 sightings rejected" in summary(r, brief=True)
    assert result(rejected_loop_closures=[], false_loop_closures=[(5, 40)]).rejection == (None, 0.0)


def brute_force_pairs(truth: list[str], given: list[str | None]) -> tuple[float, float]:
    """Precision and recall over every pair of sightings, counted one pair at a time."""
    pairs = [(a, b) for a in range(len(truth)) for b in range(a)]
    same = {p for p in pairs if truth[p[0]] == truth[p[1]]}
    made = {p for p in pairs if given[p[0]] is not None and given[p[0]] == given[p[1]]}
    return len(same & made) / len(made), len(same & made) / len(same)


def test_associations_are_scored_over_pairs_of_sightings() -> None:
    truth = [["1", "2"], ["1", "3"], ["2", "1", "3"], ["3"]]
    given: list[list[str | None]] = [["~0.0", "~0.1"], ["~0.0", "~1.1"], ["~0.1", "~0.1", None], ["~1.1"]]
    a = Associations(truth, given)
    flat_truth = [t for ts in truth for t in ts]
    flat_given = [g for gs in given for g in gs]
    assert (a.precision, a.recall) == brute_force_pairs(flat_truth, flat_given) == (3 / 5, 3 / 7)
    assert (a.found, a.true, a.aside) == (3, 3, 1)
    assert a.maker() == {"~0.0": "1", "~0.1": "2", "~1.1": "3"}  # ~0.1: two of "2", one of "1"
    r = result(estimated_landmarks={"~0.0": (1.0, 2.0), "~0.1": (3.0, 4.0)}, associations=a,
               true_landmarks={"1": (1.0, 1.0), "2": (3.0, 4.0)})
    assert r.landmark_rmse == math.sqrt(1 / 2)  # each found landmark against the one most of its sightings are
    text = summary(r)
    assert "associations (pairs of sightings, against the ids left out): precision 0.600, recall 0.429; " \
           "landmarks found 3 (true 3), 1 sightings kept aside" in text
    assert any(line.split()[:2] == ["~0.1", "(2)"] and line.endswith("0.000") for line in text.splitlines())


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
