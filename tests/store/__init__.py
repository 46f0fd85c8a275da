"""The store, against both backends."""

from __future__ import annotations

from slam_service.store import StoredStep


def rows(*bodies: str) -> list[StoredStep]:
    """Steps as sent, nothing decided about them (``resolved`` NULL): what most tests store."""
    return [StoredStep(body) for body in bodies]
