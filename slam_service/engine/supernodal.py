"""A sparse Cholesky factor Ω = P'ᵀ L Lᵀ P' held in supernodes, for solves along a path.

CHOLMOD factors Ω once (nested-dissection order: METIS's, or one found beforehand); what is kept is L as
dense blocks, one per supernode: columns F (its frontal variables) over rows
F ∪ S, S being the ancestors they are coupled to. That is all a frontier over a
sparse prior needs:

- ``g = L⁻¹ P' e_i`` is nonzero only on the path from i's supernode to the root
  (tens of supernodes for a map of 50,000 landmarks), so it costs O(path), not
  O(nnz L); and ``Σ[i, j] = (Ω⁻¹)_ij = g_iᵀ g_j``, summed over the supernodes the
  two paths share.
- ``Σ h`` for a whole vector is a full forward and backward pass.

Only numpy arrays are kept (no CHOLMOD object), so a factor pickles, and an
engine restored from its bytes continues bit for bit.
"""

from __future__ import annotations

import threading

import numpy as np
import scipy.sparse as sp
from scipy.linalg.lapack import dtrtri
from sksparse.cholmod import cholesky

Path = list[tuple[int, np.ndarray]]  # (supernode, g on its columns) from a leaf to the root
# libmetis draws from one random state for the whole process: two orderings found at once (a thread that
# calls it without the GIL, CHOLMOD beside it) would draw each other's numbers and differ run to run.
# Whoever asks METIS for an order holds this.
METIS = threading.Lock()


