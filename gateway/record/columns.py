"""Columns that grow: preallocated numpy blocks, one row per cycle (or per frame).

Rows are written into the current block (``cols.q_act[k] = ...`` with k from ``next_row``); a full block is
kept and a new one started, so growing never copies what is written (a doubling array would stall one
cycle for tens of ms at 60 000 rows). ``slice(i0, i1)`` gives rows by their run-wide index as contiguous
arrays (a view within one block), ``view()`` the whole run.
"""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np


class Columns:
    """A fixed set of named columns: spec maps name → (numpy dtype, shape of one row)."""

    def __init__(self, spec: dict[str, tuple], block: int = 16384) -> None:
        self._spec = dict(spec)
        self.block = max(int(block), 16)
        self.n = 0                      # rows committed, run-wide
        self._blocks: list[dict[str, np.ndarray]] = []
        self._base = 0                  # run-wide index of the current block's first row
        self._new_block()
        self._base = 0

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(self._spec)

    def _new_block(self) -> None:
        # np.zeros: the pages are only touched when written
        blk = {name: np.zeros((self.block, *shape), dtype=dtype) for name, (dtype, shape) in self._spec.items()}
        self._blocks.append(blk)
        for name, arr in blk.items():
            setattr(self, name, arr)

    def next_row(self) -> int:
        """Index, in the current block, of the row to fill next; call ``commit`` after filling it."""
        k = self.n - self._base
        if k == self.block:
            self._new_block()
            self._base += self.block
            k = 0
        return k

    def commit(self) -> None:
        self.n += 1

    def last(self, name: str):
        """The last committed row of a column."""
        b, k = divmod(self.n - 1, self.block)
        return self._blocks[b][name][k]

    def slice(self, i0: int, i1: int) -> SimpleNamespace:
        """Rows i0..i1 (run-wide) of every column as attributes: views inside one block, else copies."""
        b0, b1 = i0 // self.block, max(i1 - 1, i0) // self.block
        out = {}
        for name in self._spec:
            if b0 == b1:
                off = b0 * self.block
                out[name] = self._blocks[b0][name][i0 - off:i1 - off]
            else:
                parts = []
                for b in range(b0, b1 + 1):
                    off = b * self.block
                    parts.append(self._blocks[b][name][max(i0 - off, 0):min(i1 - off, self.block)])
                out[name] = np.concatenate(parts)
        return SimpleNamespace(**out)

    def view(self) -> dict[str, np.ndarray]:
        """Every committed row of every column (a view while the run fits one block, else one copy)."""
        return vars(self.slice(0, self.n))

    @property
    def nbytes_per_row(self) -> int:
        return sum(np.dtype(dtype).itemsize * int(np.prod(shape)) for dtype, shape in self._spec.values())
