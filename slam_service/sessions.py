"""The live sessions: one engine per session, rebuilt from the store on first use.

Order of a step: validate (done by :class:`StepBody`), commit to the store, then
apply to the engine. So the engine never holds a step the store lacks, and a
crash between commit and answer leaves a stored step that the client's retry
finds. Each session has its own lock, so steps to one session apply one at a
time in order while different sessions proceed in parallel. A request waits for
that lock a bounded time (a 503 then), and its body has been read and validated
before it asks: a slow client holds no lock.

A session belongs to the tenant whose key created it; to any other it does not
exist.
"""

from __future__ import annotations

import json
import threading
import time
import uuid
from contextlib import contextmanager
from dataclasses import asdict, dataclass
from typing import Iterator, Sequence

import numpy as np
import scipy.sparse as sp

from .access import OPEN
from .engine import GraphSLAM, Settings
from .limits import Limits
from .metrics import Metrics
from .steps import StepBody, replay
from .store import SeqTaken, SessionRecord, Store, StoreBusy


class SessionNotFound(LookupError):
    def __init__(self, session_id: str) -> None:
        super().__init__(f"no session {session_id!r}")
        self.session_id = session_id


class SeqConflict(Exception):
    """A step's seq is ahead of the session, or names a stored step with another body."""

    def __init__(self, seq: int, expected_seq: int, reason: str) -> None:
        super().__init__(f"seq {seq} {reason}; the session takes seq {expected_seq} next")
        self.seq = seq
        self.expected_seq = expected_seq


class SessionBusy(Exception):
    """The session's lock was not free within the wait allowed; nothing was done."""

    def __init__(self, session_id: str, waited: float) -> None:
        super().__init__(f"session {session_id!r} is busy: not free within {waited:g} s; try again")
        self.session_id = session_id


class TooLarge(Exception):
    def __init__(self, size: int, limit: int) -> None:
        super().__init__(
            f"the session has {size} poses plus landmarks; dense Ω and ξ are served up to {limit}"
        )
        self.size = size
        self.limit = limit


@dataclass(frozen=True)
class Estimate:
    steps: int
    poses: np.ndarray  # (steps + 1, 2)
    landmarks: dict[str, tuple[float, float]]
    covariance: Covariance | None = None  # only when asked for


@dataclass(frozen=True)
class Covariance:
    """Exact 2x2 marginals: the newest pose's and each landmark's."""

    pose: np.ndarray
    landmarks: dict[str, np.ndarray]


@dataclass(frozen=True)
class StepResult:
    seq: int
    pose: tuple[float, float]
    landmarks: dict[str, tuple[float, float]]
    poses: np.ndarray | None  # only when asked for


@dataclass(frozen=True)
class Counts:
    steps: int
    landmarks: int


def _result(slam: GraphSLAM, pose: tuple[float, float], seq: int, include_poses: bool) -> StepResult:
    return StepResult(seq, pose, slam.landmarks(), slam.poses() if include_poses else None)


