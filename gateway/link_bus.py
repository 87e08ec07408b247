"""A point-to-point CAN link between two processes on one machine: the run and its plant on the second core.

python-can's ``virtual`` bus lives in one process. This link carries the same frames, stamps included, over a
Unix SOCK_SEQPACKET socket pair, so a plant forked off the run (gateway.plant_fork) sees exactly the traffic
an in-process plant sees. Each end is a python-can bus.

Frames are sent in batches: a process that sends stores its frames and writes them as one packet when it
next waits for the peer (``recv`` with nothing queued), when it sends a SYNC (the master's cycle is out: the
plant may start on it at once), at 64 frames, on ``flush()`` and at ``shutdown()``. One packet per direction
and cycle instead of one write per frame: a write that wakes the other process costs tens of µs here.

Besides CAN frames the link carries the plant's true state (``send_state``): what a simulator knows and a
bus does not (the links' true angles, for the run record). It is never delivered as a frame and never logged.
"""
from __future__ import annotations

import collections
import select
import socket
import struct
import time
from typing import Optional

import can
from can import Message

_FRAME = struct.Struct("<BdIBB8s")      # kind 0, timestamp, arbitration id, flags, dlc, data
_KIND_FRAME, _KIND_STATE = 0, 1
_EXT, _RTR, _ERR = 1, 2, 4
_STATE_HEAD = struct.Struct("<BdH")     # kind 1, stamp, joints; then q and qd as 2·n doubles
SYNC_COB_ID = 0x080
BATCH_FRAMES = 64
_PACKET = 1 << 16                       # bytes: more than BATCH_FRAMES frames and a state
SPIN = 1e-3                             # s a wait spins before it sleeps (see _read)


def pair() -> tuple[socket.socket, socket.socket]:
    """Two connected sockets: one for each end of a link."""
    return socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)


class PlantState:
    """The plant's true state at one SYNC: its stamp (the SYNC's timestamp), link angles q and speeds qd."""
    __slots__ = ("stamp", "q", "qd")

    def __init__(self, stamp: float, q: tuple, qd: tuple):
        self.stamp, self.q, self.qd = stamp, q, qd


