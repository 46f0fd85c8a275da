"""The frontier: the exact Gaussian over the newest pose and every landmark.

Eliminating every past pose from Ω μ = ξ leaves the marginal over
``f = (p_t, l_1, ..., l_L)``. A Kalman filter on it is exact for this linear
model (it *is* the batch solution, not an approximation of it), but a re-sighting
updates the whole covariance, O(L²). So the frontier is kept in two parts:

- the **prior** N(m₀, Σ₀) over f as it was at the last *fold* (:mod:`.prior`);
- the **active** Gaussian N(μ_a, P) over the variables touched since then: the
  newest pose, the pose at the fold (p₀ below), and every landmark sighted since.

Every constraint since the fold involves active variables only, so the passive
ones (b) still follow the prior's conditional given the old active ones (a):

    b | a  ~  N(m₀_b + C (a - m₀_a), ...),   C = Σ₀[b, a] Σ₀[a, a]⁻¹

which gives the mean of any landmark, exactly, in O(|a|). A passive landmark
that is sighted again joins the active set with its joint computed from that
conditional. When the active set grows past a bound, it is folded back into the
prior, which then holds the whole frontier at t.

How the prior holds Σ₀, and how it folds, is its own: dense
(:class:`~.dense_prior.DensePrior`) or a sparse factor of Ω
(:class:`~.sparse_prior.SparsePrior`). The frontier keeps what the active set
conditions on: the anchors a, Σ₀[a, a] and its inverse.

Index 0 of the prior is the pose; landmark i (0-based, by first sighting) is i + 1.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from .gaussian import Gaussian
from .prior import Prior

if TYPE_CHECKING:
    from .constraints import Constraints


class Frontier:
    def __init__(self, prior: Prior) -> None:
        self.prior = prior
        self.landmarks = prior.size - 1  # landmarks so far; those of index size - 1 on are active
        self._anchor_inv = self._anchor_cov = np.empty((0, 0))
        self._anchor_index = self._anchor_position = np.empty(0, dtype=np.intp)
        self.active = Gaussian()
        self.begin()

    # -- the active set ---------------------------------------------------------

    def begin(self) -> None:
        """Active = (p_t, p₀), the same variable twice until the first motion."""
        prior = self.prior
        self.active_limit = prior.active_limit
        room = self.active_limit + 1
        if len(self._anchor_inv) != room:
            self._anchor_inv = np.empty((room, room))  # Σ₀[anchor, anchor]⁻¹, leading block
            self._anchor_cov = np.empty((room, room))  # Σ₀[anchor, anchor], leading block
            self._anchor_index = np.empty(room, dtype=np.intp)  # prior indices of the old variables in the active set
            self._anchor_position = np.empty(room, dtype=np.intp)  # ... and their positions in it
        self._anchor_count = 0
        prior.clear_anchors()
        _, s = prior.anchor(0, self.anchors)
        m = prior.mean[0]
        self.active.clear()
        self.active.append(m, np.empty(0), s)
        self.active.append(m, np.array([s]), s)
        self._anchor_index[0], self._anchor_position[0] = 0, 1
        self._anchor_count = 1
        self._anchor_inv[0, 0] = 1.0 / s
        self._anchor_cov[0, 0] = s
        self._at: dict[int, int] = {}  # landmark -> position in the active set
        self._active_landmarks: list[int] = []  # the same pairs, as two lists ...
        self._active_positions: list[int] = []
        self._active_arrays: tuple[np.ndarray, np.ndarray] | None = None  # ... and as index arrays, once asked

    def pose(self) -> tuple[float, float]:
        x, y = self.active.mean[0].tolist()
        return x, y

    def move(self, dx: float, dy: float, variance: float) -> None:
        """p_{t+1} = p_t + (dx, dy): the old pose is marginalized for free."""
        self.active.shift(0, dx, dy, variance)

    def new_landmark(self, dx: float, dy: float, variance: float) -> int:
        """A first sighting ``l = p_t + (dx, dy)``; returns the landmark's index."""
        a = self.active
        mean, row = a.mean[0] + (dx, dy), a.row(0)
        self._enter(self.landmarks, a.append(mean, row, row[0] + variance))
        self.landmarks += 1
        return self.landmarks - 1

    def position(self, landmark: int) -> int:
        """The landmark's position in the active set, activating it if it is passive."""
        at = self._at.get(landmark)
        if at is None:
            at = self._activate(landmark + 1)
            self._enter(landmark, at)
        return at

    def _enter(self, landmark: int, position: int) -> None:
        self._at[landmark] = position
        self._active_landmarks.append(landmark)
        self._active_positions.append(position)
        self._active_arrays = None

    def active_index(self) -> tuple[np.ndarray, np.ndarray]:
        """The active landmarks and their positions in the active set, as index arrays."""
        if self._active_arrays is None:
            self._active_arrays = (np.array(self._active_landmarks, dtype=np.intp),
                                   np.array(self._active_positions, dtype=np.intp))
        return self._active_arrays

    def observe(self, positions: list[int], z: list[tuple[float, float]], variance: list[float]) -> None:
        """Re-sightings ``l - p_t = z`` of active landmarks (positions in the active set)."""
        self.active.observe(positions, z, variance)

    def _activate(self, i: int) -> int:
        """Bring prior variable i into the active set with its exact joint.

        With c = Σ₀[i, a] Σ₀[a, a]⁻¹: mean m₀_i + c (μ_a - m₀_a), covariance with
        the active set c P[a, :], variance Σ₀_ii - c Σ₀[a, i] + c P[a, a] cᵀ.
        """
        a, anchor, at, prior = self.active, self.anchors, self.anchor_at, self.prior
        k = self._anchor_count
        b, variance = prior.anchor(i, anchor)
        c = b @ self._anchor_inv[:k, :k]
        conditional = variance - c @ b
        m0 = prior.mean
        mean = m0[i] + c @ (a.mean[at] - m0[anchor])
        spread = np.zeros(a.size)  # c scattered over the active set: one contiguous matvec
        spread[at] = c
        row = a.dot(spread)
        position = a.append(mean, row, conditional + row[at] @ c)
        # Σ₀[anchor, anchor] and its inverse grown by one row and column (the bordering formula)
        if k == len(self._anchor_inv):
            self._anchor_inv = grown(self._anchor_inv, (2 * k, 2 * k))
            self._anchor_cov = grown(self._anchor_cov, (2 * k, 2 * k))
            self._anchor_index = np.concatenate((self._anchor_index, np.empty(k, dtype=np.intp)))
            self._anchor_position = np.concatenate((self._anchor_position, np.empty(k, dtype=np.intp)))
        inv = self._anchor_inv
        scaled = c / conditional
        inv[:k, :k] += np.multiply.outer(scaled, c)
        inv[:k, k] = inv[k, :k] = -scaled
        inv[k, k] = 1.0 / conditional
        cov = self._anchor_cov
        cov[:k, k] = cov[k, :k] = b
        cov[k, k] = variance
        self._anchor_index[k], self._anchor_position[k] = i, position
        self._anchor_count = k + 1
        return position

    @property
    def anchors(self) -> np.ndarray:
        """The prior indices of the old variables in the active set (a view: read it, do not keep it)."""
        return self._anchor_index[: self._anchor_count]

    @property
    def anchor_at(self) -> np.ndarray:
        """Their positions in the active set (a view, likewise)."""
        return self._anchor_position[: self._anchor_count]

    @property
    def anchor_inverse(self) -> np.ndarray:
        """W = Σ₀[a, a]⁻¹."""
        k = self._anchor_count
        return self._anchor_inv[:k, :k]

    @property
    def anchor_block(self) -> np.ndarray:
        """Σ₀[a, a], as the anchors' activations found it."""
        k = self._anchor_count
        return self._anchor_cov[:k, :k]

    # -- the whole frontier ------------------------------------------------------

    def _shift(self) -> np.ndarray:
        """W (μ_a - m₀_a): what the data since the fold moved the anchors by, through W."""
        return self.anchor_inverse @ (self.active.mean[self.anchor_at] - self.prior.mean[self.anchors])

    def drift(self) -> float:
        """How far every passive landmark's mean can have moved from its prior mean, per unit of its prior σ:
        with Δ = μ_a - m₀_a per axis and W = Σ₀[a, a]⁻¹, a passive b's mean is m₀_b + Σ₀[b, a] W Δ, and by
        Cauchy-Schwarz in W's metric (Σ₀[b, a] W Σ₀[a, b] ≤ Σ₀_bb, a Schur complement)

            |mean_b - m₀_b| ≤ √Σ₀_bb · √(Σ_axes Δᵀ W Δ)

        which this answers the second factor of, in O(|a|²). Read only."""
        delta = self.active.mean[self.anchor_at] - self.prior.mean[self.anchors]
        return math.sqrt(max(float(np.einsum("ij,ij->", delta, self.anchor_inverse @ delta)), 0.0))

    def prior_landmarks(self) -> int:
        """Landmarks held by the prior (indices below it): the passive ones, and those activated since."""
        return self.prior.size - 1

    def landmark_means(self) -> np.ndarray:
        """(L, 2): every landmark's mean, passive ones from the conditional on a."""
        means = np.empty((self.landmarks, 2))
        means[: self.prior.size - 1] = self.prior.shifted(self._shift())
        landmarks, positions = self.active_index()
        means[landmarks] = self.active.mean[positions]
        return means

    def landmark_means_of(self, landmarks: Sequence[int]) -> np.ndarray:
        """(len(landmarks), 2): the means of just these landmarks, in O(|a|) each.

        The same conditional as :meth:`landmark_means`, row by row: equal to it up
        to the order in which a matrix product adds its terms.
        """
        at = self._at
        held = [at.get(j, -1) for j in landmarks]  # positions in the active set; -1: passive
        means = self.active.mean[held]  # a passive row's is overwritten below
        passive = [r for r, p in enumerate(held) if p < 0]
        if passive:
            j = np.array([landmarks[r] + 1 for r in passive], dtype=np.intp)
            assert j.max() < self.prior.size  # a passive landmark is in the prior
            means[passive] = self.prior.shifted_of(j, self._shift())
        return means

    def landmark_variances(self, problem: Constraints) -> np.ndarray:
        """(L,): every landmark's marginal variance (per axis; the axes share it)."""
        return self.prior.landmark_variances(self, problem)

    def pose_variance(self) -> float:
        return float(self.active.row(0)[0])

    def nbytes(self) -> int:
        """Bytes of the arrays held (allocated capacity, touched or not)."""
        return self.prior.nbytes() + self._anchor_inv.nbytes + self._anchor_cov.nbytes + self.active.nbytes()

    def nbytes_with(self, landmarks: int, sightings: int, ceiling: int) -> int:
        """An upper bound on :meth:`nbytes` once the map holds ``landmarks`` landmarks (no more than
        ``ceiling`` of them in a prior that folds in place) and the active set has taken ``sightings``
        more variables."""
        active = max(self.active.size + sightings, len(self._anchor_inv))
        return (self.nbytes() - self.active.nbytes() + self.prior.nbytes_grown(landmarks, ceiling, sightings, active)
                + self.active.nbytes_with(self.active.size + sightings))

    @property
    def full(self) -> bool:
        """Whether the active set has grown past its bound: time to fold."""
        return self.active.size > self.active_limit

    def maintain(self) -> None:
        """After each step: the prior pays a share of what its last fold owes."""
        self.prior.maintain()

    def fold(self, problem: Constraints) -> Frontier:
        """The active set folded into the prior, which then holds the whole frontier at t (the
        prior's own way; see :meth:`.prior.Prior.fold`)."""
        return self.prior.fold(self, problem)

    def joint_covariance(self, landmarks: list[int]) -> np.ndarray:
        """The per-axis covariance of (p_t, l_landmarks...), (n + 1, n + 1), read only.

        Active variables' entries are P's; a passive landmark b's come from the prior's
        conditional on the anchors a as :meth:`_activate` finds them, c = Σ₀[b, a] Σ₀[a, a]⁻¹:
        cov(b, v) = c P[a, v] for an active v, and for passive b, b'

            cov(b, b') = Σ₀[b, b'] - c Σ₀[a, b'] + c P[a, a] c'ᵀ.
        """
        a, at = self.active, self._at
        rows = [r + 1 for r, j in enumerate(landmarks) if j in at]
        passive = np.array([r + 1 for r, j in enumerate(landmarks) if j not in at], dtype=np.intp)
        on = np.array([0, *rows], dtype=np.intp)  # the pose, then the active landmarks: their rows here ...
        held = np.array([0] + [at[landmarks[r - 1]] for r in rows], dtype=np.intp)  # ... and in P
        out = np.empty((len(landmarks) + 1, len(landmarks) + 1))
        out[np.ix_(on, on)] = a.rows(held)[:, held]
        if len(passive):
            b, own = self.prior.block([landmarks[r - 1] + 1 for r in passive.tolist()], self.anchors)
            c = b @ self.anchor_inverse
            cross = c @ a.rows(np.array(self.anchor_at, dtype=np.intp))  # cov(b, every active variable)
            out[np.ix_(passive, on)] = cross[:, held]
            out[np.ix_(on, passive)] = cross[:, held].T
            out[np.ix_(passive, passive)] = own - c @ b.T + cross[:, self.anchor_at] @ c.T
        return out



def grown(array: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """A larger array with ``array`` in its leading block."""
    larger = np.empty(shape)
    larger[: array.shape[0], : array.shape[1]] = array
    return larger
