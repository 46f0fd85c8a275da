"""The sparse prior's fill-reducing ordering, planned one fold ahead and found off the step's path.

A sparse fold factors Ω of the whole problem in nested-dissection order. Finding that order (METIS) is
about 40 % of a fold at W4's size (0.40 s of CPU at 50,000 variables), and it need not be found at the
fold: the order found for Ω at fold f serves fold f + 1, with the variables that came since (the poses
after fold f, the landmarks first seen after it) eliminated last. Between two folds they are a few
hundred of tens of thousands, and measured at W4's end that order fills L no more than a fresh METIS
order does (3.29 M nonzeros against CHOLMOD's own 3.75 M).

When the new variables are more than 1.5 % of all (small maps, fold after fold), the planned order fills
L up to half as much again, and the fold finds a fresh one itself, as before.

So after a fold a thread orders its Ω (``METIS_NodeND`` of libmetis through ctypes, which releases the
GIL for the call: the steps go on meanwhile), and the next fold takes that order, waiting only if it is
not ready. The order is a function of Ω at fold f alone (METIS with its fixed default seed, one call at a
time in the process: its random state is global), so every later float is a function of the steps: the
thread's timing can make a fold wait, never change what it computes. A pending order pickles as the order
itself (the pickle waits for it).

Where libmetis cannot be loaded, ``plan`` answers None and every fold lets CHOLMOD find its own METIS
order, as before: exact all the same, other floats at rounding level.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import threading
from typing import Any

import numpy as np
import scipy.sparse as sp

from ..supernodal import METIS

METIS_OK = 1
METIS_NOPTIONS = 40
# New variables beyond this share of Ω's and the planned order is left for a fresh one: measured, the planned
# order fills L 0.85-1.1 times as much as METIS's within it, 1.25-1.56 times with 2.7-4.5 % new.
PLANNED_SHARE = 0.015


def _metis() -> Any:
    """libmetis, if it is there and its indices are 32-bit (how Debian builds it); else None."""
    name = ctypes.util.find_library("metis") or "libmetis.so.5"
    try:
        lib = ctypes.CDLL(name)
    except OSError:
        return None
    probe = np.zeros(2 * METIS_NOPTIONS, dtype=np.int32)
    if lib.METIS_SetDefaultOptions(probe.ctypes.data_as(ctypes.c_void_p)) != METIS_OK:
        return None
    # every option is set to -1: 40 int32 of them with 32-bit indices, 80 with 64-bit ones
    if not ((probe[:METIS_NOPTIONS] == -1).all() and (probe[METIS_NOPTIONS:] == 0).all()):
        return None
    return lib


_LIB = _metis()


def nested_dissection(adjacency: sp.csr_matrix) -> np.ndarray:
    """The variables in METIS's nested-dissection elimination order, for a graph given as a symmetric
    pattern without its diagonal (CSR). Runs without the GIL."""
    n = adjacency.shape[0]
    xadj = adjacency.indptr.astype(np.int32)
    adjncy = adjacency.indices.astype(np.int32)
    perm, iperm = np.empty(n, dtype=np.int32), np.empty(n, dtype=np.int32)
    options = np.full(METIS_NOPTIONS, -1, dtype=np.int32)
    vertices = ctypes.c_int32(n)
    at = ctypes.c_void_p
    with METIS:  # one ordering at a time in the process: see ..supernodal.METIS
        status = _LIB.METIS_NodeND(ctypes.byref(vertices), xadj.ctypes.data_as(at), adjncy.ctypes.data_as(at), None,
                                   options.ctypes.data_as(at), perm.ctypes.data_as(at), iperm.ctypes.data_as(at))
    if status != METIS_OK:  # METIS_ERROR_MEMORY and the like: nothing the caller can act on but to know
        raise MemoryError(f"METIS_NodeND failed (status {status})")
    return perm.astype(np.intp)


def graph(omega: sp.spmatrix) -> sp.csr_matrix:
    """Ω's pattern without its diagonal, as METIS takes a graph."""
    pattern = sp.csr_matrix(omega, copy=True)
    pattern.setdiag(0)
    pattern.eliminate_zeros()
    return pattern


class PlannedOrdering:
    """An order for the next fold, found from this fold's Ω in a thread.

    Ω's variables are its ``poses`` poses, then its ``landmarks`` landmarks (the layout of
    :meth:`~.constraints.Constraints.axis_information`).
    """

    def __init__(self, omega: sp.spmatrix, poses: int, landmarks: int) -> None:
        self.poses, self.landmarks = poses, landmarks
        self._order: np.ndarray | None = None
        self._failure: BaseException | None = None
        adjacency = graph(omega)  # here, not in the thread: numpy holds the GIL for it
        self._thread: threading.Thread | None = threading.Thread(
            target=self._find, args=(adjacency,), name="slam-fold-ordering", daemon=True)
        self._thread.start()

    def _find(self, adjacency: sp.csr_matrix) -> None:
        try:
            self._order = nested_dissection(adjacency)
        except BaseException as failure:  # re-raised in the step that asks for the order
            self._failure = failure

    def order(self) -> np.ndarray:
        """The order found (waiting for the thread if it is still at work)."""
        if self._thread is not None:
            self._thread.join()
            self._thread = None
        if self._failure is not None:
            raise self._failure
        assert self._order is not None
        return self._order

    def extended(self, poses: int, landmarks: int) -> np.ndarray | None:
        """The order for Ω of ``poses`` poses and ``landmarks`` landmarks: this one's variables in its order
        (a landmark's index moved by the poses added before it), then the new poses, then the new landmarks;
        None if the new ones are more than :data:`PLANNED_SHARE` of all (a fresh order would fill less)."""
        if (poses + landmarks) - (self.poses + self.landmarks) > PLANNED_SHARE * (poses + landmarks):
            return None
        old = self.order()
        moved = np.where(old < self.poses, old, old + (poses - self.poses))
        new_poses = np.arange(self.poses, poses)
        new_landmarks = poses + np.arange(self.landmarks, landmarks)
        return np.concatenate((moved, new_poses, new_landmarks))

    def __getstate__(self) -> dict[str, Any]:
        return {"poses": self.poses, "landmarks": self.landmarks, "order": self.order()}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.poses, self.landmarks = state["poses"], state["landmarks"]
        self._order, self._failure, self._thread = state["order"], None, None


def plan(omega: sp.spmatrix, poses: int, landmarks: int) -> PlannedOrdering | None:
    """The next fold's order, being found from ``omega``; None where libmetis is not at hand."""
    return None if _LIB is None else PlannedOrdering(omega, poses, landmarks)