class LinkBus(can.BusABC):
    """One end of a link (a python-can bus). ``channel`` names it in logs only."""

    def __init__(self, sock: socket.socket, channel: str = "link", *, spin: float = SPIN, **kwargs):
        super().__init__(channel=channel, **kwargs)
        self.spin = spin
        self.idle = None                     # see _read
        self.idle_fd: int | None = None
        self.channel_info = f"process link {channel}"
        self.channel = channel
        self._sock = sock
        self._out = bytearray()
        self._count = 0
        self._queue: collections.deque[Message] = collections.deque()
        self.state_received: Optional[PlantState] = None     # the peer's last send_state
        self.peer_closed = False
        self._is_shutdown = False

    # ---- out ----------------------------------------------------------------------------------------------
    def send(self, msg: Message, timeout: float | None = None) -> None:
        flags = (_EXT if msg.is_extended_id else 0) | (_RTR if msg.is_remote_frame else 0) \
            | (_ERR if msg.is_error_frame else 0)
        data = msg.data
        self._out += _FRAME.pack(_KIND_FRAME, msg.timestamp, msg.arbitration_id, flags, msg.dlc,
                                 bytes(data) if data else b"")
        self._count += 1
        if msg.arbitration_id == SYNC_COB_ID or self._count >= BATCH_FRAMES:
            self.flush()

    def send_state(self, stamp: float, q, qd) -> None:
        """The plant's true state after a SYNC (goes with that SYNC's frames, in the same packet)."""
        n = len(q)
        self._out += _STATE_HEAD.pack(_KIND_STATE, stamp, n) + struct.pack(f"<{2 * n}d", *q, *qd)
        self._count += 1

    def flush(self) -> None:
        if not self._out:
            return
        try:
            if not self.peer_closed:
                self._sock.sendall(self._out)
        except OSError:
            # the other process is gone: what is sent now is lost, as on a bus nobody else is on (the master
            # learns it from the TPDOs that do not come, a plant from peer_closed)
            self.peer_closed = True
        finally:
            self._out.clear()
            self._count = 0

    # ---- in -----------------------------------------------------------------------------------------------
    def _read(self, timeout: float | None) -> None:
        """Wait up to ``timeout`` s (None: for ever) for a packet, then take every packet already there.

        A wait first spins (non-blocking reads) for up to ``spin`` s, then sleeps in select: a process that
        sleeps here takes ~50-100 µs to wake (its idle virtual CPU is halted), the peer's whole turn. Where
        ``idle`` is set (a callable doing one small piece of other work, True if it did any, with ``idle_fd``
        to wake it), the wait does that work instead of spinning, and sleeps on both."""
        sock = self._sock
        if timeout is not None and timeout <= 0:
            self._take()
            return
        now = time.perf_counter
        start = now()
        spin_end = start + (self.spin if timeout is None else min(self.spin, timeout))
        end = None if timeout is None else start + timeout
        idle = self.idle
        while True:
            if self._take():
                return
            if self.peer_closed:
                return
            if idle is not None and idle():
                continue
            t = now()
            if end is not None and t >= end:
                return
            if t < spin_end:
                continue
            fds = [sock] if self.idle_fd is None else [sock, self.idle_fd]
            ready, _, _ = select.select(fds, [], [], None if end is None else end - t)
            if not ready:
                return
            spin_end = now() + self.spin if sock not in ready else spin_end

    def _take(self) -> bool:
        """Every packet already there, without waiting; True if there was one (or the peer closed)."""
        got = False
        recv = self._sock.recv
        while True:
            try:
                packet = recv(_PACKET, socket.MSG_DONTWAIT)
            except BlockingIOError:
                return got
            except OSError:
                packet = b""
            if not packet:
                self.peer_closed = True
                return True
            self._parse(packet)
            got = True

    def _parse(self, packet: bytes) -> None:
        queue, new = self._queue, _new
        n, k = len(packet), 0
        unpack = _FRAME.unpack_from
        size = _FRAME.size
        channel = self.channel
        while k < n:
            if packet[k] == _KIND_FRAME:
                _, stamp, cob, flags, dlc, data = unpack(packet, k)
                k += size
                msg = new(Message)        # the constructor's work, slot by slot (as gateway.lean_virtual)
                msg.timestamp = stamp
                msg.arbitration_id = cob
                msg.is_extended_id = bool(flags & _EXT)
                msg.is_remote_frame = remote = bool(flags & _RTR)
                msg.is_error_frame = bool(flags & _ERR)
                msg.channel = channel
                msg.is_fd = False
                msg.is_rx = True
                msg.bitrate_switch = False
                msg.error_state_indicator = False
                msg.data = bytearray() if remote else bytearray(data[:dlc])
                msg.dlc = dlc
                queue.append(msg)
            else:
                _, stamp, joints = _STATE_HEAD.unpack_from(packet, k)
                k += _STATE_HEAD.size
                values = struct.unpack_from(f"<{2 * joints}d", packet, k)
                k += 16 * joints
                self.state_received = PlantState(stamp, values[:joints], values[joints:])

    def _refill(self, timeout: float | None) -> None:
        """With nothing queued: send what this end holds (the peer may be waiting for it, or handling the last
        frames made it), then wait up to ``timeout`` s for more."""
        if not self._queue:
            self.flush()
            if not self.peer_closed:
                self._read(timeout)

    def _recv_internal(self, timeout: Optional[float]):
        self._refill(timeout)
        if self._queue:
            return self._queue.popleft(), False
        return None, False

    def recv(self, timeout: float | None = None) -> Message | None:
        if self._filters:
            return super().recv(timeout)
        # BusABC.recv's loop and its log call per frame, without filters to apply: one wait, one frame
        self._refill(timeout)
        return self._queue.popleft() if self._queue else None

    def take_all(self) -> list[Message]:
        """Every frame already here, in order, without waiting (what ``recv(0)`` until None gives)."""
        if self._filters:
            out = []
            while (msg := self.recv(0)) is not None:
                out.append(msg)
            return out
        self._refill(0.0)
        out = list(self._queue)
        self._queue.clear()
        return out

    def wait_state(self, stamp: float, timeout: float) -> Optional[PlantState]:
        """The peer's state for the SYNC stamped ``stamp``, waiting up to ``timeout`` s for it (frames that
        come meanwhile stay queued); None if it did not come."""
        end = time.monotonic() + timeout
        while True:
            got = self.state_received
            if got is not None and got.stamp >= stamp:
                return got
            left = end - time.monotonic()
            if left <= 0 or self.peer_closed:
                return None
            self.flush()
            self._read(left)

    def discard(self) -> None:
        """Drop this end without a word: a forked process's copy of the other process's end (what it holds
        to send is the other's to send)."""
        self._out.clear()
        self._sock.close()
        self._is_shutdown = True

    def fileno(self) -> int:
        return self._sock.fileno()

    def shutdown(self) -> None:
        if self._is_shutdown:
            return
        self.flush()
        self._sock.close()
        super().shutdown()


_new = object.__new__
