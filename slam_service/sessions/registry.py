"""The registry of live sessions, their engines kept within a memory budget, and each tenant's view of it.

A session belongs to the tenant whose key created it; to any other it does not
exist.
"""

from __future__ import annotations

import json
import threading
import time
import uuid
from collections import OrderedDict, defaultdict
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from ..access import OPEN
from ..engine import SLAM, Model, parse_settings
from ..errors import IdempotencyConflict, SessionNotFound
from ..limits import Limits
from ..metrics import Metrics
from ..store import SessionRecord, Store
from .live import LiveSession
from .results import Landmarks, Listed, StepResult


class Registry:
    """Session id -> live session, loaded lazily so that a restart costs nothing up front.

    ``_lock`` guards the dictionaries only, never a call to the store: a slow
    commit (or a replay) of one session holds up no request of another.

    The engines held in memory are bounded by ``engine_memory`` bytes: past it,
    the least recently used are dropped, to be rebuilt from the store (a
    snapshot and its tail) when they are asked for again.
    """

    def __init__(
        self,
        store: Store,
        limits: Limits = Limits(),
        lock_timeout: float = 10.0,
        metrics: Metrics | None = None,
        snapshot_every: int = 1000,
        engine_memory: int = 8 * 1024**3,
    ) -> None:
        self._store = store
        self.limits = limits
        self._lock_timeout = lock_timeout
        self._snapshot_every = snapshot_every
        self._engine_memory = engine_memory
        self._resident: OrderedDict[str, int] = OrderedDict()  # id -> bytes held, least recently used first
        self.resident_bytes = 0
        self.metrics = metrics or Metrics()
        self._lock = threading.Lock()
        self._live: dict[str, LiveSession] = {}
        # one per tenant, held across count and insert, so that two creates cannot both take its last session
        self._creating: defaultdict[str, threading.Lock] = defaultdict(threading.Lock)

    def _session(self, record: SessionRecord, slam: SLAM | None = None) -> LiveSession:
        return LiveSession(
            record, self._store, slam, limits=self.limits, lock_timeout=self._lock_timeout, metrics=self.metrics,
            snapshot_every=self._snapshot_every, used=self._used,
        )

    def _used(self, live: LiveSession) -> None:
        """Note the engine ``live`` holds now; drop the least recently used engines while over the budget."""
        with self._lock:
            self.resident_bytes += live.held - self._resident.pop(live.id, 0)
            if live.held:
                self._resident[live.id] = live.held
            if self.resident_bytes <= self._engine_memory:
                return
            over = [self._live[i] for i in self._resident if i != live.id and i in self._live]
        for oldest in over:  # oldest first; a session a request holds is passed over this time
            if self.resident_bytes <= self._engine_memory:
                break
            if oldest.unload():
                with self._lock:
                    self.resident_bytes -= self._resident.pop(oldest.id, 0)

    @property
    def resident(self) -> int:
        """How many sessions' engines are in memory."""
        with self._lock:
            return len(self._resident)

    def create(self, model: Model, name: str | None = None, tenant: str = OPEN, key: str | None = None) -> LiveSession:
        """A new session; with an idempotency ``key`` the tenant used before, the session that request made."""
        record = SessionRecord(uuid.uuid4().hex, name, json.dumps(model.to_dict()), time.time(), tenant)
        with self._lock:
            creating = self._creating[tenant]
        with creating:
            earlier = self._store.find_request(tenant, key) if key is not None else None
            if earlier is None:
                self.limits.sessions(self._store.count_sessions(tenant))
                earlier = self._store.create_session(record, key)  # not None: another replica took the key first
        if earlier is not None:
            made = self.get(earlier.session_id, tenant)
            if earlier.first_seq is not None or made.model != model or made.record.name != name:
                raise IdempotencyConflict("the Idempotency-Key was used for another request")
            return made
        live = self._session(record, model.new())
        with self._lock:
            self._live[record.id] = live
        return live

    def get(self, session_id: str, tenant: str = OPEN) -> LiveSession:
        with self._lock:
            live = self._live.get(session_id)
        if live is None:
            # Only the record is read here, outside the lock; the replay happens
            # under the session's own lock, so loading one session blocks no other.
            record = self._store.get_session(session_id)
            if record is None:
                raise SessionNotFound(session_id)
            with self._lock:
                live = self._live.setdefault(session_id, self._session(record))
        if live.record.tenant != tenant:
            raise SessionNotFound(session_id)  # the very answer for one that does not exist
        return live

    def of(self, tenant: str) -> TenantSessions:
        return TenantSessions(self, tenant)

    def records(self, tenant: str = OPEN) -> list[Listed]:
        """The tenant's sessions, oldest first."""
        return [Listed(r, parse_settings(json.loads(r.settings)).to_dict()) for r in self._store.list_sessions(tenant)]

    def count(self) -> int:
        """Sessions of every tenant."""
        return self._store.count_sessions()

    def ready(self) -> None:
        """StorageUnavailable unless the database answers."""
        self._store.ping()

    def delete(self, session_id: str, tenant: str = OPEN) -> None:
        live = self.get(session_id, tenant)
        live.delete()
        with self._lock:
            self._live.pop(session_id, None)
            self.resident_bytes -= self._resident.pop(session_id, 0)


@dataclass(frozen=True)
class TenantSessions:
    """The sessions a request may reach: those of its key's tenant."""

    registry: Registry
    tenant: str

    @property
    def limits(self) -> Limits:
        return self.registry.limits

    def create(self, settings: Mapping[str, Any], name: str | None = None, key: str | None = None) -> LiveSession:
        """A session of the model ``settings`` choose, within the limits (see :meth:`Registry.create`)."""
        return self.registry.create(parse_settings(settings, self.limits.bounds), name, self.tenant, key)

    def get(self, session_id: str) -> LiveSession:
        return self.registry.get(session_id, self.tenant)

    def step(
        self, session_id: str, seq: int | None, raw: Mapping[str, Any], include_poses: bool, landmarks: Landmarks
    ) -> StepResult:
        live = self.get(session_id)
        return live.step(seq, live.parse_step(raw), include_poses, landmarks)

    def records(self) -> list[Listed]:
        return self.registry.records(self.tenant)

    def delete(self, session_id: str) -> None:
        self.registry.delete(session_id, self.tenant)
