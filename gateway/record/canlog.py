"""The run's CAN log in candump ``-l`` format, written as the run goes.

One line per frame, ``(1700000000.123456) can0 181#0123456789ABCDEF T``: seconds with microseconds, the
channel, ID#DATA as candump writes it (3 hex digits for 11-bit, 8 for 29-bit identifiers, ``R`` for remote
frames, ``##F`` for CAN FD), and the direction as seen by the master, ``T`` sent, ``R`` received (the
extra-info field of can-utils' log format: python-can's LogReader reads it as ``is_rx``; canplayer ignores
it; log2asc turns it into Tx/Rx).

Timestamps are the run's clock (simulated time in lockstep) plus an epoch, so tools show a date and the
simulated seconds read off the fractional part. A stamp after 2001 (> 1e9 s) is taken as wall-clock time
already (a master stamps its boot-up SDO traffic by the wall clock, its cycles by simulated time) and is
written as it is; the default epoch is fixed at the first run-clock stamp, to the next whole second after
the wall clock and every wall-clock stamp so far, so the boot-up comes before the cycles. They never go
backwards (a frame stamped earlier than the
one before is written with the earlier line's time, and counted). Lines are buffered and written with one
``write`` + ``flush`` when ``mark(t)`` finds ``flush_seconds`` of run time gone by since the last flush, so a
process killed by SIGKILL leaves a file that ends with the last complete flush (whole lines, whole cycles).
"""
from __future__ import annotations

import math
import os
import time
from pathlib import Path

import can

from gateway.protocol.framelen import frame_bits

from .errors import RecordError

WALL_CLOCK = 1e9           # s: stamps later than this (2001-09-09) are Unix time, not the run's clock
CAN_ERR_FLAG = 0x20000000
CAN_ERR_BUSERROR = 0x00000080
# bits on the wire by data length, without and with worst-case stuffing, [11-bit, 29-bit identifier]
_BITS = [tuple(frame_bits(n, extended=e) for n in range(9)) for e in (False, True)]
_BITS_WORST = [tuple(frame_bits(n, extended=e, stuffing=True) for n in range(9)) for e in (False, True)]


