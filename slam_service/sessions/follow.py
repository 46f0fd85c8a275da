"""Those who follow a session (the map page's push): told what each step applied here changed."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from ..engine import SLAM, Model
from ..engine.interface import Resolved

Follower = Callable[[dict[str, Any]], None]


class Followers:
    """The followers of one session of ``model``.

    A tuple, replaced whole, so that the thread that applies a step can read it
    while the event loop adds and removes followers.
    """

    def __init__(self, model: Model) -> None:
        self._model = model
        self._told: tuple[Follower, ...] = ()

    def __bool__(self) -> bool:
        return bool(self._told)

    def add(self, follower: Follower) -> Callable[[], None]:
        """Tell ``follower`` of every step applied from now on; returns the call that stops it."""
        self._told = (*self._told, follower)

        def stop() -> None:
            self._told = tuple(f for f in self._told if f is not follower)

        return stop

    def tell(self, slam: SLAM, pose: tuple[float, ...], step: Resolved[Any]) -> None:
        """What ``step``, just applied to ``slam``, changed: the newest pose, the landmarks it sighted, its loop
        closures and, where the session decides outliers, which of its own it rejected.
        (Every past pose moves a little too; a follower fetches the whole estimate when it needs it.)"""
        k = slam.steps - 1  # the pose the step's sightings and loop closures were taken at
        update = {"steps": slam.steps, "pose": list(pose), "landmarks": slam.landmarks(sorted(step.landmarks)),
                  "loop_closures": [[j, k] for j in self._model.loop_closures(step.step)]}
        rejected = self._model.outliers(slam, k)
        if rejected is not None:  # a session that decides outliers: which of the step's own it rejected
            update["rejected"] = rejected
        for follower in self._told:
            follower(update)
