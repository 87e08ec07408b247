"""Exceptions of the run recorder: one line naming the file (or the value) and what is wrong."""
from __future__ import annotations


class RecordError(ValueError):
    """A run folder, record file or recorder input that cannot be used as asked. One line for the user."""


class RepairError(RecordError):
    """An MCAP file that repair cannot turn into a complete one (not MCAP, nothing salvageable, target exists)."""
