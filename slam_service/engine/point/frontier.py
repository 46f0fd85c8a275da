"""The frontier: the exact Gaussian over the newest pose and every landmark.

Eliminating every past pose from Ω μ = ξ leaves the marginal over
``f = (p_t, l_1, ..., l_L)``. A Kalman filter on it is exact for this linear
model (it *is* the batch solution, not an approximation of it), but a re-sighting
updates the whole covariance, O(L²). So the frontier is kept in two parts:

- the **prior** N(m₀, Σ₀) over f as it was at the last *fold*;
- the **active** Gaussian N(μ_a, P) over the variables touched since then: the
  newest pose, the pose at the fold (p₀ below), and every landmark sighted since.

Every constraint since the fold involves active variables only, so the passive
ones (b) still follow the prior's conditional given the old active ones (a):

    b | a  ~  N(m₀_b + C (a - m₀_a), ...),   C = Σ₀[b, a] Σ₀[a, a]⁻¹

which gives the mean of any landmark, exactly, in O(|a|). A passive landmark
that is sighted again joins the active set with its joint computed from that
conditional. When the active set grows past a bound, it is folded back into the
prior with one rank-|a| update, ``Σ₀ ← Σ₀ - C (Σ₀[a,a] - P[a,a]) Cᵀ``: one pass
over the O(L²) matrix for many sightings instead of one per sighting.

That update is ``Rᵀ M R`` with R = Σ₀[a, :], D = Σ₀[a,a] - P[a,a] (what the data
since the fold took from the old active variables) and M = Σ₀[a,a]⁻¹ D Σ₀[a,a]⁻¹; it
is spread over the next steps (``FOLD_STEPS``) a block of rows at a time, so no
step pays for a whole pass: a row of the new prior that is still owed its share
is corrected when it is read, in O(L |a|).

Index 0 of the prior is the pose; landmark i (0-based, by first sighting) is i + 1.

What the active set asks of the prior (a row of Σ₀ against the anchors, the
conditional means) goes through the ``_prior_*`` methods; here Σ₀ is dense,
:class:`~.sparse_frontier.SparseFrontier` answers them from a sparse factor of Ω.
"""

from __future__ import annotations

import numpy as np

from .gaussian import Gaussian

ACTIVE_LIMIT = 128  # active variables before a fold; trades O(|a|²) steps against O(L²|a|) folds
FOLD_STEPS = 48  # steps over which a fold's O(L²|a|) update is spread; less than a window lasts


