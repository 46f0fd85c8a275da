"""The live sessions: one engine per session, rebuilt from the store on first use.

Order of a step: parse it (the model's one typed parse, within the limits),
commit it to the store, then apply it to the engine. So the engine never holds
a step the store lacks, and a crash between commit and answer leaves a stored
step that the client's retry finds. Each session has its own lock, so steps to
one session apply one at a time in order while different sessions proceed in
parallel. A request waits for that lock a bounded time (then SessionBusy), and
its body has been read and parsed before it asks: a slow client holds no lock.

Every method here may wait (for a lock, the disk, the database): the API calls
them from its thread pool, never on the event loop.

Replicas: where the store is not this process's alone (PostgreSQL), other
replicas may append or delete at any time. Before a session answers, its
engine reads the steps stored since it last looked (one query, which also finds
a session deleted elsewhere), so any replica answers as one that saw every
step; two replicas racing for one seq are arbitrated by the store (SeqTaken),
and the loser catches up and answers the winner's step as a retry or a 409.

A session belongs to the tenant whose key created it; to any other it does not
exist.
"""

from __future__ import annotations

import json
import threading
import time
import uuid
from collections import OrderedDict, defaultdict
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager, suppress
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
import scipy.sparse as sp

from . import snapshots
from .access import OPEN
from .engine import SLAM, Model, parse_settings
from .engine.interface import Step
from .errors import (
    IdempotencyConflict,
    InvalidInput,
    LimitExceeded,
    SeqConflict,
    SessionBusy,
    SessionNotFound,
    SlamError,
)
from .limits import Limits
from .metrics import Metrics
from .store import KeyedRequest, SeqTaken, SessionRecord, Store, StoreError

Landmarks = Literal["all", "sighted", "none"]  # which landmarks an answer to new steps carries


@dataclass(frozen=True)
class Covariance:
    """Exact (point) or linearized (SE(2)) marginals: the newest pose's and each landmark's."""

    pose: np.ndarray
    landmarks: dict[str, np.ndarray]


@dataclass(frozen=True)
class Estimate:
    steps: int
    poses: np.ndarray  # (steps + 1, 2) or (steps + 1, 3)
    landmarks: dict[str, tuple[float, float]] | None  # None: not asked for
    loop_closures: list[tuple[int, int]]
    covariance: Covariance | None = None  # only when asked for


@dataclass(frozen=True)
class StepResult:
    seq: int
    pose: tuple[float, ...]
    landmarks: dict[str, tuple[float, float]] | None  # None: not asked for
    poses: np.ndarray | None  # only when asked for


@dataclass(frozen=True)
class Listed:
    """A session as listed: its record and its model's canonical settings."""

    record: SessionRecord
    settings: dict[str, Any]


@dataclass(frozen=True)
class Counts:
    steps: int
    landmarks: int


def replay(model: Model, texts: Sequence[str]) -> tuple[SLAM, tuple[float, ...] | None]:
    """The engine after the stored steps, and its newest pose as the last step returned it.

    Bit-identical to the live engine: the engine is deterministic.
    """
    slam = model.new()
    pose = None
    for text in texts:
        pose = slam.apply(model.decode_step(text))
    return slam, pose


def _landmarks(slam: SLAM, which: Landmarks, steps: Sequence[Step]) -> dict[str, tuple[float, float]] | None:
    if which == "none":
        return None
    if which == "all":
        return slam.landmarks()
    return slam.landmarks(sorted(set().union(*(step.landmarks for step in steps))))


def _result(slam: SLAM, pose: tuple[float, ...], seq: int, step: Step, which: Landmarks, poses: bool) -> StepResult:
    return StepResult(seq, pose, _landmarks(slam, which, [step]), slam.poses() if poses else None)


def _estimate(
    slam: SLAM, covariance: Covariance | None = None, which: Landmarks = "all", steps: Sequence[Step] = ()
) -> Estimate:
    return Estimate(slam.steps, slam.poses(), _landmarks(slam, which, steps), slam.loop_closures(), covariance)


