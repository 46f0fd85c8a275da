"""A live session: one engine, its lock, and the life of a step in it.

Order of a step: validate (the model's one typed parse, within the limits, and
its check against the session), resolve (what the model decides before the
step can be stored), commit it resolved to the store, then apply it to the
engine. So the engine never holds a step the store lacks, and a crash between
commit and answer leaves a stored step that the client's retry finds. The
limits and the commit see the resolved step; a replay applies it as committed.

Each session has its own lock, so steps to one session apply one at a time in
order while different sessions proceed in parallel. A request waits for that
lock a bounded time (then SessionBusy), and its body has been read and parsed
before it asks: a slow client holds no lock.

Replicas: where the store is not this process's alone (PostgreSQL), other
replicas may append or delete at any time. Before a session answers, its
engine reads the steps stored since it last looked (one query, which also finds
a session deleted elsewhere), so any replica answers as one that saw every
step; two replicas racing for one seq are arbitrated by the store (SeqTaken),
and the loser catches up and answers the winner's step as a retry or a 409.
"""

from __future__ import annotations

import json
import threading
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager, suppress
from typing import Any

import numpy as np
import scipy.sparse as sp

from .. import snapshots
from ..engine import SLAM, parse_settings
from ..engine.interface import Resolved, Step
from ..errors import (
    IdempotencyConflict,
    InvalidInput,
    LimitExceeded,
    SeqConflict,
    SessionBusy,
    SessionNotFound,
    SlamError,
)
from ..limits import Limits
from ..metrics import Metrics
from ..store import KeyedRequest, SeqTaken, SessionRecord, Store, StoreError
from . import stream
from .follow import Follower, Followers
from .journal import Journal
from .results import Counts, Covariance, Estimate, Landmarks, StepResult, estimate, step_result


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
        self._journal = Journal(store, record.id, self.model)
        self._limits = limits
        self._metrics = metrics or Metrics()
        self._lock = threading.Lock()
        self._lock_timeout = lock_timeout
        self._snapshot_every = snapshot_every  # steps between snapshots of the engine
        self._used = used  # told after each use, with the lock released: the registry keeps its engines in budget
        self.held = 0  # bytes of the engine as last used (0 while not loaded)
        self.followers = Followers(self.model)  # told of every step this process applies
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

    def _engine(self, current: bool = True) -> SLAM:
        """The engine with every stored step, replayed or caught up from the store. Call with the lock held.

        ``current`` False: an engine already held is taken as it is, even where another writer may
        have stored steps since (PostgreSQL), for a caller whose commit finds that out.
        """
        if self._deleted:
            raise SessionNotFound(self.id)
        if self._slam is None:
            self._slam, self._pose = self._restore()
            self._catch_up(self._slam)
        elif current and not self._store.exclusive:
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
            for step in self._journal.load(start=slam.steps):
                self._pose = slam.apply(step.step)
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
        self,
        slam: SLAM,
        steps: Sequence[Step],
        key: str | None = None,
        applied: Callable[[Resolved[Any]], None] | None = None,
    ) -> KeyedRequest | None:
        """Check, resolve, commit, then apply ``steps``; what an earlier request with ``key`` made, if one did.

        SeqTaken (another writer got there first) leaves this engine caught up. Call with the lock held.
        """
        first = slam.steps
        for i, step in enumerate(steps):  # what only the session can judge, before anything is stored
            try:
                self.model.check(step, first + i)
            except InvalidInput as error:
                raise InvalidInput(f"data[{i}].{error}" if len(steps) > 1 else str(error)) from None
        resolved = self.model.resolve(slam, steps)
        self._limits.growth(first + 1, slam.landmark_count, slam.knows, resolved)
        self._limits.memory(slam.nbytes([step.step for step in resolved]))
        try:
            earlier = self._journal.commit(first, resolved, key)
        except SeqTaken:
            self._catch_up(slam)
            raise
        except SessionNotFound:
            self._forget()
            raise
        if earlier is not None:
            return earlier
        try:
            for committed in resolved:
                self._pose = slam.apply(committed.step)
                if applied is not None:
                    applied(committed)
                if self.followers:
                    self.followers.tell(slam, self._pose, committed)
        except BaseException:
            self._slam = None  # the store holds steps this engine may lack: rebuild on next use
            raise
        finally:
            self._metrics.applied(len(steps))  # stored, so applied now or on the rebuild
        self._snapshot(slam, first)
        return None

    def follow(self, follower: Follower) -> Callable[[], None]:
        """Tell ``follower`` of every step applied here from now on; returns the call that stops it."""
        return self.followers.add(follower)

    def step(
        self, seq: int | None, step: Step, include_poses: bool = False, landmarks: Landmarks = "all"
    ) -> StepResult:
        """Apply the step at ``seq`` (None: the next), or answer its retry."""
        with self.locked():
            result = self._step(seq, step, include_poses, landmarks)
        # A retry of an older step is answered by a replay, outside the lock: other steps need not wait for it.
        return result or self._older(seq, include_poses, landmarks)  # type: ignore[arg-type]

    def _step(self, seq: int | None, step: Step, include_poses: bool, landmarks: Landmarks) -> StepResult | None:
        """``step``'s answer, or None for a retry of an older step (checked): see :meth:`_older`. Call locked.

        The next step goes to the store without asking first whether another writer stored steps
        since this engine last looked: the store takes a step only at the next free seq, and a
        session's seqs have no gaps, so a step it takes proves the engine current (one round trip to
        PostgreSQL, not two). Refused (SeqTaken, or a check that a staler engine may fail), the
        engine catches up and the step is judged again.
        """
        slam = self._engine(current=False)
        behind = not self._store.exclusive  # other writers' steps may be missing from it: not asked yet
        n = slam.steps
        if behind and seq is not None and seq > n:  # ahead of this engine, perhaps not of the store
            self._catch_up(slam)
            n, behind = slam.steps, False
        while seq is None or seq == n:
            try:
                done: list[Resolved[Any]] = []
                self._append(slam, [step], applied=done.append)
                assert self._pose is not None
                return step_result(slam, self._pose, n, done[0], landmarks, include_poses, self.model.outliers(slam, n))
            except SeqTaken:  # another writer stored step n first (caught up now): ours may be its retry
                if seq is None and not behind:
                    raise SeqConflict(n, slam.steps, "was taken by another writer meanwhile") from None
            except (InvalidInput, LimitExceeded):  # judged against this engine, which may lack steps
                if not behind:
                    raise
                self._catch_up(slam)
                if slam.steps == n:
                    raise
            n, behind = slam.steps, False
            if seq is not None:
                break
        if seq > n:
            raise SeqConflict(seq, n, "is ahead of the session")
        stored = self._journal.get(seq)
        if stored is None or stored.sent != step:  # a retry is what the client sent, whatever was decided
            raise SeqConflict(seq, n, "is taken by a different step")
        if seq == n - 1:
            assert self._pose is not None
            return step_result(slam, self._pose, seq, stored, landmarks, include_poses, self.model.outliers(slam, seq))
        return None

    def _older(self, seq: int, include_poses: bool, landmarks: Landmarks) -> StepResult:
        """The answer to a retry of step ``seq``: a function of steps 0..seq only, and the engine is
        deterministic, so replaying them gives it again exactly."""
        old, pose, steps = self._journal.replay(seq + 1)
        return step_result(old, pose, seq, steps[seq], landmarks, include_poses, self.model.outliers(old, seq))

    def stream(
        self, items: Sequence[tuple[int | None, Step | SlamError]], landmarks: Landmarks = "all"
    ) -> list[StepResult | SlamError]:
        """Each of ``items`` (a seq, and its step or the error its parse gave) answered as :meth:`step` would,
        in order, runs of next steps committed at once: see :mod:`.stream`."""
        with self.locked():
            return stream.answer(self, items, landmarks)

    def append(self, steps: Sequence[Step], landmarks: Landmarks = "all", key: str | None = None) -> Estimate:
        """Append ``steps``, all or none; with an idempotency ``key`` the tenant used before, answer that
        request again."""
        with self.locked():
            slam = self._engine()
            if not steps:  # nothing to store: the estimate as it is
                return estimate(slam, None, landmarks, outliers=self.model.outliers(slam))
            earlier = self._store.find_request(self.record.tenant, key) if key is not None else None
            if earlier is None:
                done: list[Resolved[Any]] = []
                try:
                    earlier = self._append(slam, steps, key, applied=done.append)
                except SeqTaken:
                    raise SeqConflict(slam.steps, slam.steps, "was taken by another writer meanwhile") from None
                if earlier is None:
                    return estimate(slam, None, landmarks, done, self.model.outliers(slam))
            if earlier.session_id != self.id or earlier.first_seq is None or earlier.count != len(steps):
                raise IdempotencyConflict(
                    f"the Idempotency-Key was used for another request (session {earlier.session_id})"
                )
            first, stop = earlier.first_seq, earlier.first_seq + earlier.count
            if stop == slam.steps:
                return estimate(slam, None, landmarks, self._journal.load(first, stop), self.model.outliers(slam))
        # The first answer was the estimate after step stop - 1: a replay of the steps up to it gives it again.
        old, _, committed = self._journal.replay(stop)
        return estimate(old, None, landmarks, committed[first:], self.model.outliers(old))

    def estimate(self, covariance: bool = False) -> Estimate:
        with self.locked():
            slam = self._engine()
            marginals = Covariance(slam.pose_covariance(), slam.landmark_covariances()) if covariance else None
            return estimate(slam, marginals, outliers=self.model.outliers(slam))

    def history(self) -> tuple[Estimate, list[Any]]:
        """The estimate and the steps it was made of (as applied: with what resolve decided), as one
        consistent read (an export's)."""
        with self.locked():
            slam = self._engine()
            return estimate(slam), [stored.step for stored in self._journal.load(stop=slam.steps)]

    def counts(self) -> Counts:
        with self.locked():
            slam = self._engine()
            return Counts(slam.steps, slam.landmark_count)

    def information(self, limit: int) -> tuple[sp.csr_matrix, np.ndarray, list[str]]:
        """(Ω, ξ, landmark ids in their order), unless the session's model has none or it is above ``limit``."""
        with self.locked():
            slam = self.model.linear(self._engine())  # UnsupportedByModel first: no limit would help
            size = slam.steps + 1 + len(slam.landmark_ids)
            if size > limit:
                raise LimitExceeded(
                    "information_limit",
                    f"the session has {size} poses plus landmarks; dense Ω and ξ are served up to {limit}",
                )
            return (*slam.information(), list(slam.landmark_ids))

    def delete(self) -> None:
        with self.locked():
            self._store.delete_session(self.id)
            self._deleted = True
            self._slam = None
