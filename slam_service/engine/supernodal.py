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
- for a set V of variables, ``G = L⁻¹ P' E_V`` is one walk over the union of their
  paths (:meth:`Supernodal.walk`), a column per variable, and ``Σ[V, V] = Gᵀ G``.

Only numpy arrays are kept (no CHOLMOD object), so a factor pickles, and an
engine restored from its bytes continues bit for bit.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.linalg.lapack import dtrtri
from sksparse.cholmod import cholesky

Path = list[tuple[int, np.ndarray]]  # (supernode, g on its columns) from a leaf to the root
# libmetis draws from one random state for the whole process: two orderings found at once (a thread that
# calls it without the GIL, CHOLMOD beside it) would draw each other's numbers and differ run to run.
# Whoever asks METIS for an order holds this.
METIS = threading.Lock()


@dataclass(frozen=True)
class Walk:
    """G = L⁻¹ P' E_V for variables V, supernode by supernode, children before parents.

    Column k of G is the path of ``V[order[k]]`` (the variables sorted by the supernode each starts at).
    ``steps`` holds, per supernode s of the union of their paths, (s, a, b, G_s): G on s's frontal rows
    and columns a..b-1, which are all the columns that can be nonzero there (G is zero elsewhere).
    """

    order: np.ndarray
    steps: list[tuple[int, int, int, np.ndarray]]

    @property
    def rank(self) -> np.ndarray:
        """Where each variable of V went: its column of G."""
        rank = np.empty_like(self.order)
        rank[self.order] = np.arange(len(self.order))
        return rank

    def gram(self) -> np.ndarray:
        """Σ[V, V] = Gᵀ G = Σ_s G_sᵀ G_s, in V's order."""
        m = len(self.order)
        own = np.zeros((m, m))
        for _, a, b, g in self.steps:
            own[a:b, a:b] += g.T @ g
        rank = self.rank
        return own[np.ix_(rank, rank)]

    def variances(self) -> np.ndarray:
        """Σ[v, v] = |g_v|² for each v of V, in V's order."""
        out = np.zeros(len(self.order))
        for _, a, b, g in self.steps:
            out[a:b] += np.einsum("ij,ij->j", g, g)
        return out[self.rank]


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
        self._nbytes = held + self.iperm.nbytes + self.of.nbytes + self.first.nbytes + 72 * len(self.widths)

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
        self.first = first  # supernode -> its first column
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
        # block s is heights[s] x widths[s], stored column-major at offsets[s] of one buffer (kept ones alone).
        # Column c of a supernode holds its rows from c on (the patterns are nested), so the supernode's CSC
        # entries, column after column, are its block's lower trapezoid read column-major: the upper trapezoid
        # of the block's transpose read row-major. One copy a block, in cache-sized pieces.
        sizes = np.where(needed, heights * widths, 0)
        offsets = np.concatenate(([0], np.cumsum(sizes))).tolist()
        flat = np.zeros(offsets[-1])
        data = lower.data
        self.widths = widths.tolist()
        self.blocks, self.rows = {}, {}
        for s in kept.tolist():
            c, w, h = first[s], self.widths[s], heights[s]
            entries = data[indptr[c] : indptr[c + w]]
            transposed = flat[offsets[s] : offsets[s + 1]].reshape(w, h)
            if w == 1:
                transposed[0] = entries
            else:
                transposed[~np.tri(w, h, -1, dtype=bool)] = entries
            self.blocks[s] = transposed.T
            self.rows[s] = indices[indptr[c] : indptr[c] + h].copy()
        # L_FF⁻¹ of each block, so that a step along a path is two products (a triangular
        # solve through scipy costs tens of microseconds in its checks alone)
        self.inverses = {s: _inverse(b[: self.widths[s]]) for s, b in self.blocks.items()}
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
        return [(s, g[:, 0]) for s, _, _, g in self.walk([variable]).steps]

    def walk(self, variables: list[int] | np.ndarray) -> Walk:
        """G = L⁻¹ P' E_V: the union of the variables' paths walked once, root-ward, a column per variable
        (repeats allowed). At supernode s, with X = E_V less what the supernodes below took,

            G_s = L_FF⁻¹ X[F_s],    X[S_s] -= L_SF G_s,

        over the columns whose path can reach s: sorted by their starting supernode, the starts in s's
        subtree are those from the lowest supernode below s to s, a contiguous range (exactly the subtree's
        starts when the tree is postordered, as CHOLMOD's is; a column outside it is zero at s either way).
        """
        v = np.asarray(variables, dtype=np.intp)
        if len(v) and int(v.min()) < self.wanted:
            raise IndexError(f"variable {int(v.min())} is below the wanted ones ({self.wanted} on)")
        columns = self.iperm[v]
        order = np.argsort(self.of[columns], kind="stable")
        columns = columns[order]
        start = self.of[columns]
        parent, widths = self.parent, self.widths
        union: set[int] = set()
        for s in np.unique(start).tolist():
            while s != -1 and s not in union:
                union.add(s)
                s = parent[s]
        nodes = sorted(union)  # children before parents: a parent's number is above its children's
        low = {s: s for s in nodes}  # the lowest supernode in s's subtree that is on a path
        for s in nodes:
            p = parent[s]
            if p != -1 and low[s] < low[p]:
                low[p] = low[s]
        at = np.array(nodes, dtype=np.intp)
        begins = np.searchsorted(start, [low[s] for s in nodes], side="left").tolist()
        ends = np.searchsorted(start, at, side="right").tolist()
        # X over the union's frontal rows alone, stacked in the order of ``nodes``: L's column c is row
        # base[of c] + c - first[of c] of it
        top = np.concatenate(([0], np.cumsum([widths[s] for s in nodes])))
        shift = np.zeros(len(self.widths), dtype=np.intp)
        shift[at] = top[:-1] - self.first[at]
        x = np.zeros((int(top[-1]), len(v)))
        x[shift[start] + columns, np.arange(len(v))] = 1.0
        steps = []
        for s, t, a, b in zip(nodes, top[:-1].tolist(), begins, ends, strict=True):
            block, rows, w = self.blocks[s], self.rows[s], widths[s]
            g = x[t : t + w, a:b]
            g[...] = self.inverses[s] @ g
            if len(rows) > w:
                below = rows[w:]
                x[shift[self.of[below]] + below, a:b] -= block[w:] @ g
            steps.append((s, a, b, g))
        return Walk(order, steps)

    def variances(self, variables: np.ndarray, chunk: int = 256) -> np.ndarray:
        """Σ[v, v] for many variables: walked ``chunk`` at a time, neighbours in the tree together (their
        paths share most supernodes)."""
        order = np.argsort(self.of[self.iperm[variables]], kind="stable")
        out = np.empty(len(variables))
        for part in np.array_split(order, max(1, -(-len(order) // chunk))):
            out[part] = self.walk(variables[part]).variances()
        return out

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
