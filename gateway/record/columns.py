"""Columns that grow: preallocated numpy blocks, one row per cycle (or per frame), doubled when full.

Each column is an attribute (``cols.q_act[k] = ...``), rebound when the block grows, so the per-cycle
writes are plain numpy item assignments; ``view()`` gives the filled rows without copying.
"""
from __future__ import annotations

import numpy as np


class Columns:
    """A fixed set of named columns: spec maps name → (numpy dtype, shape of one row)."""

    def __init__(self, spec: dict[str, tuple], capacity: int = 4096) -> None:
        self._spec = dict(spec)
        self.n = 0
        self.capacity = max(int(capacity), 16)
        for name, (dtype, shape) in self._spec.items():
            setattr(self, name, np.zeros((self.capacity, *shape), dtype=dtype))

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(self._spec)

    def next_row(self) -> int:
        """Index of the row to fill next (grows the blocks when full); call ``commit`` after filling it."""
        if self.n == self.capacity:
            self._grow()
        return self.n

    def commit(self) -> None:
        self.n += 1

    def _grow(self) -> None:
        cap = self.capacity * 2
        for name in self._spec:
            old = getattr(self, name)
            new = np.zeros((cap, *old.shape[1:]), dtype=old.dtype)
            new[: self.n] = old[: self.n]
            setattr(self, name, new)
        self.capacity = cap

    def view(self) -> dict[str, np.ndarray]:
        """The filled rows of every column (views, not copies)."""
        return {name: getattr(self, name)[: self.n] for name in self._spec}

    @property
    def nbytes(self) -> int:
        return sum(getattr(self, name).nbytes for name in self._spec)
