"""Online Graph SLAM: the notebook's μ = Ω⁻¹ξ, exact after every step.

The state is two things: the constraints so far (the problem) and the frontier,
the exact Gaussian over the newest pose and the landmarks (the solver's state).
A step costs what its sightings touch, not what the map holds in poses; the
whole trajectory is recovered on demand from a tridiagonal system.

For readers who know the literature: the frontier is EKF-SLAM's state (the
newest pose and every landmark, in moment form), which for this linear model is
not an approximation but the batch solution with the past poses eliminated
(Thrun and Montemerlo's GraphSLAM reduces to it). Its active set and folds are
close to Guivant and Nebot's compressed filter (CEKF, 2001): updates confined
to what was touched since the last fold, then one global update, here spread
over the following steps. It differs in being exact at every step (a passive
landmark is read through the prior's conditional, never held stale), and in
keeping the constraints, so that the trajectory (a Rauch-Tung-Striebel-like
backward solve given the landmarks) and Ω, ξ are there on demand.

The prior comes in two kinds, chosen at a fold by the map's size (the answers
are exact either way): dense (Σ₀, :mod:`.dense_prior`) while there are at most
``SPARSE_ABOVE`` landmarks, then sparse for good (Ω of the whole problem
factored in nested-dissection order, :mod:`.sparse_prior`): 8 L² bytes
against about 8 · 5 n log₂ n, and a fold that factors Ω anew instead of an
O(L² |a|) update. Both answer one interface (:mod:`.prior`), which the frontier
holds; what differs between them is asked of the prior, never decided here.
"""

from __future__ import annotations

import sys
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ...errors import InvalidInput
from ..validation import LandmarkId
from .constraints import Constraints
from .dense_prior import ACTIVE_LIMIT, DensePrior
from .frontier import Frontier
from .settings import Settings, Step
from .sparse_prior import SparsePrior

PRIOR_WEIGHT = 1.0  # p_0 pinned to the initial pose with weight 1, as in the notebook
CONSTRAINT_BYTES = 2 * 5 * 8  # a sighting's five numbers, twice over for array.array's headroom
_ID_BYTES = 200  # a new id in the index (dict slot, list slot, the id itself), generously
# Landmarks beyond which a fold makes the prior sparse (Ω factored) rather than dense (Σ₀): a dense
# prior costs 8 L² bytes and O(L² |a|) a fold, a sparse one a factorization of the whole problem.
SPARSE_ABOVE = 2000  # W3 (2,000 landmarks) stays dense; 80 MiB holds a dense Σ₀ up to 2,048


