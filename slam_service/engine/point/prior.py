"""What a frontier asks of its prior: the interface both kinds of prior answer.

The prior is N(m₀, Σ₀) over the frontier as it was at the last fold: index 0 the
pose at the fold, i + 1 landmark i. The active set conditions on some of its
variables (the *anchors*, a); everything it needs of the prior is

- ``Σ₀[i, a]`` and ``Σ₀_ii`` for a variable that joins the active set,
- ``m₀_b + Σ₀[b, a] shift`` for passive landmarks b (their conditional means),
- a fold: the active set taken in, so that the prior holds the whole frontier at t,
- every landmark's marginal variance, and the bytes it holds.

Two strategies: :class:`~.dense_prior.DensePrior` keeps Σ₀ itself, and
:class:`~.sparse_prior.SparsePrior` a sparse factor of the whole problem's Ω.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Protocol

import numpy as np

if TYPE_CHECKING:
    from .constraints import Constraints
    from .frontier import Frontier


class Prior(Protocol):
    mean: np.ndarray  # m₀ (at least ``size`` rows, 2 columns)
    size: int  # variables held: the pose at the fold and the landmarks seen before it
    active_limit: int  # active variables before the next fold: what a fold of this prior makes worth it

    def clear_anchors(self) -> None:
        """Forget the anchors kept (a new active set begins)."""

    def anchor(self, i: int, anchors: np.ndarray) -> tuple[np.ndarray, float]:
        """(Σ₀[i, anchors], Σ₀_ii); i is kept as the next anchor."""
        ...

    def shifted(self, shift: np.ndarray) -> np.ndarray:
        """(size - 1, 2): ``m₀_b + Σ₀[b, a] shift`` for every landmark b in the prior."""
        ...

    def shifted_of(self, i: np.ndarray, shift: np.ndarray) -> np.ndarray:
        """The same for prior variables ``i`` alone, in O(|a|) each."""
        ...

    def maintain(self) -> None:
        """After each step: pay a share of whatever the last fold left owed."""

    def fold(self, frontier: Frontier, problem: Constraints) -> Frontier:
        """The frontier with its active set folded into the prior, begun anew."""
        ...

    def landmark_variances(self, frontier: Frontier, problem: Constraints) -> np.ndarray:
        """(L,): every landmark's marginal variance (per axis; the axes share it)."""
        ...

    def nbytes(self) -> int:
        """Bytes of the arrays held (allocated capacity, touched or not)."""
        ...

    def nbytes_grown(self, landmarks: int, ceiling: int, sightings: int, active: int) -> int:
        """An upper bound on what :meth:`nbytes` may grow by once the map holds ``landmarks`` landmarks,
        no more than ``ceiling`` of them folded in place, and the active set has taken ``sightings`` more
        variables, ``active`` at most."""
        ...

    def block(self, i: list[int], anchors: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(Σ₀[i, anchors], Σ₀[i, i]) for prior variables ``i``, read only (nothing kept as an anchor)."""
        ...
