"""Every failure a caller can act on, in one hierarchy, each with a stable ``code``.

The code is what a program branches on (the message is for people and may be
reworded); the API layer maps each code to its HTTP status in one table, so
nothing below it knows about HTTP. Extra fields (``limit``, ``expected_seq``)
are what a caller needs to act, and travel in :meth:`SlamError.fields`.
"""

from __future__ import annotations

from typing import Any, ClassVar


class SlamError(Exception):
    """Base of every error the service answers with a Problem body."""

    code: ClassVar[str] = "error"

    def fields(self) -> dict[str, Any]:
        """What the Problem body carries beside ``detail`` and ``code``."""
        return {}


class InvalidInput(SlamError, ValueError):
    """A setting or step that cannot be taken; the message names the field. Nothing changed."""

    code = "invalid_input"


class UnsupportedMediaType(SlamError):
    """A body that is not sent as JSON."""

    code = "unsupported_media_type"


class Unauthorized(SlamError):
    """No API key was sent, or one that is not configured."""

    code = "unauthorized"


class SessionNotFound(SlamError, LookupError):
    code = "not_found"

    def __init__(self, session_id: str) -> None:
        super().__init__(f"no session {session_id!r}")
        self.session_id = session_id


class SeqConflict(SlamError):
    """A step's seq is ahead of the session, or names a stored step with another body."""

    code = "seq_conflict"

    def __init__(self, seq: int, expected_seq: int, reason: str) -> None:
        super().__init__(f"seq {seq} {reason}; the session takes seq {expected_seq} next")
        self.seq = seq
        self.expected_seq = expected_seq

    def fields(self) -> dict[str, Any]:
        return {"seq": self.seq, "expected_seq": self.expected_seq}


class IdempotencyConflict(SlamError):
    """An ``Idempotency-Key`` already used by the tenant for another request."""

    code = "idempotency_conflict"


class UnsupportedByModel(SlamError):
    """What the session's model does not have (the SE(2) model has no linear Ω and ξ); no limit or retry helps."""

    code = "unsupported_by_model"

    def __init__(self, model: str, message: str) -> None:
        super().__init__(message)
        self.model = model

    def fields(self) -> dict[str, Any]:
        return {"model": self.model}


class LimitExceeded(SlamError):
    """A request above a size limit (``limit`` is a field of the limits, or a setting)."""

    code = "limit_exceeded"

    def __init__(self, limit: str, message: str) -> None:
        self.limit = limit
        self.variable = f"SLAM_{limit.upper()}"
        super().__init__(f"{message} ({self.variable})")

    def fields(self) -> dict[str, Any]:
        return {"limit": self.variable}


class QuotaExceeded(LimitExceeded):
    """A request that would take a session or a tenant past a quota (poses, landmarks, sessions)."""

    code = "quota_exceeded"


class BodyTimeout(LimitExceeded):
    """A request body that did not arrive within its time."""

    code = "body_timeout"


class SessionBusy(SlamError):
    """The session's lock was not free within the wait allowed; nothing was done."""

    code = "session_busy"

    def __init__(self, session_id: str, waited: float) -> None:
        super().__init__(f"session {session_id!r} is busy: not free within {waited:g} s; try again")
        self.session_id = session_id


class StorageUnavailable(SlamError):
    """The database could not be reached or written; nothing was changed, the same request may be sent again."""

    code = "storage_unavailable"


CODES: tuple[type[SlamError], ...] = (
    InvalidInput, UnsupportedMediaType, Unauthorized, SessionNotFound, SeqConflict, IdempotencyConflict,
    UnsupportedByModel, LimitExceeded, QuotaExceeded, BodyTimeout, SessionBusy, StorageUnavailable,
)
