"""What a run reconstructed, next to the truth when there is one: numbers and print-outs.

RMSE here is the root of the mean *squared distance* (x and y error together) over
the poses, or over the landmarks both the truth and the estimate have; a heading,
where poses have one, is not part of it. For SE(2) the pose RMSE is the absolute
trajectory error (ATE) over every pose, without an alignment: the prior holds pose
0 at the true start, so the estimate is already in the truth's frame.
"""

from __future__ import annotations

import math
from collections import Counter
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


def ratio(part: int, whole: int) -> float | None:
    return part / whole if whole else None


def rejection(rejected: Sequence[tuple[int, int]], false: Sequence[tuple[int, int]]) -> tuple[float | None, ...]:
    """(precision, recall) of the rejected loop closures against the false ones: |R ∩ F| / |R|, |R ∩ F| / |F|
    (None where the set divided by is empty)."""
    hits = len(set(rejected) & set(false))
    return ratio(hits, len(set(rejected))), ratio(hits, len(set(false)))


def _pairs(n: int) -> int:
    return n * (n - 1) // 2


@dataclass(frozen=True)
class Associations:
    """Each sighting's id as the truth (or a recording) had it, beside the id the service gave it (None: kept
    aside), step by step.

    Scored over pairs of sightings, as in the association literature: a pair is *same* when both sightings are
    of one landmark. Precision is the share of the pairs the service made same that are same in the truth,
    recall the share of the truly same pairs it made same (a sighting kept aside is paired with none)."""

    truth: Sequence[Sequence[str]]
    given: Sequence[Sequence[str | None]]

    def _flat(self) -> list[tuple[str, str | None]]:
        return [(t, g) for ts, gs in zip(self.truth, self.given, strict=True) for t, g in zip(ts, gs, strict=True)]

    @property
    def precision(self) -> float | None:
        both = Counter((t, g) for t, g in self._flat() if g is not None)
        made = Counter(g for _, g in self._flat() if g is not None)
        return ratio(sum(map(_pairs, both.values())), sum(map(_pairs, made.values())))

    @property
    def recall(self) -> float | None:
        both = Counter((t, g) for t, g in self._flat() if g is not None)
        true = Counter(t for t, _ in self._flat())
        return ratio(sum(map(_pairs, both.values())), sum(map(_pairs, true.values())))

    @property
    def found(self) -> int:
        """Landmarks the sightings were given."""
        return len({g for _, g in self._flat() if g is not None})

    @property
    def true(self) -> int:
        """Landmarks the sightings were of."""
        return len({t for t, _ in self._flat()})

    @property
    def aside(self) -> int:
        """Sightings kept aside."""
        return sum(g is None for _, g in self._flat())

    def maker(self) -> dict[str, str]:
        """Each landmark found, as the true landmark most of its sightings are of (ties: the first seen)."""
        votes: dict[str, Counter[str]] = {}
        for t, g in self._flat():
            if g is not None:
                votes.setdefault(g, Counter())[t] += 1
        return {g: count.most_common(1)[0][0] for g, count in votes.items()}