class GraphSLAM:
    """Incremental, exact Graph SLAM over points (no heading).

    >>> slam = GraphSLAM(world_size=100.0, motion_noise=2.0, measurement_noise=2.0)
    >>> slam.step([(1, 19.46, 23.84)], (-12.26, -15.80))
    (37.74, 34.2)
    """

    def __init__(
        self,
        world_size: float = 100.0,
        motion_noise: float = 2.0,
        measurement_noise: float = 2.0,
        *,
        initial_pose: tuple[float, float] | None = None,
        noise_model: str = "seed",
        active_limit: int = ACTIVE_LIMIT,
        sparse_above: int = SPARSE_ABOVE,
        sparse_active_limit: int | None = None,
    ) -> None:
        """``active_limit``, ``sparse_above`` and ``sparse_active_limit`` tune the solver's speed
        and memory (see :mod:`.dense_prior`, :mod:`.sparse_prior`), never its answer."""
        self.settings = Settings(world_size, motion_noise, measurement_noise, initial_pose, noise_model)
        if sparse_above < 0:  # 0 is the least: sparse from the first fold on
            raise InvalidInput(f"sparse_above must be at least 0, got {sparse_above!r}")
        self._constraints = Constraints(self.settings.start, PRIOR_WEIGHT)
        self._frontier = Frontier(DensePrior(self.settings.start, 1.0 / PRIOR_WEIGHT, active_limit))
        self.sparse_above, self.sparse_active_limit = sparse_above, sparse_active_limit
        self._index: dict[LandmarkId, int] = {}  # landmark id -> 0-based landmark index
        self._ids: list[LandmarkId] = []
        # landmarks() as last computed; a motion alone moves no landmark, so a step
        # without sightings keeps it (unless it folds: then its floats are recomputed)
        self._estimates: dict[LandmarkId, tuple[float, float]] | None = {}

    @property
    def steps(self) -> int:
        return self._constraints.steps

    @property
    def landmark_ids(self) -> list[LandmarkId]:
        """Landmark ids in the order they were first seen."""
        return list(self._ids)

    def landmark_ids_since(self, count: int) -> list[LandmarkId]:
        """The ids of the landmarks first seen after the first ``count``, in that order."""
        return self._ids[count:]

    @property
    def frontier(self) -> Frontier:
        """The exact Gaussian over the newest pose and the landmarks, to read (data association's
        candidates): a caller that changes it changes the answer."""
        return self._frontier

    @property
    def landmark_count(self) -> int:
        return len(self._ids)

    def knows(self, landmark: LandmarkId) -> bool:
        """Whether ``landmark`` was sighted."""
        return landmark in self._index

    def step(
        self,
        measurements: Iterable[Sequence[Any]],
        motion: tuple[float, float],
        motion_noise: float | None = None,
    ) -> tuple[float, float]:
        """Apply step k (sightings at p_k, then the motion to p_{k+1}); return p_{k+1}.

        Raises :class:`~slam_service.engine.InvalidInput` (a ValueError) naming the
        bad field, before anything changes.
        """
        return self.apply(self.settings.parse_step(measurements, motion, motion_noise))

    def apply(self, step: Step) -> tuple[float, float]:
        """Apply a step already validated by ``settings.parse_step``; return p_{k+1}."""
        frontier, constraints, index = self._frontier, self._constraints, self._index
        seen, z, variance, js = [], [], [], []
        for landmark, dx, dy, r, _ in step.measurements:  # unpacked: a field by name costs a call each
            j = index.get(landmark)
            if j is None:
                j = index[landmark] = frontier.new_landmark(dx, dy, r)
                self._ids.append(landmark)
            else:
                seen.append(frontier.position(j))
                z.append((dx, dy))
                variance.append(r)
            js.append(j)
        if js:
            _, dxs, dys, variances, _ = zip(*step.measurements, strict=True)
            constraints.add_sightings(constraints.steps, js, dxs, dys, [1.0 / r for r in variances])
        if seen:
            frontier.observe(seen, z, variance)
        frontier.move(step.dx, step.dy, step.variance)
        constraints.add_motion(step.dx, step.dy, 1.0 / step.variance)
        frontier.maintain()
        folded = self._folds(frontier)
        if folded:
            self._frontier = self._folded()
        if folded or step.measurements:
            self._estimates = None
        return self._frontier.pose()

    @property
    def sparse(self) -> bool:
        """Whether the prior is sparse (Ω factored) rather than dense (Σ₀): for reports; the
        solver asks the prior itself."""
        return isinstance(self._frontier.prior, SparsePrior)

    def _folds_sparse(self, landmarks: int) -> bool:
        """Whether a fold with this many landmarks leaves a sparse prior. Landmarks are never
        removed, so from the first such fold on every fold does: sparse for good."""
        return landmarks > self.sparse_above

    def _folds(self, frontier: Frontier) -> bool:
        """Whether to fold now. Past its bound the active set is folded, but into a dense prior only once
        the map holds more than twice the bound's landmarks: until then the whole frontier (at most 2 |a| + 2
        variables) is cheaper kept active, an EKF, than folded into a prior it would refill from."""
        landmarks = len(self._ids)
        return frontier.full and (self._folds_sparse(landmarks) or landmarks > 2 * frontier.active_limit)

    def _folded(self) -> Frontier:
        """The frontier with its active set folded into the prior: the first fold past
        ``sparse_above`` landmarks starts a sparse prior, every other is the prior's own."""
        landmarks = len(self._ids)
        if self._folds_sparse(landmarks) and not self._folds_sparse(self._frontier.prior.size - 1):
            return Frontier(SparsePrior.of(self._constraints, landmarks, self.sparse_active_limit))
        return self._frontier.fold(self._constraints)

    def poses(self) -> np.ndarray:
        """Every pose's estimate, shape (steps + 1, 2), in step order."""
        return self._trajectory(self._frontier.landmark_means())

    def _trajectory(self, landmarks: np.ndarray) -> np.ndarray:
        poses = self._constraints.poses(landmarks)
        # The newest pose as the frontier holds it (and step() returned it): the
        # tridiagonal solve gives the same value up to its last bit, and one
        # estimate must not be answered as two.
        poses[-1] = self._frontier.pose()
        return poses

    def landmarks(self, ids: Iterable[LandmarkId] | None = None) -> dict[LandmarkId, tuple[float, float]]:
        """Landmark id -> estimate (x, y): every landmark, or just ``ids``.

        Just some (say, the ones a step sighted) costs O(|a|) each, not O(L |a|):
        the same conditional, equal to the full read up to the order of a sum.
        Raises KeyError naming an id that was never sighted.
        """
        if ids is not None:
            wanted = list(dict.fromkeys(ids))
            index = self._index
            try:
                at = [index[i] for i in wanted]
            except KeyError as missing:
                raise KeyError(f"landmark {missing.args[0]!r} was never sighted") from None
            if self._estimates is not None:
                return {i: self._estimates[i] for i in wanted}
            return dict(zip(wanted, map(tuple, self._frontier.landmark_means_of(at).tolist()), strict=True))
        if self._estimates is None:
            self._estimates = dict(zip(self._ids, map(tuple, self._frontier.landmark_means().tolist()), strict=False))
        return dict(self._estimates)  # a copy: the caller may change it

    def nbytes(self, step: Step | None = None) -> int:
        """Bytes the engine holds: its arrays' allocated capacity and the landmark ids.

        With ``step`` (parsed, not applied): an upper bound on what it would hold
        once that step is applied and its landmarks folded into the prior, so that
        a memory limit can refuse a step before anything changes.
        """
        ids = sys.getsizeof(self._index) + sys.getsizeof(self._ids)
        ids += sum(sys.getsizeof(i) for i in self._ids[-1:]) * len(self._ids)  # ids alike in size
        held = self._constraints.nbytes() + ids
        if step is None:
            return held + self._frontier.nbytes()
        new = len({m.landmark for m in step.measurements if m.landmark not in self._index})
        grown = CONSTRAINT_BYTES * (len(step.measurements) + 1) + _ID_BYTES * new
        frontier, landmarks = self._frontier, len(self._ids) + new
        # a prior grows in place only by a dense fold, and folds past sparse_above are sparse
        bound = frontier.nbytes_with(landmarks, len(step.measurements), self.sparse_above)
        if frontier.active.size + len(step.measurements) > frontier.active_limit and self._folds_sparse(landmarks):
            variables = self.steps + 2 + landmarks  # a fold into a sparse prior
            bound = max(bound, SparsePrior.estimate(variables, landmarks, self.sparse_active_limit))
        return held + grown + bound

    def mu(self) -> np.ndarray:
        """μ in the notebook's layout: x0, y0, x1, y1, ..., then landmarks by first sighting."""
        landmarks = self._frontier.landmark_means()
        return np.concatenate((self._trajectory(landmarks).ravel(), landmarks.ravel()))

    def pose_covariance(self, k: int = -1) -> np.ndarray:
        """The exact 2x2 marginal covariance of pose k (default: the newest).

        The newest pose's comes from the frontier in O(1); a past pose's is
        ``(Ω⁻¹)_kk I₂``, from a sparse factorization of Ω (once per call).
        """
        n = self.steps + 1
        if not -n <= k < n:
            raise IndexError(f"pose {k} out of range: the session has {n} poses")
        k %= n
        if k == n - 1:
            variance = self._frontier.pose_variance()
        else:
            omega, _ = self._constraints.axis_information(len(self._ids))
            unit = np.zeros(omega.shape[0])
            unit[k] = 1.0
            variance = float(spla.splu(omega.tocsc()).solve(unit)[k])
        return variance * np.eye(2)

    def landmark_covariances(self) -> dict[LandmarkId, np.ndarray]:
        """Landmark id -> its exact 2x2 marginal covariance (σ² I₂: the axes share Ω).

        Over a sparse prior, ``(Ω⁻¹)_jj = |L⁻¹ e_j|²`` from a factorization of the
        whole problem (once per call): O(L path), seconds for tens of thousands.
        """
        eye = np.eye(2)
        variances = self._frontier.landmark_variances(self._constraints).tolist()
        return {i: v * eye for i, v in zip(self._ids, variances, strict=False)}

    def information(self) -> tuple[sp.csr_matrix, np.ndarray]:
        """(Ω, ξ) in the layout of :meth:`mu`; ``Ω μ = ξ``."""
        return self._constraints.information(len(self._ids))

    def joint_covariance(self, ids: Sequence[LandmarkId]) -> np.ndarray:
        """The exact covariance of (p_t, l_ids...), the newest pose then these landmarks, x and y of
        each: Σ ⊗ I₂ in that interleaved order, from the frontier without changing it (nothing is
        activated). Raises KeyError naming an id that was never sighted."""
        index = self._index
        missing = [i for i in ids if i not in index]
        if missing:
            raise KeyError(f"landmark {missing[0]!r} was never sighted")
        return np.kron(self._frontier.joint_covariance([index[i] for i in ids]), np.eye(2))

    def pose(self) -> tuple[float, float]:
        """The newest pose's estimate, in O(1) (what :meth:`apply` returned)."""
        return self._frontier.pose()

    def pose_variance(self) -> float:
        """The newest pose's marginal variance per axis, in O(1)."""
        return self._frontier.pose_variance()