class Supernodal:
    """L of Ω (symmetric positive definite, CSC), with Ω's solution for ``rhs``.

    :meth:`path` and :meth:`backward` answer for the variables from ``wanted`` on (a frontier
    wants the newest pose and the landmarks, not the past poses, which are mostly leaves of
    the tree), and only their supernodes are kept.
    """

    def __init__(self, omega: sp.csc_matrix, rhs: np.ndarray, wanted: int = 0,
                 ordering: np.ndarray | None = None) -> None:
        """``ordering``: the variables in a fill-reducing elimination order, found beforehand; None: METIS's,
        found here."""
        if ordering is None:
            with METIS:
                factor = cholesky(omega, ordering_method="metis")
            self.solution = factor(rhs)
            order = factor.P()
        else:  # Ω permuted symmetrically: CHOLMOD keeps the order (up to a postorder of its tree)
            permuted = omega.tocsr()[ordering][:, ordering].tocsc()
            factor = cholesky(permuted, ordering_method="natural")
            b = rhs[ordering]
            x = factor(b)
            x += factor(b - permuted @ x)  # one refinement: a planned order's root holds the newest chain
            self.solution = np.empty_like(rhs)
            self.solution[ordering] = x
            order = ordering[factor.P()]
        self.iperm = np.empty(omega.shape[0], dtype=np.intp)  # variable -> its column of L
        self.iperm[order] = np.arange(omega.shape[0])
        lower = factor.L().tocsc()
        del factor
        self.wanted = wanted
        self._split(lower)
        del lower
        held = sum(b.size for b in self.blocks.values()) * 8 + sum(r.nbytes for r in self.rows.values())
        held += sum(i.nbytes for i in self.inverses.values())
        self._nbytes = held + self.iperm.nbytes + self.of.nbytes + self._scratch.nbytes + 72 * len(self.widths)

    def _split(self, lower: sp.csc_matrix) -> None:
        """L's columns grouped into supernodes (nested patterns), each a dense block.

        Only the supernodes a wanted variable's path passes through are kept (its own and
        their ancestors): the others (most past poses') are never read, and are most of L.
        """
        lower.sort_indices()
        indptr, indices = lower.indptr, lower.indices
        counts = np.diff(indptr)
        n = len(counts)
        parent = np.full(n, -1, dtype=np.intp)
        below = counts > 1
        parent[below] = indices[indptr[:-1][below] + 1]
        # column j continues j-1's supernode when its pattern is j-1's less j-1
        starts = np.ones(n, dtype=bool)
        starts[1:] = ~((parent[:-1] == np.arange(1, n)) & (counts[:-1] == counts[1:] + 1))
        first = np.flatnonzero(starts)
        widths = np.diff(np.append(first, n))
        heights = counts[first]
        self.of = np.repeat(np.arange(len(first)), widths)  # column -> supernode
        # a supernode's parent is that of its last column, whose pattern is the first's less the frontal rows
        up = parent[first + widths - 1]
        self.parent = np.where(up >= 0, self.of[np.maximum(up, 0)], -1).tolist()
        # the supernodes holding a wanted variable and their ancestors (children come before parents),
        # root first: all that a path or a backward pass visits
        needed = np.zeros(len(first), dtype=bool)
        needed[self.of[self.iperm[self.wanted :]]] = True
        for s in range(len(first)):
            if needed[s] and self.parent[s] != -1:
                needed[self.parent[s]] = True
        kept = np.flatnonzero(needed)
        self._needed = kept[::-1].tolist()
        local = np.arange(n) - first[self.of]  # column's place within its supernode
        # block s is heights[s] x widths[s], stored column-major at offsets[s] of one buffer (empty if not kept)
        sizes = np.where(needed, heights * widths, 0)
        offsets = np.concatenate(([0], np.cumsum(sizes)))
        dest = offsets[self.of] + local * heights[self.of] + local  # where a column's diagonal goes
        trash = offsets[-1]  # one slot past the blocks, for the entries of the columns not kept
        flat = np.zeros(trash + 1)
        at = np.repeat(dest - indptr[:-1], counts)
        at += np.arange(indptr[-1])
        at[np.repeat(~needed[self.of], counts)] = trash  # in place: no copies of L's entries
        flat[at] = lower.data
        del at
        self.widths = widths.tolist()
        self.blocks = {s: flat[offsets[s] : offsets[s + 1]].reshape(widths[s], heights[s]).T for s in kept.tolist()}
        self.rows = {s: indices[indptr[first[s]] : indptr[first[s]] + heights[s]].copy() for s in kept.tolist()}
        # L_FF⁻¹ of each block, so that a step along a path is two products (a triangular
        # solve through scipy costs tens of microseconds in its checks alone)
        self.inverses = {s: _inverse(b[: self.widths[s]]) for s, b in self.blocks.items()}
        self._scratch = np.zeros(n)
        # the most columns a path can have: what one more anchor may keep
        reach = [0] * len(first)
        for s in range(len(first) - 1, -1, -1):
            p = self.parent[s]
            reach[s] = self.widths[s] + (reach[p] if p != -1 else 0)
        self.longest_path = max(reach, default=0)

    @property
    def size(self) -> int:
        return len(self.iperm)

    def nbytes(self) -> int:
        """Bytes held (the factor never changes once made: counted once)."""
        return self._nbytes

    def path(self, variable: int) -> Path:
        """g = L⁻¹ P' e_variable, supernode by supernode from the variable's up to the root
        (a wanted variable: the others' supernodes are not kept)."""
        if variable < self.wanted:
            raise IndexError(f"variable {variable} is below the wanted ones ({self.wanted} on)")
        x = self._scratch  # zero outside a call: every entry set below is consumed on the way up
        column = int(self.iperm[variable])
        x[column] = 1.0
        s = int(self.of[column])
        path: Path = []
        while s != -1:
            block, rows, w = self.blocks[s], self.rows[s], self.widths[s]
            frontal = rows[:w]
            g = self.inverses[s] @ x[frontal]
            x[frontal] = 0.0
            if len(rows) > w:
                x[rows[w:]] -= block[w:] @ g
            path.append((s, g))
            s = self.parent[s]
        return path

    def backward(self, h: dict[int, np.ndarray]) -> np.ndarray:
        """(n - wanted, 2): P'ᵀ L⁻ᵀ y for y given on some supernodes' columns (zero elsewhere),
        for the variables from ``wanted`` on."""
        n = self.size
        x = np.zeros((n, 2))
        for s in self._needed:
            block, rows, w = self.blocks[s], self.rows[s], self.widths[s]
            y = h.get(s)
            rhs = np.zeros((w, 2)) if y is None else y.copy()
            if len(rows) > w:
                rhs -= block[w:].T @ x[rows[w:]]
            x[rows[:w]] = self.inverses[s].T @ rhs
        return x[self.iperm[self.wanted :]]


def _inverse(lower: np.ndarray) -> np.ndarray:
    """The inverse of a lower-triangular block (itself lower-triangular)."""
    if lower.shape[0] == 1:
        return 1.0 / lower
    inverse, info = dtrtri(lower, lower=1)  # the zeros above the diagonal stay zeros
    if info != 0:  # a zero on L's diagonal: Ω was not positive definite
        raise np.linalg.LinAlgError(f"singular factor block (dtrtri info={info})")
    return inverse
