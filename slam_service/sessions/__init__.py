"""The live sessions: one engine per session, rebuilt from the store on first use.

One job a module:

- :mod:`.results`: what a session answers (a step's result, an estimate, a listing).
- :mod:`.journal`: a session's steps in the store, as committed (resolved), and the replay of them.
- :mod:`.live`: a live session: its lock, its engine's life, and the life of a step
  (validate → resolve → commit → apply).
- :mod:`.stream`: a stream's steps, runs of them committed at once.
- :mod:`.follow`: those who follow a session, told what each step changed.
- :mod:`.registry`: the sessions by id, their engines within a memory budget, each tenant's view.

Every method here may wait (for a lock, the disk, the database): the API calls
them from its thread pool, never on the event loop.
"""

from .live import LiveSession
from .registry import Registry, TenantSessions
from .results import Counts, Covariance, Estimate, Landmarks, Listed, StepResult

__all__ = [
    "Counts",
    "Covariance",
    "Estimate",
    "Landmarks",
    "Listed",
    "LiveSession",
    "Registry",
    "StepResult",
    "TenantSessions",
]
