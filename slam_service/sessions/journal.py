"""A session's journal: its steps in the store, each as it was committed, and the engine they replay to.

A step is committed resolved (:class:`~slam_service.engine.interface.Resolved`):
the store keeps what the client sent and, beside it, what the model's resolve
decided. A replay or a catch-up decodes that committed form and applies it,
deciding nothing again; a retry of a seq is compared with what the client sent.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from ..engine import SLAM, Model
from ..engine.interface import Resolved
from ..errors import SessionNotFound
from ..store import KeyedRequest, Store, StoredStep


def replay(model: Model, steps: Sequence[Resolved[Any]]) -> tuple[SLAM, tuple[float, ...] | None]:
    """The engine after ``steps``, and its newest pose as the last step returned it.

    Bit-identical to the live engine: the engine is deterministic.
    """
    slam = model.new()
    pose = None
    for step in steps:
        pose = slam.apply(step.step)
    return slam, pose


class Journal:
    """The steps of session ``session_id`` of ``model`` in ``store``."""

    def __init__(self, store: Store, session_id: str, model: Model) -> None:
        self._store = store
        self._id = session_id
        self._model = model

    def commit(self, first: int, steps: Sequence[Resolved[Any]], key: str | None = None) -> KeyedRequest | None:
        """Store ``steps`` at ``first``, ``first + 1``, ...: see :meth:`Store.append_steps`."""
        stored = [StoredStep(step.sent.to_json(), step.to_json()) for step in steps]
        return self._store.append_steps(self._id, first, stored, key)

    def load(self, start: int = 0, stop: int | None = None) -> list[Resolved[Any]]:
        """Steps ``start .. stop - 1`` as committed (to the last if ``stop`` is None)."""
        decode = self._model.decode_resolved
        return [decode(body, resolved) for body, resolved in self._store.load_steps(self._id, start, stop)]

    def get(self, seq: int) -> Resolved[Any] | None:
        """Step ``seq`` as committed, None if it is not stored yet."""
        stored = self._store.get_step(self._id, seq)
        return None if stored is None else self._model.decode_resolved(*stored)

    def replay(self, stop: int) -> tuple[SLAM, tuple[float, ...], list[Resolved[Any]]]:
        """The engine after steps 0 .. ``stop`` - 1 (at least one), its newest pose, and those steps."""
        steps = self.load(stop=stop)
        if len(steps) != stop:
            raise SessionNotFound(self._id)  # deleted meanwhile
        slam, pose = replay(self._model, steps)
        assert pose is not None
        return slam, pose, steps
