"""The dense prior: Σ₀ itself, over the pose and every landmark at the last fold.

8 L² bytes and O(L² |a|) a fold: the prior of choice while the map is small.
The active set asks it for rows of Σ₀, which it keeps for the anchors
(``R = Σ₀[a, :]``, row by row as they join).

A fold takes the active set in with one rank-|a| update,
``Σ₀ ← Σ₀ - C (Σ₀[a,a] - P[a,a]) Cᵀ`` with C = Σ₀[:, a] Σ₀[a, a]⁻¹: one pass over
the O(L²) matrix for many sightings instead of one per sighting. That update is
``Rᵀ M R`` with D = Σ₀[a,a] - P[a,a] (what the data since the fold took from the
old active variables) and M = Σ₀[a,a]⁻¹ D Σ₀[a,a]⁻¹; it is spread over the next
steps (``FOLD_STEPS``) a block of rows at a time, so no step pays for a whole
pass: a row of the new prior that is still owed its share is corrected when it
is read, in O(L |a|).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .frontier import Frontier, grown

if TYPE_CHECKING:
    from .constraints import Constraints

ACTIVE_LIMIT = 128  # active variables before a fold; trades O(|a|²) steps against O(L²|a|) folds
FOLD_STEPS = 48  # steps over which a fold's O(L²|a|) update is spread; less than a window lasts


class DensePrior:
    def __init__(self, pose: tuple[float, float], variance: float, active_limit: int = ACTIVE_LIMIT) -> None:
        """N(pose, variance): the prior before any fold, over the first pose alone."""
        self.active_limit = active_limit
        self.mean = np.zeros((16, 2))
        self._s0 = np.zeros((16, 16))
        self.mean[0] = pose
        self._s0[0, 0] = variance
        self.size = 1  # variables in the prior: the pose and landmarks 0 .. size - 2
        self._anchor_rows = np.empty((0, 0))
        self._kept = 0  # anchors' rows kept in it
        self._owed: _Owed | None = None  # the part of the last fold not yet applied to Σ₀

    def clear_anchors(self) -> None:
        room = self.active_limit + 1
        if self._anchor_rows.shape != (room, len(self._s0)):
            self._anchor_rows = np.empty((room, len(self._s0)))  # Σ₀[anchor, :], row by row
        self._kept = 0

    def anchor(self, i: int, anchors: np.ndarray) -> tuple[np.ndarray, float]:
        row = self._row(i)  # Σ₀ is symmetric: a row is a column, and contiguous
        k = self._kept
        if k == len(self._anchor_rows):
            self._anchor_rows = grown(self._anchor_rows, (2 * k, self._anchor_rows.shape[1]))
        self._anchor_rows[k] = row
        self._kept = k + 1
        return row[anchors], float(row[i])

    def shifted(self, shift: np.ndarray) -> np.ndarray:
        n = self.size
        return self.mean[1:n] + self._anchor_rows[: self._kept, 1:n].T @ shift

    def shifted_of(self, i: np.ndarray, shift: np.ndarray) -> np.ndarray:
        return self.mean[i] + self._anchor_rows[: self._kept, i].T @ shift

    def _row(self, i: int) -> np.ndarray:
        row = self._s0[i]
        return row if self._owed is None else self._owed.correct_row(i, row)

    def _gain(self, frontier: Frontier) -> np.ndarray:
        """C = Σ₀[:, a] Σ₀[a, a]⁻¹ over the prior's variables (rows of a are e_a)."""
        return self._anchor_rows[: self._kept, : self.size].T @ frontier.anchor_inverse

    def landmark_variances(self, frontier: Frontier, problem: Constraints) -> np.ndarray:
        """Passive: ``Σ₀_ii - c_i (Σ₀[a,a] - P[a,a]) c_iᵀ``, the prior's less what the
        data since the fold took from the old active variables; active: P's diagonal."""
        n, a = self.size, frontier.active
        at = np.array(frontier.anchor_at)
        c = self._gain(frontier)[1:]
        cov = a.cov
        taken = frontier.anchor_block - cov[np.ix_(at, at)]
        diagonal = np.diagonal(self._s0)[:n].copy()
        if self._owed is not None:
            self._owed.correct_diagonal(diagonal)
        variances = np.empty(frontier.landmarks)
        variances[: n - 1] = diagonal[1:] - np.einsum("ij,ij->i", c @ taken, c)
        landmarks, positions = frontier.active_index()
        variances[landmarks] = cov[positions, positions]
        return variances

    def nbytes(self) -> int:
        held = (self.mean, self._s0, self._anchor_rows)
        owed = 0 if self._owed is None else self._owed.nbytes()
        return sum(x.nbytes for x in held) + owed

    def nbytes_grown(self, landmarks: int, ceiling: int, sightings: int, active: int) -> int:
        """Σ₀ grows only by a fold in place, to room for at most ``ceiling`` landmarks."""
        capacity = _doubled(self._s0.shape[0], min(landmarks, ceiling) + 1)
        held = 8 * (capacity * capacity + 2 * capacity) - self._s0.nbytes - self.mean.nbytes
        # the anchors' rows and a fold's R are |a| x capacity, |a| at most the active set's size
        return held + 8 * (2 * active * capacity + 6 * active * active)

    def maintain(self) -> None:
        if self._owed is not None and self._owed.apply(self._s0, self._owed.rows_per_step):
            self._owed = None

    def fold(self, frontier: Frontier, problem: Constraints) -> Frontier:
        """Σ₀ updated in place, and the frontier begun anew on it.

        With R = Σ₀[a, :] and W = Σ₀[a,a]⁻¹, the gain is C = Rᵀ W. The means and the
        rows of the variables that join the prior are set now, in O(L |a|); the
        update ``Σ₀ -= Rᵀ M R`` of the old block is owed and paid by later steps.
        """
        if self._owed is not None:
            self._owed.apply(self._s0, len(self._s0))
            self._owed = None
        a, n, k = frontier.active, self.size, self._kept
        a.apply_updates()  # so that a.cov below is P itself
        at, anchor = np.array(frontier.anchor_at), np.array(frontier.anchors)
        rows = self._anchor_rows[:k, :n].copy()  # R, kept: begin() reuses the buffer
        inv = frontier.anchor_inverse.copy()
        self.mean[:n] += rows.T @ (inv @ (a.mean[at] - self.mean[anchor]))
        owed = _Owed(rows, inv, frontier.anchor_block - a.cov[np.ix_(at, at)])
        # the pose and the landmarks first seen since the last fold join the prior
        fresh = np.arange(n - 1, frontier.landmarks)
        moved = np.concatenate(([0], [frontier.position(int(j)) for j in fresh])).astype(int)
        total = frontier.landmarks + 1
        self._reserve(total)
        m0, s0 = self.mean, self._s0
        slots = np.concatenate(([0], fresh + 1))
        cross = rows.T @ (inv @ a.cov[np.ix_(at, moved)])  # old variables x moved ones
        s0[:n, slots] = cross
        s0[slots, :n] = cross.T
        s0[np.ix_(slots, slots)] = a.cov[np.ix_(moved, moved)]
        m0[slots] = a.mean[moved]
        self.size = total
        self._owed = owed if n > 1 else None
        frontier.begin()
        return frontier

    def _reserve(self, size: int) -> None:
        if size <= self._s0.shape[0]:
            return
        capacity = _doubled(self._s0.shape[0], size)
        n = self.size
        m0 = np.zeros((capacity, 2))
        m0[:n] = self.mean[:n]
        s0 = np.zeros((capacity, capacity))
        s0[:n, :n] = self._s0[:n, :n]
        self.mean, self._s0 = m0, s0

    def block(self, i: list[int], anchors: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(Σ₀[i, anchors], Σ₀[i, i]), read only: nothing is kept as an anchor."""
        rows = np.array([self._row(v) for v in i]).reshape(len(i), -1)
        return rows[:, anchors], rows[:, i]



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
