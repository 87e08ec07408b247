"""CAN log files: reading any format python-can knows, converting between them (BLF/ASC for Vector tools).

python-can picks reader and writer by the file extension (.log candump, .asc, .blf, .trc, .csv, .mf4, ...). ASC
logs store times relative to a start date: they are read with absolute timestamps so a conversion keeps them.
"""
from __future__ import annotations

from pathlib import Path

import can


class LogError(ValueError):
    """A log that cannot be read or written as asked; one line."""


def read_log(path: Path):
    """Frames of a log, in order; LogError naming the file if python-can cannot read it."""
    path = Path(path)
    if not path.is_file():
        raise LogError(f"{path}: no such file")
    try:
        if path.suffix.lower() == ".asc":
            reader = can.ASCReader(str(path), relative_timestamp=False)
        else:
            reader = can.LogReader(str(path))
    except ValueError as exc:
        raise LogError(f"{path}: {exc}") from None
    try:
        yield from reader
    except (ValueError, IndexError, KeyError) as exc:
        raise LogError(f"{path}: not a readable {path.suffix or 'CAN'} log ({exc})") from None
    finally:
        stop = getattr(reader, "stop", None)
        if stop:
            stop()


def convert(src: Path, dst: Path) -> int:
    """Copy every frame of ``src`` into ``dst`` (format by extension); returns the number of frames."""
    dst = Path(dst)
    try:
        writer = can.Logger(str(dst))
    except ValueError as exc:
        raise LogError(f"{dst}: {exc}") from None
    n = 0
    try:
        for msg in read_log(src):
            writer.on_message_received(msg)
            n += 1
    finally:
        writer.stop()
    if n == 0:
        raise LogError(f"{src}: no frames in the log")
    return n