class LiveSession:
    def __init__(
        self,
        record: SessionRecord,
        store: Store,
        slam: GraphSLAM | None = None,
        *,
        limits: Limits = Limits(),
        lock_timeout: float = 10.0,
        metrics: Metrics | None = None,
    ) -> None:
        self.record = record
        self.settings = Settings(**json.loads(record.settings))
        self._store = store
        self._limits = limits
        self._metrics = metrics or Metrics()
        self._lock = threading.Lock()
        self._lock_timeout = lock_timeout
        self._slam = slam  # None until first use, and after a failure: then rebuilt from the store
        # The newest pose as step() returned it, so that a retry of the last step
        # answers with the very same floats (poses()[-1] comes from another solve).
        self._pose = self.settings.start
        self._deleted = False

    @property
    def id(self) -> str:
        return self.record.id

    @contextmanager
    def _locked(self) -> Iterator[None]:
        if not self._lock.acquire(timeout=self._lock_timeout):
            raise SessionBusy(self.id, self._lock_timeout)
        try:
            yield
        finally:
            self._lock.release()

    def _engine(self) -> GraphSLAM:
        """The engine, replayed from the store if needed. Call with the lock held."""
        if self._deleted:
            raise SessionNotFound(self.id)
        if self._slam is None:
            self._slam, self._pose = replay(self.settings, self._store.load_steps(self.id))
        return self._slam

    def _append(self, slam: GraphSLAM, bodies: Sequence[StepBody], wait: bool = True) -> None:
        """Check the limits, commit, then apply. Call with the lock held."""
        first = slam.steps
        self._limits.growth(first + 1, slam.landmark_ids, bodies)
        try:
            self._store.append_steps(self.id, first, [body.to_json() for body in bodies], wait=wait)
        except SeqTaken:
            self._slam = None  # another writer got there first: our engine is stale
            raise SeqConflict(first, self._engine().steps, "is already taken") from None
        try:
            for body in bodies:
                self._pose = body.apply(slam)
        except BaseException:
            self._slam = None  # the store holds steps this engine may lack: rebuild on next use
            raise
        finally:
            self._metrics.applied(len(bodies))  # stored, so applied now or on the rebuild

    def step(
        self, seq: int | None, body: StepBody, include_poses: bool = False, *, wait: bool = True
    ) -> StepResult | None:
        """Apply the step at ``seq`` (None: the next), or answer its retry.

        With ``wait=False`` only the quick case is done: the engine loaded, no
        other request on this session, ``seq`` the next index, a store whose
        commits do not wait for the disk. Otherwise it returns None having done
        nothing, and the caller calls again, waiting.
        """
        if not wait:
            if not self._store.quick_commits or not self._lock.acquire(blocking=False):
                return None
        elif not self._lock.acquire(timeout=self._lock_timeout):
            raise SessionBusy(self.id, self._lock_timeout)
        try:
            if not wait and (self._slam is None or seq not in (None, self._slam.steps)):
                return None
            slam = self._engine()
            n = slam.steps
            if seq is None or seq == n:
                try:
                    self._append(slam, [body], wait)
                except StoreBusy:  # only without wait: nothing done, and the caller comes back waiting
                    return None
                return _result(slam, self._pose, n, include_poses)
            if seq > n:
                raise SeqConflict(seq, n, "is ahead of the session")
            stored = self._store.get_step(self.id, seq)
            if stored is None or StepBody.from_json(stored) != body:
                raise SeqConflict(seq, n, "is taken by a different step")
            if seq == n - 1:
                return _result(slam, self._pose, seq, include_poses)
        finally:
            self._lock.release()
        # A retry of an older step: its answer was a function of steps 0..seq only
        # and the engine is deterministic, so replaying them gives it again exactly.
        prefix = self._store.load_steps(self.id, seq + 1)
        if len(prefix) != seq + 1:
            raise SessionNotFound(self.id)  # deleted meanwhile
        return _result(*replay(self.settings, prefix), seq, include_poses)

    def append(self, bodies: Sequence[StepBody]) -> Estimate:
        with self._locked():
            slam = self._engine()
            self._append(slam, bodies)
            return Estimate(slam.steps, slam.poses(), slam.landmarks())

    def estimate(self, covariance: bool = False) -> Estimate:
        with self._locked():
            slam = self._engine()
            marginals = Covariance(slam.pose_covariance(), slam.landmark_covariances()) if covariance else None
            return Estimate(slam.steps, slam.poses(), slam.landmarks(), marginals)

    def counts(self) -> Counts:
        with self._locked():
            slam = self._engine()
            return Counts(slam.steps, len(slam.landmark_ids))

    def information(self, limit: int) -> tuple[sp.csr_matrix, np.ndarray, list[str]]:
        """(Ω, ξ, landmark ids in their order), unless the session is above ``limit``."""
        with self._locked():
            slam = self._engine()
            size = slam.steps + 1 + len(slam.landmark_ids)
            if size > limit:
                raise TooLarge(size, limit)
            return (*slam.information(), slam.landmark_ids)

    def delete(self) -> None:
        with self._locked():
            self._store.delete_session(self.id)
            self._deleted = True
            self._slam = None


class Registry:
    """Session id -> live session, loaded lazily so that a restart costs nothing up front."""

    def __init__(
        self, store: Store, limits: Limits = Limits(), lock_timeout: float = 10.0, metrics: Metrics | None = None
    ) -> None:
        self._store = store
        self.limits = limits
        self._lock_timeout = lock_timeout
        self.metrics = metrics or Metrics()
        self._lock = threading.Lock()
        self._live: dict[str, LiveSession] = {}

    def _session(self, record: SessionRecord, slam: GraphSLAM | None = None) -> LiveSession:
        return LiveSession(
            record, self._store, slam, limits=self.limits, lock_timeout=self._lock_timeout, metrics=self.metrics
        )

    def create(self, settings: Settings, name: str | None = None, tenant: str = OPEN) -> LiveSession:
        self.limits.settings(settings)
        record = SessionRecord(uuid.uuid4().hex, name, json.dumps(asdict(settings)), time.time(), tenant)
        with self._lock:  # so that two creates cannot both take a tenant's last session
            self.limits.sessions(self._store.count_sessions(tenant))
            self._store.create_session(record)
            live = self._live[record.id] = self._session(record, replay(settings, [])[0])
        return live

    def get(self, session_id: str, tenant: str = OPEN) -> LiveSession:
        with self._lock:
            live = self._live.get(session_id)
            if live is None:
                record = self._store.get_session(session_id)
                if record is None:
                    raise SessionNotFound(session_id)
                # Only the record is read here; the replay happens under the
                # session's own lock, so loading one session blocks no other.
                live = self._live[session_id] = self._session(record)
        if live.record.tenant != tenant:
            raise SessionNotFound(session_id)  # the very answer for one that does not exist
        return live

    def of(self, tenant: str) -> TenantSessions:
        return TenantSessions(self, tenant)

    def records(self, tenant: str = OPEN) -> list[SessionRecord]:
        return self._store.list_sessions(tenant)

    def count(self) -> int:
        """Sessions of every tenant."""
        return self._store.count_sessions()

    def delete(self, session_id: str, tenant: str = OPEN) -> None:
        live = self.get(session_id, tenant)
        live.delete()
        with self._lock:
            self._live.pop(session_id, None)


@dataclass(frozen=True)
class TenantSessions:
    """The sessions a request may reach: those of its key's tenant."""

    registry: Registry
    tenant: str

    @property
    def limits(self) -> Limits:
        return self.registry.limits

    def create(self, settings: Settings, name: str | None = None) -> LiveSession:
        return self.registry.create(settings, name, self.tenant)

    def get(self, session_id: str) -> LiveSession:
        return self.registry.get(session_id, self.tenant)

    def records(self) -> list[SessionRecord]:
        return self.registry.records(self.tenant)

    def delete(self, session_id: str) -> None:
        self.registry.delete(session_id, self.tenant)