@dataclass(frozen=True)
class Result:
    session: str
    estimated_poses: Sequence[Pose]
    estimated_landmarks: dict[str, Point]
    true_poses: Sequence[Pose] | None = None  # None when replaying without ground truth
    true_landmarks: dict[str, Point] | None = None
    loop_closures: Sequence[tuple[int, int]] = field(default_factory=list)  # (j, k) pose pairs, SE(2)
    false_loop_closures: Sequence[tuple[int, int]] | None = None  # those a simulation made up
    # the service's outlier decisions at the end; None where the session decides none
    rejected_loop_closures: Sequence[tuple[int, int]] | None = None
    rejected_measurements: Sequence[tuple[int, str]] | None = None
    associations: Associations | None = None  # --unknown-ids: the ids dropped, and those the service gave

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

    def true_of(self) -> dict[str, str]:
        """Each estimated landmark's true id: its own, or with ``associations`` the one most of its sightings
        are of (so a duplicate is compared with the landmark it duplicates)."""
        if self.associations is not None:
            return self.associations.maker()
        return {i: i for i in self.estimated_landmarks}

    @property
    def landmark_rmse(self) -> float | None:
        if self.true_landmarks is None:
            return None
        truth, estimated = self.true_landmarks, self.estimated_landmarks
        pairs = [(t, e) for e, t in self.true_of().items() if t in truth and e in estimated]
        return rmse([truth[t] for t, _ in pairs], [estimated[e] for _, e in pairs])

    @property
    def rejection(self) -> tuple[float | None, ...] | None:
        """(precision, recall) of the rejected loop closures against those made up; None without both."""
        if self.rejected_loop_closures is None or self.false_loop_closures is None:
            return None
        return rejection(self.rejected_loop_closures, self.false_loop_closures)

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
            "rejected_loop_closures": self.rejected_loop_closures,
            "rejected_measurements": self.rejected_measurements,
            "rejection_precision": None if self.rejection is None else self.rejection[0],
            "rejection_recall": None if self.rejection is None else self.rejection[1],
            **self._associations_json(),
        }

    def _associations_json(self) -> dict[str, Any]:
        a = self.associations
        if a is None:
            return dict.fromkeys(("associations", "association_precision", "association_recall", "landmarks_found",
                                  "landmarks_true", "sightings_aside"))
        return {"associations": a.given, "association_precision": a.precision, "association_recall": a.recall,
                "landmarks_found": a.found, "landmarks_true": a.true, "sightings_aside": a.aside}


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
    if result.associations is None:
        lines = [(ident, truth.get(ident), result.estimated_landmarks.get(ident)) for ident in result.landmark_ids()]
    else:  # each landmark found beside the true one most of its sightings are of
        true_of = result.true_of()
        found = sorted(result.estimated_landmarks, key=lambda ident: id_order(true_of.get(ident) or ident))
        lines = [(f"{ident} ({true_of[ident]})" if ident in true_of else ident, truth.get(true_of.get(ident, "")),
                  result.estimated_landmarks[ident]) for ident in found]
    for label, true, est in lines:
        error = f"{math.dist(true, est):.3f}" if true is not None and est is not None else "-"
        rows.append(f"{label:>10}  {_pair(true):>18}  {_pair(est):>18}  {error:>7}")
    return [*rows, ""]


def _share(value: float | None) -> str:
    return "-" if value is None else f"{value:.3f}"


def _decisions(result: Result) -> list[str]:
    """What the service decided: the outliers it rejected, the landmarks it gave sightings without ids."""
    rows = []
    if result.rejected_loop_closures is not None:
        rejected, sightings = result.rejected_loop_closures, result.rejected_measurements or ()
        line = f"outliers: {len(rejected)} loop closures rejected"
        if result.rejection is not None and result.false_loop_closures is not None:
            precision, recall = result.rejection
            line += (f" ({len(set(rejected) & set(result.false_loop_closures))} of the "
                     f"{len(result.false_loop_closures)} made up): precision {_share(precision)}, "
                     f"recall {_share(recall)}")
        rows.append(f"{line}; {len(sightings)} sightings rejected")
    a = result.associations
    if a is not None:
        rows.append(f"associations (pairs of sightings, against the ids left out): precision {_share(a.precision)}, "
                    f"recall {_share(a.recall)}; landmarks found {a.found} (true {a.true}), {a.aside} sightings "
                    "kept aside")
    return rows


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
    rows += _decisions(result)
    if result.pose_rmse is not None and result.has_headings:
        rows.append(f"trajectory RMSE (ATE) {result.pose_rmse:.3f} over {len(result.estimated_poses)} poses "
                    f"({ATE_NOTE}), landmark RMSE {result.landmark_rmse:.3f}")
    elif result.pose_rmse is not None:
        rows.append(f"pose RMSE {result.pose_rmse:.3f}, landmark RMSE {result.landmark_rmse:.3f}")
    text = "\n".join(rows)
    return text if brief else text + "\n" + notebook_printout(result)