class CanLog:
    """Writer of can.log. ``frame`` per frame (fast path), ``mark`` once per cycle, ``close`` at the end.

    The line is made in ``frame`` (~0.5 µs): the "(time) channel " prefix is made once per distinct
    timestamp and the "ID#" part once per identifier, since a cycle's frames share a few of each (a numpy
    batch formatter was tried and was slower at a cycle's worth of frames). ``frame`` also counts the
    cycle's bus bits (``take_cycle_counts``), so the recorder's tap costs one call per frame.
    """

    def __init__(self, path: Path, *, channel: str = "can0", epoch_us: int | None = None,
                 flush_seconds: float = 0.01) -> None:
        if not (isinstance(channel, str) and channel and channel.isascii()
                and not any(ch.isspace() for ch in channel)):
            raise RecordError(f"CAN log channel name {channel!r}: needs a non-empty ASCII name without spaces, e.g. can0")
        try:
            flush_seconds = float(flush_seconds)
        except (TypeError, ValueError):
            flush_seconds = math.nan
        if not (flush_seconds >= 0.0 and math.isfinite(flush_seconds)):
            raise RecordError(f"CAN log flush interval {flush_seconds!r} s: needs a finite value ≥ 0")
        self.path = Path(path)
        try:
            self._f = self.path.open("xb")
        except OSError as err:
            raise RecordError(f"{self.path}: cannot create the CAN log: {err.strerror}") from None
        self.channel = channel
        self.epoch_us = None if epoch_us is None else int(epoch_us)
        self._last_wall = 0.0
        self.flush_seconds = flush_seconds
        self._lines: list[str] = []
        self._last_ts = None
        self._last_us = -(1 << 62)
        self._prefix = ""
        self._ids: dict[int, tuple] = {}
        self._flushed_t = -math.inf
        self.frames = 0
        self.clamped = 0            # frames whose timestamp went backwards and was held
        self.flushes = 0
        # bus use since the last cycle: classic data frames (remote, error and FD frames are not counted)
        self.cycle_frames = self.cycle_bits = self.cycle_bits_worst = 0

    def frame(self, msg: can.Message, rx: bool) -> None:
        ts = msg.timestamp
        if ts != self._last_ts:
            self._stamp(ts)
        self.frames += 1
        if msg.is_error_frame or msg.is_remote_frame or msg.is_fd:
            self._lines.append(self._prefix + self._special(msg, rx))
            return
        entry = self._ids.get(msg.arbitration_id | (1 << 31 if msg.is_extended_id else 0)) or self._id_entry(msg)
        n = msg.dlc
        self.cycle_frames += 1
        self.cycle_bits += entry[1][n]
        self.cycle_bits_worst += entry[2][n]
        self._lines.append(self._prefix + entry[0] + msg.data.hex().upper() + (" R\n" if rx else " T\n"))

    def frames_of(self, msgs, rx: bool) -> None:
        """``frame(msg, rx)`` for each of a list of frames in order, in one call (a master's received batch)."""
        lines, ids = self._lines, self._ids
        end = " R\n" if rx else " T\n"
        prefix, last_ts = self._prefix, self._last_ts
        n_classic = bits = worst = 0
        for msg in msgs:
            ts = msg.timestamp
            if ts != last_ts:
                self._stamp(ts)
                prefix, last_ts = self._prefix, ts
            if msg.is_error_frame or msg.is_remote_frame or msg.is_fd:
                lines.append(prefix + self._special(msg, rx))
                continue
            entry = ids.get(msg.arbitration_id | (1 << 31 if msg.is_extended_id else 0)) or self._id_entry(msg)
            n = msg.dlc
            n_classic += 1
            bits += entry[1][n]
            worst += entry[2][n]
            lines.append(prefix + entry[0] + msg.data.hex().upper() + end)
        self.frames += len(msgs)
        self.cycle_frames += n_classic
        self.cycle_bits += bits
        self.cycle_bits_worst += worst

    def frames_flagged(self, rows, ext_bit: int, rx_bit: int) -> None:
        """``frame`` for classic data frames given as (timestamp, identifier, flags, dlc, data) rows, in order:
        ``flags & ext_bit`` marks a 29-bit identifier, ``flags & rx_bit`` a received frame (a writer process's
        packed frames, without a Message or a list per direction)."""
        lines, ids = self._lines, self._ids
        prefix, last_ts = self._prefix, self._last_ts
        n_classic = bits = worst = 0
        for ts, ident, flags, n, data in rows:
            if ts != last_ts:
                self._stamp(ts)
                prefix, last_ts = self._prefix, ts
            key = ident | (1 << 31) if flags & ext_bit else ident
            entry = ids.get(key) or self._entry(ident, bool(flags & ext_bit))
            n_classic += 1
            bits += entry[1][n]
            worst += entry[2][n]
            lines.append(prefix + entry[0] + data[:n].hex().upper() + (" R\n" if flags & rx_bit else " T\n"))
        self.frames += n_classic
        self.cycle_frames += n_classic
        self.cycle_bits += bits
        self.cycle_bits_worst += worst

    def _stamp(self, ts) -> None:
        """A new timestamp: the "(time) channel " prefix of its lines."""
        if ts is not None and ts > WALL_CLOCK:
            us = round(ts * 1e6)
            self._last_wall = max(self._last_wall, ts)
        else:
            us = round((ts or 0.0) * 1e6) + (self.epoch_us if self.epoch_us is not None else self.fix_epoch())
        if us < self._last_us:
            us = self._last_us
            self.clamped += 1
        self._last_us = us
        self._last_ts = ts
        self._prefix = f"({us // 1000000}.{us % 1000000:06d}) {self.channel} "

    def _id_entry(self, msg: can.Message) -> tuple:
        return self._entry(msg.arbitration_id, bool(msg.is_extended_id))

    def _entry(self, ident: int, ext: bool) -> tuple:
        """The "ID#" text and the frame's bits by data length, made once per identifier."""
        entry = self._ids[ident | (1 << 31 if ext else 0)] = (f"{ident:08X}#" if ext else f"{ident:03X}#",
                                                              _BITS[ext], _BITS_WORST[ext])
        return entry

    def fix_epoch(self) -> int:
        """The epoch (µs) added to run-clock stamps, fixed now if it is not yet."""
        if self.epoch_us is None:
            self.epoch_us = math.ceil(max(time.time(), self._last_wall)) * 1_000_000
        return self.epoch_us

    def take_cycle_counts(self) -> tuple[int, int, int]:
        """(frames, bits, worst-case bits) of the classic frames logged since the last call."""
        out = (self.cycle_frames, self.cycle_bits, self.cycle_bits_worst)
        self.cycle_frames = self.cycle_bits = self.cycle_bits_worst = 0
        return out

    @staticmethod
    def _special(msg: can.Message, rx: bool) -> str:
        if msg.is_error_frame:        # as python-can writes them: the error flag id, no direction
            return f"{CAN_ERR_FLAG | CAN_ERR_BUSERROR:08X}#{msg.data.hex().upper()}\n"
        ident = f"{msg.arbitration_id:08X}" if msg.is_extended_id else f"{msg.arbitration_id:03X}"
        if msg.is_remote_frame:
            data = f"R{msg.dlc}" if msg.dlc else "R"
        else:
            flags = (1 if msg.bitrate_switch else 0) | (2 if msg.error_state_indicator else 0)
            data = f"#{flags:X}{msg.data.hex().upper()}"
        return f"{ident}#{data}{' R' if rx else ' T'}\n"

    def mark(self, t: float) -> None:
        """End of a cycle at run time t (s): write and flush if flush_seconds have passed since the last flush."""
        if t - self._flushed_t >= self.flush_seconds:
            self.flush(t)

    def flush(self, t: float | None = None) -> None:
        if self._lines:
            self._f.write("".join(self._lines).encode("ascii"))
            self._lines.clear()
        self._f.flush()
        self.flushes += 1
        if t is not None:
            self._flushed_t = t

    def close(self) -> None:
        if self._f.closed:
            return
        self.flush()
        os.fsync(self._f.fileno())
        self._f.close()
