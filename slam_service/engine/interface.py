"""One interface for every model: what the service (and a Python user) talks to.

A model's :class:`Model` parses the settings once, then each step once, into
typed values; its :class:`SLAM` takes those typed steps and answers with
estimates. :mod:`.registry` chooses the model a session's settings name.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from typing import Any, Protocol

import numpy as np

from .validation import UNBOUNDED, Bounds


class Step(Protocol):
    """A typed step: validated, normalized, comparable."""

    @property
    def landmarks(self) -> set[str]:
        """The landmark ids it sights."""

    def to_json(self) -> str:
        """Its canonical JSON text; the model's ``decode_step`` gives back an equal step."""


class SLAM(Protocol):
    """A session's engine: typed steps in, estimates out. Deterministic: the same steps give the same floats."""

    @property
    def steps(self) -> int: ...

    @property
    def landmark_ids(self) -> Sequence[str]:
        """In the order of first sighting."""

    def apply(self, step: Any) -> tuple[float, ...]:
        """Apply step k (what was sensed at p_k, then the motion to p_{k+1}); the newest pose p_{k+1}."""

    def step(self, raw: Mapping[str, Any]) -> tuple[float, ...]:
        """``apply`` of the step as ``POST /steps`` takes it (without ``seq``)."""

    def poses(self) -> np.ndarray:
        """Every pose, in step order: shape (steps + 1, 2) for points, (steps + 1, 3) for SE(2)."""

    def landmarks(self, ids: Iterable[str] | None = None) -> dict[str, tuple[float, float]]:
        """Every landmark's estimate, or just those of ``ids`` (ids it has sighted)."""

    def pose_covariance(self) -> np.ndarray:
        """The newest pose's marginal covariance."""

    def landmark_covariances(self) -> dict[str, np.ndarray]:
        """Each landmark's 2x2 marginal covariance."""

    def loop_closures(self) -> list[tuple[int, int]]:
        """(j, k) for every loop closure, pose j to pose k."""

    def nbytes(self, steps: Sequence[Any] = ()) -> int:
        """About how many bytes the engine holds; with parsed ``steps``, at most what it would hold after them."""


class Model(Protocol):
    """A model with its settings fixed: parses steps, makes engines."""

    name: str
    closes_loops: bool  # whether its steps may carry loop closures (pose to pose)

    def to_dict(self) -> dict[str, Any]:
        """The settings, canonical and JSON-able, ``"model"`` included; :func:`parse_settings` takes them back."""

    def parse_step(self, raw: Mapping[str, Any], bounds: Bounds = UNBOUNDED) -> Step:
        """A step as ``POST /steps`` takes it (without ``seq``): InvalidInput names the field."""

    def decode_step(self, text: str) -> Step:
        """A step from its stored ``to_json`` text."""

    def check(self, step: Step, k: int) -> None:
        """InvalidInput unless ``step`` can be step ``k`` of a session (a loop closure to an earlier pose)."""

    def new(self) -> SLAM:
        """An engine with no step yet."""
