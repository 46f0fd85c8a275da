"""The sparse prior: for maps too large for a dense Σ₀.

:class:`~.dense_prior.DensePrior` keeps Σ₀ over the pose and every landmark,
8 L² bytes and O(L² |a|) a fold: fine for a few thousand landmarks, out of reach
at 50,000. Here the prior is the whole problem at the fold, in information form:
Ω over every pose and landmark so far, factored (:class:`~..supernodal.Supernodal`,
nested-dissection order), and its mean. What the active set needs of it is the
same as of the dense one, and exact:

- activating prior variable i: ``Σ₀[i, a]`` and ``Σ₀_ii`` from ``g_i = L⁻¹ e_i``
  (a path in the elimination tree) against the anchors' own paths, kept per
  supernode: O(path |a|) instead of a dense row;
- every landmark's mean, ``m₀ + Σ₀[:, a] shift``: one backward pass over L.

A fold does not update Σ₀: it factors Ω anew with everything so far (the active
set's data included), so nothing is owed, and the frontier starts anew over it. Its
fill-reducing order was found after the fold before, off the step's path
(:mod:`.ordering`); the fold itself assembles Ω, factors it numerically and splits L.

Indices are the dense prior's (0: the pose at the fold, i + 1: landmark i);
in Ω they are offset by the poses before the fold.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from ..supernodal import Supernodal
from .constraints import Constraints
from .frontier import Frontier
from .gaussian import Gaussian
from .ordering import PlannedOrdering, plan


def active_limit(variables: int) -> int:
    """Active variables before the next fold, for a prior over this many.

    A fold costs about what factoring Ω does (∝ n), a step O(|a|²): the total is least near
    |a| ∝ n^(1/3). 384 at 50,000 variables was measured best for W4's p99; 256 to 768.
    """
    return int(min(768, max(256, round(384 * (variables / 50_000) ** (1 / 3)))))


class SparsePrior:
    def __init__(self, omega: sp.csc_matrix, xi: np.ndarray, poses: int, landmarks: int,
                 limit: int | None = None, ordering: PlannedOrdering | None = None) -> None:
        """``omega`` and ``xi`` over ``poses`` poses then ``landmarks`` landmarks; the last pose is the newest.
        ``limit``: active variables before a fold (default: :func:`active_limit` of Ω's size), this
        fold's and the next ones'. ``ordering``: the order planned at the fold before (None: METIS's, found
        now); the next fold's is planned from this Ω."""
        self._limit = limit
        self.active_limit = active_limit(omega.shape[0]) if limit is None else limit
        self._offset = poses - 1  # Ω index of the pose at the fold: frontier index 0
        order = None if ordering is None else ordering.extended(poses, landmarks)  # None: METIS's, found now
        self._factor = Supernodal(omega, xi, wanted=self._offset, ordering=order)
        self.mean = self._factor.solution[self._offset :]
        del self._factor.solution
        self._next = plan(omega, poses, landmarks)  # after the factor: their memory peaks apart
        self.size = landmarks + 1
        self._anchors: dict[int, _Through] = {}  # supernode -> the anchors whose paths pass through it
        self._anchor_bytes = 0  # what they hold, kept as they grow (nbytes() is asked every step)

    @classmethod
    def of(cls, problem: Constraints, landmarks: int, limit: int | None = None,
           ordering: PlannedOrdering | None = None) -> SparsePrior:
        """The prior over the whole ``problem`` (its ``landmarks`` landmarks), the newest pose as index 0."""
        omega, xi = problem.axis_information(landmarks)
        return cls(omega.tocsc(), xi, problem.steps + 1, landmarks, limit, ordering)

    def clear_anchors(self) -> None:
        self._anchors = {}
        self._anchor_bytes = 0

    def anchor(self, i: int, anchors: np.ndarray) -> tuple[np.ndarray, float]:
        """Σ₀[i, j] = Σ over shared supernodes of g_iᵀ g_j; i's path is kept as the next anchor's."""
        k = len(anchors)
        b = np.zeros(k)
        variance = 0.0
        for s, g in self._factor.path(self._offset + i):
            variance += float(g @ g)
            through = self._anchors.get(s)
            if through is None:
                through = self._anchors[s] = _Through(len(g))
                self._anchor_bytes += through.nbytes()
            if through.count:
                b[through.numbers[: through.count]] += g @ through.paths[:, : through.count]
            self._anchor_bytes += through.add(g, k)
        return b, variance

    def _gathered(self, shift: np.ndarray) -> dict[int, np.ndarray]:
        """L⁻¹ E_a shift, on the supernodes the anchors' paths pass through."""
        return {s: t.paths[:, : t.count] @ shift[t.numbers[: t.count]] for s, t in self._anchors.items()}

    def shifted(self, shift: np.ndarray) -> np.ndarray:
        n = self.size
        return self.mean[1:n] + self._factor.backward(self._gathered(shift))[1:n]

    def shifted_of(self, i: np.ndarray, shift: np.ndarray) -> np.ndarray:
        """Σ₀[i, a] shift = G_iᵀ (L⁻¹ E_a shift), along i's paths alone (walked at once)."""
        walk = self._factor.walk(self._offset + np.asarray(i, dtype=np.intp))
        out = np.zeros((len(walk.order), shift.shape[1]))
        for s, a, b, g in walk.steps:
            t = self._anchors.get(s)
            if t is not None and t.count:
                out[a:b] += g.T @ (t.paths[:, : t.count] @ shift[t.numbers[: t.count]])
        return self.mean[i] + out[walk.rank]

    def maintain(self) -> None:
        """Nothing is owed: a fold factors Ω anew."""

    def fold(self, frontier: Frontier, problem: Constraints) -> Frontier:
        """A new frontier over the whole problem factored anew (the active set's data is in it), in the order
        planned at this prior's own fold."""
        return Frontier(SparsePrior.of(problem, frontier.landmarks, self._limit, self._next))

    def landmark_variances(self, frontier: Frontier, problem: Constraints) -> np.ndarray:
        """``(Ω⁻¹)_jj = |L⁻¹ e_j|²`` from a factorization of the whole problem (once per call):
        O(L path), walked a few hundred landmarks at a time."""
        landmarks = frontier.landmarks
        omega, xi = problem.axis_information(landmarks)
        first = problem.steps + 1
        factor = Supernodal(omega.tocsc(), xi[:, :1], wanted=first)
        return factor.variances(first + np.arange(landmarks))

    def nbytes(self) -> int:
        """The factor, the anchors' paths, m₀ and the planned order (a variable's index each)."""
        return self._factor.nbytes() + self._anchor_bytes + self.mean.nbytes + 8 * self._factor.size

    def nbytes_grown(self, landmarks: int, ceiling: int, sightings: int, active: int) -> int:
        """Ω's factor does not grow between folds: the anchors' paths and the Σ₀ block do."""
        grown = 8 * 4 * active * active  # the anchors' Σ₀ block and its inverse, doubled
        # a sighting's path: on each of its supernodes, at most a new _Through (4 columns, 132 bytes more)
        path = (8 * 4 + 132) * self._factor.longest_path * sightings
        return grown + path + 16 * (landmarks + 1 - self.size)

    @staticmethod
    def estimate(variables: int, landmarks: int, limit: int | None = None) -> int:
        """Bytes a frontier over a sparse prior of this many variables is expected to hold: an estimate,
        not a bound. ``limit`` as for the prior itself.

        Nested dissection of these planar-like graphs keeps nnz(L) near 4-5 n log₂ n (measured on
        W3-W5: 5.3, 4.8, 4.0); 8 n log₂ n doubles leave room for the inverses of the diagonal blocks.
        """
        factor = 8 * 8 * variables * max(1.0, float(np.log2(variables)))
        room = (active_limit(variables) if limit is None else limit) + 1
        return int(factor + 16 * variables + 16 * (landmarks + 1) + 16 * room * room + Gaussian().nbytes())

    def block(self, i: list[int], anchors: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(Σ₀[i, anchors], Σ₀[i, i]), read only, from one walk G = L⁻¹ E_i: Σ₀[i, i] = Gᵀ G, and
        Σ₀[i, anchors] the sum over the supernodes the anchors' paths share with it of G_sᵀ g_a."""
        walk = self._factor.walk(self._offset + np.asarray(i, dtype=np.intp))
        cross = np.zeros((len(i), len(anchors)))
        for s, a, b, g in walk.steps:
            t = self._anchors.get(s)
            if t is not None and t.count:
                cross[a:b, t.numbers[: t.count]] += g.T @ t.paths[:, : t.count]
        return cross[walk.rank], walk.gram()


class _Through:
    """The anchors whose paths pass through one supernode: their g there, a column each, and their numbers."""

    __slots__ = ("count", "numbers", "paths")

    def __init__(self, width: int) -> None:
        self.paths = np.empty((width, 4))
        self.numbers = np.empty(4, dtype=np.intp)
        self.count = 0

    def nbytes(self) -> int:
        return self.paths.nbytes + self.numbers.nbytes + 100

    def add(self, g: np.ndarray, number: int) -> int:
        """One more anchor's g here; the bytes this grew by."""
        c, before = self.count, 0
        if c == len(self.numbers):
            before = self.nbytes()
            paths, numbers = np.empty((len(g), 2 * c)), np.empty(2 * c, dtype=np.intp)
            paths[:, :c], numbers[:c] = self.paths, self.numbers
            self.paths, self.numbers = paths, numbers
        self.paths[:, c] = g
        self.numbers[c] = number
        self.count = c + 1
        return self.nbytes() - before if before else 0