class Frontier:
    def __init__(self, pose: tuple[float, float], variance: float, active_limit: int = ACTIVE_LIMIT):
        self.active_limit = active_limit
        self._m0 = np.zeros((16, 2))
        self._s0 = np.zeros((16, 16))
        self._m0[0] = pose
        self._s0[0, 0] = variance
        self._folded = 1  # variables in the prior: the pose and landmarks 0 .. folded - 2
        self._landmarks = 0
        self._anchor_rows = np.empty((0, 0))
        self._owed: _Owed | None = None  # the part of the last fold not yet applied to Σ₀
        self._start()

    def _start(self) -> None:
        self._anchor_inv = self._anchor_cov = np.empty((0, 0))
        self.active = Gaussian()
        self._begin()

    # -- the active set ---------------------------------------------------------

    def _begin(self) -> None:
        """Active = (p_t, p₀), the same variable twice until the first motion."""
        self._anchor: list[int] = []  # prior indices of the old variables in the active set ...
        self._clear_anchors()
        _, s = self._prior_anchor(0)
        m = self._m0[0]
        self.active.clear()
        self.active.append(m, np.empty(0), s)
        self.active.append(m, np.array([s]), s)
        self._anchor.append(0)
        self._anchor_at = [1]  # ... and their positions in it
        room = self.active_limit + 1
        if len(self._anchor_inv) != room:
            self._anchor_inv = np.empty((room, room))  # Σ₀[anchor, anchor]⁻¹, leading block
            self._anchor_cov = np.empty((room, room))  # Σ₀[anchor, anchor], leading block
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
        self._enter(self._landmarks, a.append(mean, row, row[0] + variance))
        self._landmarks += 1
        return self._landmarks - 1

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

    def _active_index(self) -> tuple[np.ndarray, np.ndarray]:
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
        a, anchor, at = self.active, self._anchor, self._anchor_at
        k = len(anchor)
        b, variance = self._prior_anchor(i)
        c = b @ self._anchor_inv[:k, :k]
        conditional = variance - c @ b
        mean = self._m0[i] + c @ (a.mean[at] - self._m0[anchor])
        spread = np.zeros(a.size)  # c scattered over the active set: one contiguous matvec
        spread[at] = c
        row = a.dot(spread)
        position = a.append(mean, row, conditional + row[at] @ c)
        # Σ₀[anchor, anchor] and its inverse grown by one row and column (the bordering formula)
        if k == len(self._anchor_inv):
            self._anchor_inv = _grown(self._anchor_inv, (2 * k, 2 * k))
            self._anchor_cov = _grown(self._anchor_cov, (2 * k, 2 * k))
        inv = self._anchor_inv
        inv[:k, :k] += np.multiply.outer(c / conditional, c)
        inv[:k, k] = inv[k, :k] = -c / conditional
        inv[k, k] = 1.0 / conditional
        cov = self._anchor_cov
        cov[:k, k] = cov[k, :k] = b
        cov[k, k] = variance
        anchor.append(i)
        at.append(position)
        return position

    # -- the prior: Σ₀ held dense (a subclass may hold it otherwise) ---------------

    def _clear_anchors(self) -> None:
        """Forget the anchors' rows of Σ₀ (a new active set begins)."""
        room = self.active_limit + 1
        if self._anchor_rows.shape != (room, len(self._s0)):
            self._anchor_rows = np.empty((room, len(self._s0)))  # Σ₀[anchor, :], row by row

    def _prior_anchor(self, i: int) -> tuple[np.ndarray, float]:
        """(Σ₀[i, anchors so far], Σ₀_ii); i's row is kept, for it is the next anchor."""
        row = self._prior_row(i)  # Σ₀ is symmetric: a row is a column, and contiguous
        k = len(self._anchor)
        if k == len(self._anchor_rows):
            self._anchor_rows = _grown(self._anchor_rows, (2 * k, self._anchor_rows.shape[1]))
        self._anchor_rows[k] = row
        return row[self._anchor], float(row[i])

    def _prior_shifted(self, shift: np.ndarray) -> np.ndarray:
        """(folded - 1, 2): ``m₀_b + Σ₀[b, a] shift`` for every landmark b in the prior."""
        n, k = self._folded, len(self._anchor)
        return self._m0[1:n] + self._anchor_rows[:k, 1:n].T @ shift

    def _prior_shifted_of(self, i: np.ndarray, shift: np.ndarray) -> np.ndarray:
        """The same for prior variables ``i`` alone, in O(|a|) each."""
        return self._m0[i] + self._anchor_rows[: len(self._anchor), i].T @ shift

    # -- the whole frontier ------------------------------------------------------

    def _gain(self) -> np.ndarray:
        """C = Σ₀[:, a] Σ₀[a, a]⁻¹ over the prior's variables (rows of a are e_a)."""
        k = len(self._anchor)
        return self._anchor_rows[:k, : self._folded].T @ self._anchor_inv[:k, :k]

    def landmark_means(self) -> np.ndarray:
        """(L, 2): every landmark's mean, passive ones from the conditional on a."""
        n = self._folded
        a, anchor = self.active, self._anchor
        k = len(anchor)
        shift = self._anchor_inv[:k, :k] @ (a.mean[self._anchor_at] - self._m0[anchor])
        means = np.empty((self._landmarks, 2))
        means[: n - 1] = self._prior_shifted(shift)
        landmarks, positions = self._active_index()
        means[landmarks] = a.mean[positions]
        return means

    def landmark_means_of(self, landmarks: np.ndarray) -> np.ndarray:
        """(len(landmarks), 2): the means of just these landmarks, in O(|a|) each.

        The same conditional as :meth:`landmark_means`, row by row: equal to it up
        to the order in which a matrix product adds its terms.
        """
        a, anchor, n = self.active, self._anchor, self._folded
        k = len(anchor)
        means = np.empty((len(landmarks), 2))
        passive = []
        for row, j in enumerate(landmarks.tolist()):
            at = self._at.get(j)
            if at is None:
                passive.append(row)
            else:
                means[row] = a.mean[at]
        if passive:
            j = landmarks[passive] + 1
            assert (j < n).all()  # a passive landmark is in the prior
            shift = self._anchor_inv[:k, :k] @ (a.mean[self._anchor_at] - self._m0[anchor])
            means[passive] = self._prior_shifted_of(j, shift)
        return means

    def nbytes(self) -> int:
        """Bytes of the arrays held (allocated capacity, touched or not)."""
        held = (self._m0, self._s0, self._anchor_rows, self._anchor_inv, self._anchor_cov)
        owed = 0 if self._owed is None else self._owed.nbytes()
        return sum(x.nbytes for x in held) + owed + self.active.nbytes()

    def nbytes_with(self, landmarks: int, sightings: int) -> int:
        """An upper bound on :meth:`nbytes` once the prior has room for this many
        landmarks and the active set has taken ``sightings`` more variables."""
        capacity = _doubled(self._s0.shape[0], landmarks + 1)
        grown = 8 * (capacity * capacity + 2 * capacity) - self._s0.nbytes - self._m0.nbytes
        # the anchors' rows and a fold's R are |a| x capacity, |a| at most the active set's size
        active = max(self.active.size + sightings, len(self._anchor_inv))
        wide = 8 * (2 * active * capacity + 6 * active * active)
        return (self.nbytes() - self.active.nbytes() + grown + wide
                + self.active.nbytes_with(self.active.size + sightings))

    def landmark_variances(self) -> np.ndarray:
        """(L,): every landmark's marginal variance (per axis; the axes share it).

        Passive: ``Σ₀_ii - c_i (Σ₀[a,a] - P[a,a]) c_iᵀ``, the prior's less what the
        data since the fold took from the old active variables.
        """
        n, a = self._folded, self.active
        at = np.array(self._anchor_at)
        c = self._gain()[1:]
        cov = a.cov
        taken = self._anchor_block() - cov[np.ix_(at, at)]
        diagonal = np.diagonal(self._s0)[:n].copy()
        if self._owed is not None:
            self._owed.correct_diagonal(diagonal)
        variances = np.empty(self._landmarks)
        variances[: n - 1] = diagonal[1:] - np.einsum("ij,ij->i", c @ taken, c)
        landmarks, positions = self._active_index()
        variances[landmarks] = cov[positions, positions]
        return variances

    def pose_variance(self) -> float:
        return float(self.active.row(0)[0])

    def _prior_row(self, i: int) -> np.ndarray:
        row = self._s0[i]
        return row if self._owed is None else self._owed.correct_row(i, row)

    def _anchor_block(self) -> np.ndarray:
        """Σ₀[a, a], as the anchors' activations found it."""
        k = len(self._anchor)
        return self._anchor_cov[:k, :k]

    @property
    def full(self) -> bool:
        """Whether the active set has grown past its bound: time to fold."""
        return self.active.size > self.active_limit

    def maintain(self) -> None:
        """After each step: pay a share of the fold owed."""
        if self._owed is not None and self._owed.apply(self._s0, self._owed.rows_per_step):
            self._owed = None

    def fold(self) -> None:
        """Fold the active set into the prior; it then holds the whole frontier at t.

        With R = Σ₀[a, :] and W = Σ₀[a,a]⁻¹, the gain is C = Rᵀ W. The means and the
        rows of the variables that join the prior are set now, in O(L |a|); the
        update ``Σ₀ -= Rᵀ M R`` of the old block is owed and paid by later steps.
        """
        if self._owed is not None:
            self._owed.apply(self._s0, len(self._s0))
            self._owed = None
        a, n, k = self.active, self._folded, len(self._anchor)
        a.apply_updates()  # so that a.cov below is P itself
        at, anchor = np.array(self._anchor_at), np.array(self._anchor)
        rows = self._anchor_rows[:k, :n].copy()  # R, kept: _begin() reuses the buffer
        inv = self._anchor_inv[:k, :k].copy()
        self._m0[:n] += rows.T @ (inv @ (a.mean[at] - self._m0[anchor]))
        owed = _Owed(rows, inv, self._anchor_block() - a.cov[np.ix_(at, at)])
        # the pose and the landmarks first seen since the last fold join the prior
        fresh = np.arange(n - 1, self._landmarks)
        moved = np.concatenate(([0], [self._at[int(j)] for j in fresh])).astype(int)
        total = self._landmarks + 1
        self._reserve(total)
        m0, s0 = self._m0, self._s0
        slots = np.concatenate(([0], fresh + 1))
        cross = rows.T @ (inv @ a.cov[np.ix_(at, moved)])  # old variables x moved ones
        s0[:n, slots] = cross
        s0[slots, :n] = cross.T
        s0[np.ix_(slots, slots)] = a.cov[np.ix_(moved, moved)]
        m0[slots] = a.mean[moved]
        self._folded = total
        self._owed = owed if n > 1 else None
        self._begin()

    def _reserve(self, size: int) -> None:
        if size <= self._s0.shape[0]:
            return
        capacity = _doubled(self._s0.shape[0], size)
        n = self._folded
        m0 = np.zeros((capacity, 2))
        m0[:n] = self._m0[:n]
        s0 = np.zeros((capacity, capacity))
        s0[:n, :n] = self._s0[:n, :n]
        self._m0, self._s0 = m0, s0


