"""Chirp FIFO: a circular buffer of the newest loops, written in place.

Rows are loops; each row has a fixed shape (whatever the caller stores per loop). Pushing a
batch overwrites the oldest rows; the storage is allocated once. Rows are kept in *ring*
order (optionally permuted by a fixed ``order``), not time order: ring position ``head``
holds the oldest loop once the buffer is full; with ``order`` the row of ring position ``p``
is ``data[order[p]]``. A DFT over ring order equals the time-ordered DFT times a phase ramp
``exp(2 pi j d head / N)`` per bin ``d``, which power spectra do not see.
"""

from __future__ import annotations

import numpy as np


class ChirpFifo:
    """Circular buffer of ``size`` loops of shape ``row_shape`` and dtype ``dtype``."""

    def __init__(
        self,
        size: int,
        row_shape: tuple[int, ...],
        dtype: np.dtype | type,
        order: np.ndarray | None = None,
    ) -> None:
        """``order[p]``: the storage row of ring position ``p`` (a permutation; default
        identity), for consumers that want the rows in another fixed order."""
        if size < 1:
            raise ValueError(f"ChirpFifo size must be >= 1, got {size}")
        self.size = size
        self.data = np.zeros((size, *row_shape), dtype=dtype)
        self._order = None if order is None else np.asarray(order, dtype=np.intp)
        if self._order is not None and not np.array_equal(np.sort(self._order), np.arange(size)):
            raise ValueError("ChirpFifo order must be a permutation of 0..size-1")
        self.head = 0  # next row to write = oldest row once full
        self.filled = 0

    @property
    def full(self) -> bool:
        return self.filled == self.size

    def reset(self) -> None:
        """Forget every loop (the storage is kept)."""
        self.head = 0
        self.filled = 0

    def push(self, rows: np.ndarray) -> None:
        """Append loops (``rows.shape == (n, *row_shape)``); only the newest ``size`` are kept."""
        n = rows.shape[0]
        if n > self.size:
            rows = rows[n - self.size :]
            n = self.size
        if self._order is not None:
            self.data[self._order[(self.head + np.arange(n)) % self.size]] = rows
        else:
            first = min(n, self.size - self.head)
            self.data[self.head : self.head + first] = rows[:first]
            if first < n:
                self.data[: n - first] = rows[first:]
        self.head = (self.head + n) % self.size
        self.filled = min(self.size, self.filled + n)
