"""What the sessions answer: a step's result, an estimate, a listing; each built from an engine as it is."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from ..engine import SLAM
from ..engine.interface import Outliers, Resolved
from ..store import SessionRecord

Landmarks = Literal["all", "sighted", "none"]  # which landmarks an answer to new steps carries


@dataclass(frozen=True)
class Covariance:
    """Exact (point) or linearized (SE(2)) marginals: the newest pose's and each landmark's."""

    pose: np.ndarray
    landmarks: dict[str, np.ndarray]


@dataclass(frozen=True)
class Estimate:
    steps: int
    poses: np.ndarray  # (steps + 1, 2) or (steps + 1, 3)
    landmarks: dict[str, tuple[float, float]] | None  # None: not asked for
    loop_closures: list[tuple[int, int]]
    covariance: Covariance | None = None  # only when asked for
    outliers: Outliers | None = None  # None: the session decides no outliers


@dataclass(frozen=True)
class StepResult:
    seq: int
    pose: tuple[float, ...]
    landmarks: dict[str, tuple[float, float]] | None  # None: not asked for
    poses: np.ndarray | None  # only when asked for
    associations: tuple[str | None, ...] | None = None  # the ids resolve gave its sightings; None: all named
    rejected: Outliers | None = None  # its own factors judged outliers once it was applied; None: none decided


@dataclass(frozen=True)
class Listed:
    """A session as listed: its record and its model's canonical settings."""

    record: SessionRecord
    settings: dict[str, Any]


@dataclass(frozen=True)
class Counts:
    steps: int
    landmarks: int


def _landmarks(slam: SLAM, which: Landmarks, steps: Sequence[Resolved[Any]]) -> dict[str, tuple[float, float]] | None:
    if which == "none":
        return None
    if which == "all":
        return slam.landmarks()
    return slam.landmarks(sorted(set().union(*(step.landmarks for step in steps))))


def step_result(
    slam: SLAM, pose: tuple[float, ...], seq: int, step: Resolved[Any], which: Landmarks, poses: bool,
    rejected: Outliers | None = None,
) -> StepResult:
    """The answer to step ``seq`` once ``slam`` has applied it (and nothing after it); ``rejected``: which of
    the step's own factors ``slam``'s model judges outliers now (``Model.outliers(slam, seq)``; None: it
    decides none)."""
    return StepResult(seq, pose, _landmarks(slam, which, [step]), slam.poses() if poses else None, step.ids,
                      rejected)


def estimate(
    slam: SLAM, covariance: Covariance | None = None, which: Landmarks = "all", steps: Sequence[Resolved[Any]] = (),
    outliers: Outliers | None = None,
) -> Estimate:
    """The estimate after ``steps`` (the landmarks they sighted when ``which`` is "sighted"), with the
    ``outliers`` its model judges now (None: it decides none)."""
    return Estimate(slam.steps, slam.poses(), _landmarks(slam, which, steps), slam.loop_closures(), covariance,
                    outliers)
