"""What a run reconstructed, next to the truth when there is one: numbers and print-outs.

RMSE here is the root of the mean *squared distance* (x and y error together) over
the poses, or over the landmarks both the truth and the estimate have; a heading,
where poses have one, is not part of it. For SE(2) the pose RMSE is the absolute
trajectory error (ATE) over every pose, without an alignment: the prior holds pose
0 at the true start, so the estimate is already in the truth's frame.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

Point = tuple[float, float]
Pose = Sequence[float]  # [x, y] (point model) or [x, y, θ] (SE(2))

ATE_NOTE = "no alignment: pose 0 is held at the true start by the prior"


def rmse(truth: Iterable[Pose], estimate: Iterable[Pose]) -> float:
    """sqrt(mean |t_i - e_i|²) over the positions (x, y) of paired poses or points."""
    squared = [(t[0] - e[0]) ** 2 + (t[1] - e[1]) ** 2 for t, e in zip(truth, estimate, strict=True)]
    return math.sqrt(sum(squared) / len(squared)) if squared else math.nan


def id_order(ident: str) -> tuple[int, int | str]:
    """Numeric ids in numeric order ("2" before "10"), then the others by name."""
    return (0, int(ident)) if ident.lstrip("-").isdigit() else (1, ident)


@dataclass(frozen=True)
class Result:
    session: str
    estimated_poses: Sequence[Pose]
    estimated_landmarks: dict[str, Point]
    true_poses: Sequence[Pose] | None = None  # None when replaying without ground truth
    true_landmarks: dict[str, Point] | None = None
    loop_closures: Sequence[tuple[int, int]] = field(default_factory=list)  # (j, k) pose pairs, SE(2)
    false_loop_closures: Sequence[tuple[int, int]] | None = None  # those a simulation made up

    @property
    def has_headings(self) -> bool:
        return bool(self.estimated_poses) and len(self.estimated_poses[0]) == 3

    def landmark_ids(self) -> list[str]:
        ids = set(self.estimated_landmarks) | set(self.true_landmarks or {})
        return sorted(ids, key=id_order)

    @property
    def pose_rmse(self) -> float | None:
        if self.true_poses is None:
            return None
        return rmse(self.true_poses, self.estimated_poses)

    @property
    def landmark_rmse(self) -> float | None:
        if self.true_landmarks is None:
            return None
        both = [i for i in self.landmark_ids() if i in self.true_landmarks and i in self.estimated_landmarks]
        return rmse([self.true_landmarks[i] for i in both], [self.estimated_landmarks[i] for i in both])

    def to_json(self) -> dict[str, Any]:
        """The ``--report`` document; ground-truth fields are null without ground truth."""
        return {
            "session": self.session,
            "true_poses": self.true_poses,
            "estimated_poses": self.estimated_poses,
            "true_landmarks": self.true_landmarks,
            "estimated_landmarks": self.estimated_landmarks,
            "pose_rmse": self.pose_rmse,
            "landmark_rmse": self.landmark_rmse,
            "loop_closures": self.loop_closures,
            "false_loop_closures": self.false_loop_closures,
        }


def _pair(point: Pose | None) -> str:
    return "[" + ", ".join(f"{v:.3f}" for v in point) + "]" if point is not None else "-"


def notebook_printout(result: Result) -> str:
    """The notebook's ``print_all``: every pose, then every landmark, pairs to 3 decimals."""
    lines = ["", "Estimated Poses:"]
    lines += [_pair(p) for p in result.estimated_poses]
    lines += ["", "Estimated Landmarks:"]
    lines += [_pair(result.estimated_landmarks[i]) for i in result.landmark_ids() if i in result.estimated_landmarks]
    return "\n".join(lines)


def _landmark_table(result: Result) -> list[str]:
    """One row per landmark: true and estimated side by side, when there is a truth."""
    truth = result.true_landmarks
    if truth is None:
        rows = [f"{'landmark':>10}  {'estimated':>18}"]
        return rows + [f"{i:>10}  {_pair(result.estimated_landmarks[i]):>18}" for i in result.landmark_ids()] + [""]
    rows = [f"{'landmark':>10}  {'true':>18}  {'estimated':>18}  {'error':>7}"]
    for ident in result.landmark_ids():
        true, est = truth.get(ident), result.estimated_landmarks.get(ident)
        error = f"{math.dist(true, est):.3f}" if true is not None and est is not None else "-"
        rows.append(f"{ident:>10}  {_pair(true):>18}  {_pair(est):>18}  {error:>7}")
    return [*rows, ""]


def summary(result: Result, *, brief: bool = False) -> str:
    """Landmarks true vs estimated, the final pose, the RMSEs; then the notebook's print-out.

    ``brief``: only the counts, the final pose and the RMSEs (a few lines however long the run)."""
    rows = [
        f"session {result.session}: {len(result.estimated_poses)} poses, {len(result.estimated_landmarks)} landmarks",
        "",
    ]
    if not brief:
        rows += _landmark_table(result)
    final_true = result.true_poses[-1] if result.true_poses else None
    rows.append(f"final pose: estimated {_pair(result.estimated_poses[-1])}"
                + (f", true {_pair(final_true)}" if final_true is not None else ""))
    if result.loop_closures or result.false_loop_closures:
        made_up = f" ({len(result.false_loop_closures)} of them made up)" if result.false_loop_closures else ""
        rows.append(f"loop closures: {len(result.loop_closures)}{made_up}")
    if result.pose_rmse is not None and result.has_headings:
        rows.append(f"trajectory RMSE (ATE) {result.pose_rmse:.3f} over {len(result.estimated_poses)} poses "
                    f"({ATE_NOTE}), landmark RMSE {result.landmark_rmse:.3f}")
    elif result.pose_rmse is not None:
        rows.append(f"pose RMSE {result.pose_rmse:.3f}, landmark RMSE {result.landmark_rmse:.3f}")
    text = "\n".join(rows)
    return text if brief else text + "\n" + notebook_printout(result)
