"""Wire time on the virtual bus: a frame occupies the wire for its length, frames are arbitrated by identifier.

python-can's ``virtual`` interface delivers a frame the instant it is sent, so a 1 ms cycle that needs 1.4 ms of
wire looks fine there. With a bitrate in the bus spec (``virtual:rig0@1000000``) every bus instance of the channel
in this process shares one ``Wire``: a sent frame waits until the wire is free, competes with the other waiting
frames by identifier (lowest wins, as bitwise arbitration does), and reaches the receivers stamped with the time
its last bit left the wire. A receiver on wall-clock time does not see it earlier.

Time is the sender's timestamp (simulated time in lockstep, where the master calls ``advance`` up to each cycle's
deadline) or the wall clock for a sender that stamps nothing.
"""
from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field

import can

from gateway.bus import WALL_CLOCK
from gateway.protocol.framelen import frame_bits

STUFFING_MODES = ("exact", "worst", "nominal")
SYNC_ID = 0x080


def stuffed_bits(msg: can.Message) -> int:
    """Exact length of a classic data frame with its stuff bits (SOF..CRC stuffed), EOF and intermission."""
    if msg.is_extended_id:
        ident = msg.arbitration_id
        bits = [0] + _bits(ident >> 18, 11) + [1, 1] + _bits(ident & 0x3FFFF, 18) + [int(msg.is_remote_frame), 0, 0]
    else:
        bits = [0] + _bits(msg.arbitration_id, 11) + [int(msg.is_remote_frame), 0, 0]
    bits += _bits(msg.dlc, 4)
    if not msg.is_remote_frame:
        for byte in bytes(msg.data[:msg.dlc]):
            bits += _bits(byte, 8)
    bits += _bits(_crc15(bits), 15)
    stuff, run, last = 0, 0, None
    for b in bits:
        if b == last:
            run += 1
            if run == 5:
                stuff += 1
                last, run = 1 - b, 1     # the stuff bit is the complement and starts a new run
                continue
        else:
            last, run = b, 1
    return len(bits) + stuff + 10 + 3    # + CRC delimiter, ACK, EOF; + intermission


def _bits(value: int, width: int) -> list[int]:
    return [(value >> i) & 1 for i in range(width - 1, -1, -1)]


def _crc15(bits: list[int]) -> int:
    crc = 0
    for b in bits:
        nxt = b ^ ((crc >> 14) & 1)
        crc = (crc << 1) & 0x7FFF
        if nxt:
            crc ^= 0x4599
    return crc


@dataclass(order=True)
class _Pending:
    ready: float
    arbitration_id: int
    seq: int
    msg: can.Message = field(compare=False)
    sender: "WiredBus" = field(compare=False)


class Wire:
    """The shared wire of one virtual channel."""

    def __init__(self, bitrate: int, stuffing: str = "exact", clock: str = "wall") -> None:
        if clock not in ("wall", "sim"):
            raise ValueError(f"wire clock must be 'wall' or 'sim', not {clock!r}")
        self.clock = clock
        if stuffing not in STUFFING_MODES:
            raise ValueError(f"stuffing must be one of {', '.join(STUFFING_MODES)}, not {stuffing!r}")
        self.bitrate = bitrate
        self.stuffing = stuffing
        self.free_at = 0.0
        self.busy_time = 0.0          # seconds of wire used, for load figures
        self.frames = 0
        self.missed_sync = 0          # frames queued before a SYNC that only went out after it (late set-points)
        self._pending: list[_Pending] = []
        self._seq = 0
        self._lock = threading.RLock()
        self.users = 0                # open WiredBus instances; a wire nobody uses is made anew

    def bits(self, msg: can.Message) -> int:
        if self.stuffing == "exact":
            return stuffed_bits(msg)
        return frame_bits(msg.dlc, extended=msg.is_extended_id, stuffing=self.stuffing == "worst")

    def submit(self, msg: can.Message, ready: float, sender: "WiredBus") -> None:
        with self._lock:
            self._seq += 1
            self._pending.append(_Pending(ready, msg.arbitration_id, self._seq, msg, sender))
            self.advance(ready)

    def next_start(self) -> float | None:
        with self._lock:
            if not self._pending:
                return None
            return max(self.free_at, min(p.ready for p in self._pending))

    def advance(self, now: float) -> int:
        """Put on the wire every frame whose transmission starts by ``now``; returns how many."""
        sent = 0
        with self._lock:
            while self._pending:
                start = max(self.free_at, min(p.ready for p in self._pending))
                if start > now:
                    break       # a frame queued before ``start`` could still win the arbitration
                contenders = [p for p in self._pending if p.ready <= start]
                winner = min(contenders, key=lambda p: (p.arbitration_id, p.seq))
                self._pending.remove(winner)
                if winner.arbitration_id == SYNC_ID:
                    # what was queued before this SYNC and is still waiting misses it: a late set-point
                    self.missed_sync += sum(1 for p in self._pending if p.ready < winner.ready)
                duration = self.bits(winner.msg) / self.bitrate
                end = start + duration
                self.free_at = end
                self.busy_time += duration
                self.frames += 1
                winner.msg.timestamp = end
                winner.sender.inner.send(winner.msg)
                sent += 1
        return sent