class LiveSession:
    def __init__(
        self,
        record: SessionRecord,
        store: Store,
        slam: SLAM | None = None,
        *,
        limits: Limits = Limits(),
        lock_timeout: float = 10.0,
        metrics: Metrics | None = None,
        snapshot_every: int = 1000,
        used: Callable[[LiveSession], None] = lambda live: None,
    ) -> None:
        self.record = record
        self.model = parse_settings(json.loads(record.settings))
        self._store = store
        self._limits = limits
        self._metrics = metrics or Metrics()
        self._lock = threading.Lock()
        self._lock_timeout = lock_timeout
        self._snapshot_every = snapshot_every  # steps between snapshots of the engine
        self._used = used  # told after each use, with the lock released: the registry keeps its engines in budget
        self.held = 0  # bytes of the engine as last used (0 while not loaded)
        # told of every step this process applies (the map page's push); a tuple, replaced whole, so that the
        # thread that applies a step can read it while the event loop adds and removes followers
        self.followers: tuple[Callable[[dict[str, Any]], None], ...] = ()
        self._slam = slam  # None until first use, and after a failure: then rebuilt from the store
        # The newest pose as apply() returned it, so that a retry of the last step
        # answers with the very same floats.
        self._pose: tuple[float, ...] | None = None
        self._deleted = False

    @property
    def id(self) -> str:
        return self.record.id

    @property
    def loaded(self) -> bool:
        """Whether the engine is in memory (else the next use replays it from the store)."""
        return self._slam is not None

    @contextmanager
    def locked(self) -> Iterator[None]:
        """Hold the session as a request does; SessionBusy after the lock timeout."""
        if not self._lock.acquire(timeout=self._lock_timeout):
            raise SessionBusy(self.id, self._lock_timeout)
        try:
            yield
        finally:
            self.held = 0 if self._slam is None else self._slam.nbytes()
            self._lock.release()
            self._used(self)

    def unload(self) -> bool:
        """Drop the engine (the next use rebuilds it from the store), unless a request holds the session."""
        if not self._lock.acquire(blocking=False):
            return False
        try:
            self._slam, self._pose, self.held = None, None, 0
        finally:
            self._lock.release()
        return True

    def _engine(self) -> SLAM:
        """The engine with every stored step, replayed or caught up from the store. Call with the lock held."""
        if self._deleted:
            raise SessionNotFound(self.id)
        if self._slam is None:
            self._slam, self._pose = self._restore()
            self._catch_up(self._slam)
        elif not self._store.exclusive:
            self._catch_up(self._slam)
        return self._slam

    def _restore(self) -> tuple[SLAM, tuple[float, ...] | None]:
        """The engine from the latest snapshot this code can read, else a new one (the tail is then caught up)."""
        snapshot = self._store.latest_snapshot(self.id)
        if snapshot is not None and snapshot.version == snapshots.VERSION:
            return snapshots.load(snapshot.blob)
        return self.model.new(), None

    def _snapshot(self, slam: SLAM, before: int) -> None:
        """Keep a snapshot when the steps since ``before`` crossed a multiple of the snapshot interval."""
        if slam.steps // self._snapshot_every == before // self._snapshot_every:
            return
        blob = snapshots.dump(slam, self._pose)
        if blob is not None:
            # a snapshot only shortens a rebuild; the steps are committed, and the next interval tries again
            with suppress(StoreError):
                self._store.put_snapshot(self.id, slam.steps, snapshots.VERSION, blob)

    def _catch_up(self, slam: SLAM) -> None:
        """Apply the steps another writer stored after this engine's; SessionNotFound if it deleted the session."""
        try:
            for text in self._store.load_steps(self.id, start=slam.steps):
                self._pose = slam.apply(self.model.decode_step(text))
        except SessionNotFound:
            self._forget()
            raise
        except BaseException:
            self._slam = None  # half caught up: rebuild on next use
            raise

    def _forget(self) -> None:
        self._deleted = True
        self._slam = None

    def parse_step(self, raw: Mapping[str, Any]) -> Step:
        """The step as the model reads it, within the limits."""
        return self._limits.step(self.model, raw)

    def _append(
        self, slam: SLAM, steps: Sequence[Step], key: str | None = None, applied: Callable[[Step], None] | None = None
    ) -> KeyedRequest | None:
        """Check the limits, commit, then apply; what an earlier request with ``key`` made, if one did.

        SeqTaken (another writer got there first) leaves this engine caught up. Call with the lock held.
        """
        first = slam.steps
        for i, step in enumerate(steps):  # what only the session can judge, before anything is stored
            try:
                self.model.check(step, first + i)
            except InvalidInput as error:
                raise InvalidInput(f"data[{i}].{error}" if len(steps) > 1 else str(error)) from None
        self._limits.growth(first + 1, slam.landmark_ids, steps)
        self._limits.memory(slam.nbytes(steps))
        try:
            earlier = self._store.append_steps(self.id, first, [step.to_json() for step in steps], key)
        except SeqTaken:
            self._catch_up(slam)
            raise
        except SessionNotFound:
            self._forget()
            raise
        if earlier is not None:
            return earlier
        try:
            for step in steps:
                self._pose = slam.apply(step)
                if applied is not None:
                    applied(step)
                if self.followers:
                    self._tell(slam, step)
        except BaseException:
            self._slam = None  # the store holds steps this engine may lack: rebuild on next use
            raise
        finally:
            self._metrics.applied(len(steps))  # stored, so applied now or on the rebuild
        self._snapshot(slam, first)
        return None

    def _tell(self, slam: SLAM, step: Step) -> None:
        """What a step changed, for those who follow the session: the newest pose and the landmarks it sighted.
        (Every past pose moves a little too; a follower fetches the whole estimate when it needs it.)"""
        assert self._pose is not None
        k = slam.steps - 1  # the pose the step's sightings and loop closures were taken at
        closures = [[c.pose, k] for c in getattr(step, "loop_closures", ())]  # SE(2) steps have them
        update = {"steps": slam.steps, "pose": list(self._pose), "landmarks": slam.landmarks(sorted(step.landmarks)),
                  "loop_closures": closures}
        for follower in self.followers:
            follower(update)

    def follow(self, follower: Callable[[dict[str, Any]], None]) -> Callable[[], None]:
        """Tell ``follower`` of every step applied here from now on; returns the call that stops it."""
        self.followers = (*self.followers, follower)

        def stop() -> None:
            self.followers = tuple(f for f in self.followers if f is not follower)

        return stop

    def step(
        self, seq: int | None, step: Step, include_poses: bool = False, landmarks: Landmarks = "all"
    ) -> StepResult:
        """Apply the step at ``seq`` (None: the next), or answer its retry."""
        with self.locked():
            result = self._step(seq, step, include_poses, landmarks)
        # A retry of an older step is answered by a replay, outside the lock: other steps need not wait for it.
        return result or self._older(seq, step, include_poses, landmarks)  # type: ignore[arg-type]

    def _step(self, seq: int | None, step: Step, include_poses: bool, landmarks: Landmarks) -> StepResult | None:
        """``step``'s answer, or None for a retry of an older step (checked): see :meth:`_older`. Call locked."""
        slam = self._engine()
        n = slam.steps
        if seq is None or seq == n:
            try:
                self._append(slam, [step])
                assert self._pose is not None
                return _result(slam, self._pose, n, step, landmarks, include_poses)
            except SeqTaken:  # another replica stored step n first: ours may be its retry, else a conflict
                if seq is None:
                    raise SeqConflict(n, slam.steps, "was taken by another writer meanwhile") from None
                n = slam.steps
        if seq > n:
            raise SeqConflict(seq, n, "is ahead of the session")
        stored = self._store.get_step(self.id, seq)
        if stored is None or self.model.decode_step(stored) != step:
            raise SeqConflict(seq, n, "is taken by a different step")
        if seq == n - 1:
            assert self._pose is not None
            return _result(slam, self._pose, seq, step, landmarks, include_poses)
        return None

    def _older(self, seq: int, step: Step, include_poses: bool, landmarks: Landmarks) -> StepResult:
        """The answer to a retry of step ``seq``: a function of steps 0..seq only, and the engine is
        deterministic, so replaying them gives it again exactly."""
        prefix = self._store.load_steps(self.id, stop=seq + 1)
        if len(prefix) != seq + 1:
            raise SessionNotFound(self.id)  # deleted meanwhile
        old, pose = replay(self.model, prefix)
        assert pose is not None
        return _result(old, pose, seq, step, landmarks, include_poses)

    def stream(
        self, items: Sequence[tuple[int | None, Step | SlamError]], landmarks: Landmarks = "all"
    ) -> list[StepResult | SlamError]:
        """Each of ``items`` (a seq, and its step or the error its parse gave) answered as :meth:`step` would,
        in order. A run of next steps is committed at once (group commit: one transaction), then each is
        applied and answered; should the run not go as one, each goes on its own, as over HTTP."""
        out: list[StepResult | SlamError] = []
        with self.locked():
            i = 0
            while i < len(items):
                try:
                    slam = self._engine()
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

                    def answer(
                        step: Step, slam: SLAM = slam, n: int = n, answers: list[StepResult | SlamError] = answers
                    ) -> None:
                        assert self._pose is not None
                        answers.append(_result(slam, self._pose, n + len(answers), step, landmarks, False))

                    try:
                        self._append(slam, run, applied=answer)
                        out += answers
                        i += len(run)
                        continue
                    except (SlamError, SeqTaken):
                        pass  # nothing of the run was stored, or another writer's steps were caught up
                seq, item = items[i]
                try:
                    if isinstance(item, SlamError):
                        raise item
                    out.append(self._step(seq, item, False, landmarks) or self._older(seq, item, False, landmarks))  # type: ignore[arg-type]
                except SlamError as error:
                    out.append(error)
                    if isinstance(error, SessionNotFound):
                        out += [error] * (len(items) - i - 1)
                        break
                i += 1
        return out

    def append(self, steps: Sequence[Step], landmarks: Landmarks = "all", key: str | None = None) -> Estimate:
        """Append ``steps``, all or none; with an idempotency ``key`` the tenant used before, answer that
        request again."""
        with self.locked():
            slam = self._engine()
            if not steps:  # nothing to store: the estimate as it is
                return _estimate(slam, None, landmarks, steps)
            earlier = self._store.find_request(self.record.tenant, key) if key is not None else None
            if earlier is None:
                try:
                    earlier = self._append(slam, steps, key)
                except SeqTaken:
                    raise SeqConflict(slam.steps, slam.steps, "was taken by another writer meanwhile") from None
                if earlier is None:
                    return _estimate(slam, None, landmarks, steps)
            if earlier.session_id != self.id or earlier.first_seq is None or earlier.count != len(steps):
                raise IdempotencyConflict(
                    f"the Idempotency-Key was used for another request (session {earlier.session_id})"
                )
            stop = earlier.first_seq + earlier.count
            if stop == slam.steps:
                return _estimate(slam, None, landmarks, steps)
        # The first answer was the estimate after step stop - 1: a replay of the steps up to it gives it again.
        old, _ = replay(self.model, self._store.load_steps(self.id, stop=stop))
        return _estimate(old, None, landmarks, steps)

    def estimate(self, covariance: bool = False) -> Estimate:
        with self.locked():
            slam = self._engine()
            marginals = Covariance(slam.pose_covariance(), slam.landmark_covariances()) if covariance else None
            return _estimate(slam, marginals)

    def history(self) -> tuple[Estimate, list[Step]]:
        """The estimate and the stored steps it was made of, as one consistent read (an export's)."""
        with self.locked():
            slam = self._engine()
            steps = [self.model.decode_step(text) for text in self._store.load_steps(self.id, stop=slam.steps)]
            return _estimate(slam), steps

    def counts(self) -> Counts:
        with self.locked():
            slam = self._engine()
            return Counts(slam.steps, len(slam.landmark_ids))

    def information(self, limit: int) -> tuple[sp.csr_matrix, np.ndarray, list[str]]:
        """(Ω, ξ, landmark ids in their order), unless the session is above ``limit``."""
        with self.locked():
            slam = self._engine()
            information = getattr(slam, "information", None)
            if information is None:
                raise LimitExceeded("information_limit", f"the {self.model.name} model has no linear Ω and ξ to send")
            size = slam.steps + 1 + len(slam.landmark_ids)
            if size > limit:
                raise LimitExceeded(
                    "information_limit",
                    f"the session has {size} poses plus landmarks; dense Ω and ξ are served up to {limit}",
                )
            return (*information(), list(slam.landmark_ids))

    def delete(self) -> None:
        with self.locked():
            self._store.delete_session(self.id)
            self._deleted = True
            self._slam = None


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
