"""python-can's ``virtual`` interface with a cheaper copy per receiver.

``VirtualBus.send`` deep-copies each frame for every other instance on the channel (~7 µs a frame, DESIGN.md §7),
which is most of a lockstep cycle's cost. This subclass shares python-can's channel registry, so it talks to
plain ``VirtualBus`` instances (the ``canopen`` library's, a user's) exactly as they talk to each other; it only
builds each receiver's copy with the Message constructor instead of ``deepcopy``, and answers a non-blocking
``recv(0)`` without the blocking machinery. Both are the bulk of the in-process cycle's bus cost.
"""
from __future__ import annotations

import queue
import time

from can import CanOperationError, Message
from can.interfaces.virtual import VirtualBus


class LeanVirtualBus(VirtualBus):
    def send(self, msg: Message, timeout: float | None = None) -> None:
        self._check_if_open()
        timestamp = msg.timestamp if self.preserve_timestamps else time.time()
        data = bytes(msg.data)
        own = self.queue
        all_sent = True
        for bus_queue in self.channel:
            if bus_queue is own and not self.receive_own_messages:
                continue
            copy = Message(timestamp=timestamp, arbitration_id=msg.arbitration_id, is_extended_id=msg.is_extended_id,
                           is_remote_frame=msg.is_remote_frame, is_error_frame=msg.is_error_frame,
                           channel=self.channel_id, dlc=msg.dlc, data=data, is_fd=msg.is_fd,
                           is_rx=bus_queue is not own, bitrate_switch=msg.bitrate_switch,
                           error_state_indicator=msg.error_state_indicator, check=False)
            try:
                bus_queue.put(copy, block=True, timeout=timeout)
            except queue.Full:
                all_sent = False
        if not all_sent:
            raise CanOperationError("Could not send message to one or more recipients")

    def recv(self, timeout: float | None = None) -> Message | None:
        if timeout == 0 and not self._filters:
            self._check_if_open()
            # deque.popleft is atomic under the GIL; a getter blocked in another thread re-checks the deque
            # when woken, so skipping the queue's condition here is safe for this unbounded queue
            try:
                return self.queue.queue.popleft()
            except IndexError:
                return None
        return super().recv(timeout)
