"""One interface for every model: what the service (and a Python user) talks to.

A model's :class:`Model` parses the settings once, then each step once, into
typed values; its :class:`SLAM` takes those typed steps and answers with
estimates. :mod:`.registry` chooses the model a session's settings name.

A step's life is validate → resolve → commit → apply. ``parse_step`` and
``check`` validate; ``resolve`` decides, read-only and deterministically, what
the engine must decide before the step can be stored (which landmark a sighting
without an id is); the service commits the :class:`Resolved` step (what the
client sent, and the decisions beside it) and applies it. A replay decodes the
stored decisions (``decode_resolved``) and never decides again.
"""

from __future__ import annotations

import copy
import json
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Generic, Protocol, TypeVar

import numpy as np
import scipy.sparse as sp

from .validation import UNBOUNDED, Bounds


class Step(Protocol):
    """A typed step: validated, normalized, comparable."""

    @property
    def landmarks(self) -> set[Any]:
        """The landmark ids it sights: text in a model's steps (GraphSLAM's own may be ints)."""

    def to_json(self) -> str:
        """Its canonical JSON text; the model's ``decode_step`` gives back an equal step."""


S = TypeVar("S", bound=Step)

# The factors a session judges outliers: loop closures as [j, k] (pose j seen from pose k), sightings as
# [k, landmark id] (seen from pose k), each in the order the factors arrived.
Outliers = dict[str, list[list[int | str]]]


@dataclass(frozen=True)
class Resolved(Generic[S]):
    """A step as it is committed: what the client sent, and what :meth:`Model.resolve` decided about it.

    The decision is which landmark each sighting is: ``ids[i]`` for the i-th sighting of ``sent``, in
    order (None: kept aside, not used). ``ids`` is None when nothing was decided, every sighting naming its
    own landmark; then ``step`` is ``sent``. ``step`` is what the engine applies: ``sent`` with the decided ids.
    """

    sent: S
    step: S
    ids: tuple[str | None, ...] | None = None

    @property
    def landmarks(self) -> set[str]:
        """The landmarks it sights, as decided."""
        return self.step.landmarks

    def to_json(self) -> str | None:
        """The decisions, stored beside ``sent.to_json()``; None when there are none (the step applies as sent)."""
        return None if self.ids is None else json.dumps({"ids": list(self.ids)}, separators=(",", ":"))


def as_sent(steps: Sequence[S]) -> list[Resolved[S]]:
    """``steps`` resolved with nothing to decide: each sighting names its landmark."""
    return [Resolved(step, step) for step in steps]


class Unnamed(Step, Protocol):
    @property
    def unnamed(self) -> bool:
        """Whether a sighting has no id yet (the resolve phase decides it)."""


U = TypeVar("U", bound=Unnamed)
E = TypeVar("E", bound="SLAM")


def in_turn(
    slam: E,
    steps: Sequence[U],
    decide: Callable[[E, U], tuple[str | None, ...]],
    with_ids: Callable[[U, tuple[str | None, ...]], U],
) -> list[Resolved[U]]:
    """Each step's sightings without ids decided (``decide``: each sighting's id, None kept aside), step i
    as following steps < i; ``with_ids`` makes the step the engine applies.

    Deciding step i needs the estimate after the steps before it in ``steps``: those are applied to a copy
    of the engine (``copy.deepcopy``), made only when a step after the first has a sighting to decide, so
    that a batch whose later steps name every landmark pays nothing. ``slam`` itself is not changed.
    """
    if not any(step.unnamed for step in steps):
        return as_sent(steps)  # every sighting names its landmark: nothing to decide
    ahead: E | None = None
    out: list[Resolved[U]] = []
    for i, step in enumerate(steps):
        if step.unnamed:
            if i and ahead is None:
                ahead = copy.deepcopy(slam)
                for before in out:
                    ahead.apply(before.step)
            ids = decide(slam if ahead is None else ahead, step)
            out.append(Resolved(step, with_ids(step, ids), ids))
        else:
            out.append(Resolved(step, step))
        if ahead is not None:
            ahead.apply(out[-1].step)
    return out


def decoded(sent: S, resolved: str | None, decide: Callable[[S, tuple[str | None, ...]], S]) -> Resolved[S]:
    """The committed step: ``sent`` and its stored decisions (``Resolved.to_json``), with ``decide`` making
    the step the engine applies from the decided ids."""
    if resolved is None:
        return Resolved(sent, sent)
    ids = tuple(json.loads(resolved)["ids"])
    return Resolved(sent, decide(sent, ids), ids)


class SLAM(Protocol):
    """A session's engine: typed steps in, estimates out. Deterministic: the same steps give the same floats."""

    @property
    def steps(self) -> int: ...

    @property
    def landmark_ids(self) -> Sequence[str]:
        """In the order of first sighting (built anew: O(L))."""

    @property
    def landmark_count(self) -> int:
        """``len(landmark_ids)`` in O(1), for what is asked every step."""

    def knows(self, landmark: str) -> bool:
        """Whether ``landmark`` was sighted, in O(1)."""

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


class LinearSLAM(SLAM, Protocol):
    """An engine whose system is linear: the information form Ω μ = ξ is the whole estimate."""

    def information(self) -> tuple[sp.csr_matrix, np.ndarray]:
        """(Ω, ξ), Ω μ = ξ: x and y of each pose 0 .. steps, then of each landmark in ``landmark_ids``' order."""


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

    def resolve(self, slam: SLAM, steps: Sequence[Step]) -> list[Resolved[Step]]:
        """Each of ``steps`` (checked, to follow ``slam``'s in order) with what the model decides about it.

        Read-only on ``slam`` and deterministic: a function of ``slam``'s steps and of ``steps``; each is
        decided as the step after those before it in ``steps``.
        """

    def decode_resolved(self, sent: str, resolved: str | None) -> Resolved[Step]:
        """A committed step from its stored texts (``sent.to_json()``, ``to_json()``), deciding nothing again."""

    def loop_closures(self, step: Step) -> tuple[int, ...]:
        """The earlier pose j of each of the step's loop closures (pose j to the step's pose)."""

    def outliers(self, slam: SLAM, step: int | None = None) -> Outliers | None:
        """``{"loop_closures": [[j, k], ...], "measurements": [[k, id], ...]}``: the factors ``slam`` judges
        outliers now (with ``step`` = k, only those step k brought: its loop closures [j, k], its sightings
        [k, id]); None when this model, with these settings, decides no outliers."""

    def linear(self, slam: SLAM) -> LinearSLAM:
        """``slam`` as the linear system Ω μ = ξ it is; UnsupportedByModel if this model's is not linear."""

    def new(self) -> SLAM:
        """An engine with no step yet."""
