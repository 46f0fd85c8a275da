"""The variables of an SE(2) graph: typed keys, and a key → (offset, dimension) table.

Every variable has a key (``PoseKey(k, robot)``, ``LandmarkKey(id)``) and a place in
the state vector x: an offset and a dimension, given in the order the variables were
created (p_0, what p_0 saw first, p_1, ...), so a new variable goes last. Variables of
one kind share a block: their values as rows of one array, evaluated a kind at once.
The solver updates them additively, x ⊕ δ = x + δ, angles wrapped.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from .geometry import wrap
from .rows import Rows


@dataclass(frozen=True, order=True)
class PoseKey:
    """p_k, robot ``robot``'s pose after its k-th step: (x, y, θ)."""

    index: int
    robot: int = 0


@dataclass(frozen=True, order=True)
class LandmarkKey:
    """The landmark the client calls ``id``: (x, y)."""

    id: str


Key = PoseKey | LandmarkKey


class Block:
    """The variables of one kind: their keys, values (n, dim) and offsets into x (n,)."""

    def __init__(self, dim: int, angles: tuple[int, ...] = ()) -> None:
        self.dim = dim
        self.angles = angles  # the components that are angles, wrapped to (-π, π]
        self.keys: list[Key] = []
        self.values = Rows(dim)
        self.offsets = Rows(1, np.int64)
        self._span = np.arange(dim)

    @property
    def n(self) -> int:
        return self.values.n

    def columns(self, rows: np.ndarray | slice) -> np.ndarray:
        """The state indices of the variables at ``rows``, (len(rows), dim)."""
        return self.offsets.view[rows, 0, None] + self._span

    def retract(self, base: np.ndarray, delta: np.ndarray) -> np.ndarray:
        """base ⊕ δ, δ indexed by state offset."""
        moved = base + delta[self.columns(slice(None))]
        for i in self.angles:
            moved[:, i] = wrap(moved[:, i])
        return moved


class Variables:
    """The key → (offset, dimension) table over the blocks of the SE(2) kinds."""

    def __init__(self) -> None:
        self.poses = Block(3, angles=(2,))
        self.landmarks = Block(2)
        self.blocks = (self.poses, self.landmarks)
        self._position: dict[type[Key], int] = {PoseKey: 0, LandmarkKey: 1}
        self._row: dict[Key, int] = {}
        self.dim = 0

    def __contains__(self, key: Key) -> bool:
        return key in self._row

    def position(self, kind: type[Key]) -> int:
        """Where the block of the variables of ``kind`` is in ``blocks`` (and in ``values()``)."""
        return self._position[kind]

    def block(self, kind: type[Key]) -> Block:
        return self.blocks[self._position[kind]]

    def row(self, key: Key) -> int:
        """The key's row in its block; KeyError for a key not in the graph."""
        return self._row[key]

    def offset(self, key: Key) -> tuple[int, int]:
        """(offset in x, dimension) of the key's variable."""
        block = self.block(type(key))
        return int(block.offsets.view[self._row[key], 0]), block.dim

    def add(self, key: Key, value: npt.ArrayLike) -> int:
        """A new variable, placed last in x; its row in its block."""
        if key in self._row:
            raise ValueError(f"{key} is already a variable")
        block = self.block(type(key))
        row = block.n
        block.values.append(value)
        block.offsets.append(self.dim)
        block.keys.append(key)
        self._row[key] = row
        self.dim += block.dim
        return row

    def counts(self) -> tuple[int, ...]:
        return tuple(block.n for block in self.blocks)

    def truncate(self, counts: tuple[int, ...], dim: int) -> None:
        """Forget the variables created after ``counts()`` was taken (and ``dim`` was the dimension)."""
        for block, n in zip(self.blocks, counts, strict=True):
            for key in block.keys[n:]:
                del self._row[key]
            del block.keys[n:]
            block.values.truncate(n)
            block.offsets.truncate(n)
        self.dim = dim

    def values(self) -> tuple[np.ndarray, ...]:
        """The estimate, one (n, dim) array a block."""
        return tuple(block.values.view for block in self.blocks)

    def set_values(self, values: tuple[np.ndarray, ...]) -> None:
        for block, value in zip(self.blocks, values, strict=True):
            block.values.view[:] = value

    def retract(self, delta: np.ndarray, base: tuple[np.ndarray, ...]) -> tuple[np.ndarray, ...]:
        return tuple(block.retract(b, delta) for block, b in zip(self.blocks, base, strict=True))

    @property
    def nbytes(self) -> int:
        return sum(block.values.nbytes + block.offsets.nbytes for block in self.blocks)
