"""python-can's ``virtual`` interface with a cheaper copy per receiver and a cheaper queue.

``VirtualBus.send`` deep-copies each frame for every other instance on the channel (~7 µs a frame, DESIGN.md §7)
and every put/get goes through a locked condition: most of a lockstep cycle's cost. This subclass shares
python-can's channel registry, so it talks to plain ``VirtualBus`` instances (the ``canopen`` library's, a
user's) exactly as they talk to each other. It builds each receiver's copy by filling a bare Message's slots
(what the constructor does, without its keyword-argument call: ~0.3 µs instead of ~1.5) rather than by
``deepcopy``, and its own receive queue takes frames without the lock unless its owner is blocked waiting.
"""
from __future__ import annotations

import queue
import time

from can import CanOperationError, Message
from can.interfaces.virtual import VirtualBus, channels, channels_lock


class _FastQueue(queue.Queue):
    """An unbounded receive queue: ``put`` appends without the lock and only notifies a getter that waits.

    A getter marks itself waiting under the lock and looks at the deque again before it sleeps, so a frame
    appended in between is never missed (deque operations are atomic under the GIL)."""

    def __init__(self):
        super().__init__(0)
        self._waiting = 0

    def put(self, item, block=True, timeout=None):
        self.queue.append(item)
        if self._waiting:
            with self.not_empty:
                self.not_empty.notify()

    def put_nowait(self, item):
        self.put(item)

    def get(self, block=True, timeout=None):
        try:
            return self.queue.popleft()
        except IndexError:
            if not block:
                raise queue.Empty from None
        end = None if timeout is None else time.monotonic() + timeout
        with self.not_empty:
            self._waiting += 1
            try:
                while not self.queue:
                    left = None if end is None else end - time.monotonic()
                    if left is not None and left <= 0:
                        raise queue.Empty
                    self.not_empty.wait(left)
                return self.queue.popleft()
            finally:
                self._waiting -= 1

    def qsize(self):
        return len(self.queue)

    def empty(self):
        return not self.queue


class LeanVirtualBus(VirtualBus):
    def __init__(self, channel="channel-0", receive_own_messages: bool = False, **kwargs):
        super().__init__(channel=channel, receive_own_messages=receive_own_messages, **kwargs)
        # swap python-can's queue for ours in the channel's list of receivers
        with channels_lock:
            fast = _FastQueue()
            members = channels[self.channel_id]
            members[members.index(self.queue)] = fast
            self.queue = fast

    def send(self, msg: Message, timeout: float | None = None) -> None:
        if not self._open:
            self._check_if_open()
        timestamp = msg.timestamp if self.preserve_timestamps else time.time()
        remote = msg.is_remote_frame
        data = msg.data
        own = self.queue
        own_too = self.receive_own_messages
        all_sent = True
        for bus_queue in self.channel:
            if bus_queue is own and not own_too:
                continue
            # the Message constructor's work, slot by slot; each receiver its own bytearray
            copy = _new(Message)
            copy.timestamp = timestamp
            copy.arbitration_id = msg.arbitration_id
            copy.is_extended_id = msg.is_extended_id
            copy.is_remote_frame = remote
            copy.is_error_frame = msg.is_error_frame
            copy.channel = self.channel_id
            copy.is_fd = msg.is_fd
            copy.is_rx = bus_queue is not own
            copy.bitrate_switch = msg.bitrate_switch
            copy.error_state_indicator = msg.error_state_indicator
            copy.data = bytearray() if remote or data is None else bytearray(data)
            copy.dlc = msg.dlc
            if type(bus_queue) is _FastQueue:
                bus_queue.queue.append(copy)
                if bus_queue._waiting:
                    with bus_queue.not_empty:
                        bus_queue.not_empty.notify()
                continue
            try:
                bus_queue.put(copy, block=True, timeout=timeout)
            except queue.Full:
                all_sent = False
        if not all_sent:
            raise CanOperationError("Could not send message to one or more recipients")

    def recv(self, timeout: float | None = None) -> Message | None:
        if timeout == 0 and self._open and not self._filters:
            try:
                return self.queue.queue.popleft()
            except IndexError:
                return None
        return super().recv(timeout)

    def take_all(self) -> list[Message]:
        """Every frame already received, in order, without waiting: what ``recv(0)`` until None gives (its
        filters applied), in one call instead of one per frame."""
        if self._filters or not self._open:
            out = []
            while (msg := self.recv(0)) is not None:
                out.append(msg)
            return out
        q = self.queue.queue
        out = []
        pop = q.popleft
        try:
            while True:
                out.append(pop())
        except IndexError:
            return out


_new = object.__new__