_WIRES: dict[str, Wire] = {}
_WIRES_LOCK = threading.Lock()


def wire_for(channel: str, bitrate: int, stuffing: str = "exact", clock: str = "wall") -> Wire:
    """The one wire of a virtual channel in this process (made on first use; bitrate and clock must agree).

    ``clock="sim"``: frames carry simulated time and only senders and ``advance`` move the wire (lockstep);
    ``clock="wall"``: the wall clock moves it, receivers wait for a frame's last bit (real time).
    """
    with _WIRES_LOCK:
        wire = _WIRES.get(channel)
        if wire is None or not wire.users:
            wire = _WIRES[channel] = Wire(bitrate, stuffing, clock)
        elif (wire.bitrate, wire.clock) != (bitrate, clock):
            raise ValueError(f"virtual channel {channel!r} already runs at {wire.bitrate} bit/s on the "
                             f"{wire.clock} clock, not {bitrate} bit/s on the {clock} clock")
        wire.users += 1
        return wire


class WiredBus(can.BusABC):
    """A virtual bus instance whose frames go through the channel's ``Wire``."""

    def __init__(self, inner: can.BusABC, wire: Wire) -> None:
        self.inner = inner
        self.wire = wire
        self.wall_clock = wire.clock == "wall"
        self.channel_info = f"{inner.channel_info} with wire time at {wire.bitrate} bit/s"
        super().__init__(channel=getattr(inner, "channel_id", None))

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if not self.wall_clock and (not msg.timestamp or msg.timestamp > WALL_CLOCK):
            # On the simulated clock, a frame stamped by the wall clock (boot-up, SDO configuration before the
            # first SYNC) has no place on the wire's timeline: it passes as on a wire-less virtual bus.
            self.inner.send(msg, timeout)
            return
        ready = msg.timestamp if msg.timestamp else time.time()
        copy = can.Message(timestamp=ready, arbitration_id=msg.arbitration_id, is_extended_id=msg.is_extended_id,
                           is_remote_frame=msg.is_remote_frame, dlc=msg.dlc, data=bytes(msg.data),
                           is_error_frame=msg.is_error_frame)
        self.wire.submit(copy, ready, self)

    def advance(self, now: float) -> int:
        return self.wire.advance(now)

    def _recv_internal(self, timeout: float | None):
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            if self.wall_clock:
                self.wire.advance(time.time())
            remaining = None if deadline is None else max(deadline - time.monotonic(), 0.0)
            # on the wall clock, poll often enough to put waiting frames on the wire in time
            step = 0.0002 if self.wall_clock else 0.01
            msg = self.inner.recv(step if remaining is None else min(step, remaining))
            if msg is not None:
                if self.wall_clock and msg.timestamp > time.time():
                    time.sleep(msg.timestamp - time.time())    # not before its last bit has left the wire
                return msg, False
            if remaining is not None and remaining <= 0:
                return None, False

    def shutdown(self) -> None:
        if not self._is_shutdown:
            with _WIRES_LOCK:
                self.wire.users -= 1
        super().shutdown()
        self.inner.shutdown()
