"""A stream's steps, answered in order as each alone would be, with runs of next steps committed at once.

A run of next steps (each at the session's next seq, or without one) is
committed in one transaction (group commit), then each is applied and
answered; should the run not go as one (a step the limits refuse, another
writer's step at one of its seqs), each goes on its own, as over HTTP.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

from ..engine import SLAM
from ..engine.interface import Resolved, Step
from ..errors import SessionNotFound, SlamError
from ..store import SeqTaken
from .results import Landmarks, StepResult, step_result

if TYPE_CHECKING:
    from .live import LiveSession


def answer(
    live: LiveSession, items: Sequence[tuple[int | None, Step | SlamError]], landmarks: Landmarks
) -> list[StepResult | SlamError]:
    """Each of ``items`` (a seq, and its step or the error its parse gave) answered. Call with the lock held."""
    out: list[StepResult | SlamError] = []
    i = 0
    while i < len(items):
        try:
            slam = live._engine()
        except SessionNotFound as gone:  # deleted: nothing of what is left can be taken
            return out + [gone] * (len(items) - i)
        n = slam.steps
        run: list[Step] = []
        for seq, step in items[i:]:
            if isinstance(step, SlamError) or seq not in (None, n + len(run)):
                break
            run.append(step)
        if len(run) > 1:
            answers: list[StepResult | SlamError] = []

            def answered(
                step: Resolved[Any], slam: SLAM = slam, n: int = n, answers: list[StepResult | SlamError] = answers
            ) -> None:
                assert live._pose is not None
                answers.append(step_result(slam, live._pose, n + len(answers), step, landmarks, False,
                                           live.model.outliers(slam, n + len(answers))))

            try:
                live._append(slam, run, applied=answered)
                out += answers
                i += len(run)
                continue
            except (SlamError, SeqTaken):
                pass  # nothing of the run was stored, or another writer's steps were caught up
        seq, item = items[i]
        try:
            if isinstance(item, SlamError):
                raise item
            out.append(live._step(seq, item, False, landmarks) or live._older(seq, False, landmarks))  # type: ignore[arg-type]
        except SlamError as error:
            out.append(error)
            if isinstance(error, SessionNotFound):
                out += [error] * (len(items) - i - 1)
                break
        i += 1
    return out
