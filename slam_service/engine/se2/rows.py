"""A growing array of rows: the storage of every variable and factor kind."""

from __future__ import annotations

import numpy as np


class Rows:
    """A growing (n, width) float or int array, with capacity doubling (amortized O(1) appends)."""

    def __init__(self, width: int, dtype: type = float) -> None:
        self._data: np.ndarray = np.zeros((16, width), dtype=dtype)
        self.n = 0

    def append(self, rows: object) -> None:
        rows = np.asarray(rows, dtype=self._data.dtype).reshape(-1, self._data.shape[1])
        need = self.n + len(rows)
        if need > len(self._data):
            grown = np.zeros((max(need, 2 * len(self._data)), self._data.shape[1]), dtype=self._data.dtype)
            grown[: self.n] = self._data[: self.n]
            self._data = grown
        self._data[self.n:need] = rows
        self.n = need

    def truncate(self, n: int) -> None:
        self.n = n

    @property
    def view(self) -> np.ndarray:
        return self._data[: self.n]

    @property
    def nbytes(self) -> int:
        return self._data.nbytes