class _Owed:
    """``Σ₀[1:n, 1:n] -= Rᵀ M R``, applied a block of rows at a time.

    Row and column 0 are left out: the fold gave them to the new pose. M = W D W
    is formed on first use, so that the fold's own step does not pay for it too.
    """

    def __init__(self, rows: np.ndarray, inv: np.ndarray, taken: np.ndarray) -> None:
        self.n = rows.shape[1]
        self.rows = rows[:, 1:]  # R without column 0; unit stride within a row, as BLAS takes it
        self._inv, self._taken = inv, taken
        self._middle: np.ndarray | None = None
        self.next = 1  # rows below this one have been paid
        self.rows_per_step = -(-(self.n - 1) // FOLD_STEPS)

    def nbytes(self) -> int:
        middle = 0 if self._middle is None else self._middle.nbytes
        return self.rows.itemsize * self.rows.shape[0] * self.n + self._inv.nbytes + self._taken.nbytes + middle

    @property
    def middle(self) -> np.ndarray:
        if self._middle is None:
            self._middle = self._inv @ self._taken @ self._inv
        return self._middle

    def _share(self, i: slice | int) -> np.ndarray:
        """(Rᵀ M R)[i, 1:n]; ``i`` counts from 1, as Σ₀'s rows do."""
        if isinstance(i, slice):
            i = slice(i.start - 1, i.stop - 1)
        else:
            i -= 1
        return (self.rows[:, i].T @ self.middle) @ self.rows

    def correct_row(self, i: int, row: np.ndarray) -> np.ndarray:
        if i < self.next or i >= self.n:
            return row
        row = row.copy()
        row[1 : self.n] -= self._share(i)
        return row

    def correct_diagonal(self, diagonal: np.ndarray) -> None:
        """``diagonal`` holds Σ₀'s first n diagonal entries; correct the unpaid ones."""
        owed = self.rows[:, self.next - 1 :]
        diagonal[self.next : self.n] -= np.einsum("ki,kl,li->i", owed, self.middle, owed)

    def apply(self, s0: np.ndarray, count: int) -> bool:
        """Pay up to ``count`` more rows; True once all are paid."""
        stop = min(self.next + count, self.n)
        if stop > self.next:
            s0[self.next : stop, 1 : self.n] -= self._share(slice(self.next, stop))
            self.next = stop
        return self.next >= self.n


def _doubled(capacity: int, size: int) -> int:
    """``capacity`` doubled until it holds ``size``."""
    while capacity < size:
        capacity *= 2
    return capacity


def _grown(array: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """A larger array with ``array`` in its leading block."""
    grown = np.empty(shape)
    grown[: array.shape[0], : array.shape[1]] = array
    return grown
