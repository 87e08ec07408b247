"""One python-can bus for all the nodes of a plant (DESIGN §7: one bus instance per side).

The router routes NMT (broadcast and addressed), SDO requests, RPDOs (kept up to date when a node's
0x14xx changes) to the nodes, and SYNC: each node first applies its latched synchronous RPDOs, then
``on_sync(counter, timestamp)`` tells the plant, which steps and calls ``send_sync_tpdos`` on its nodes.
Remote frames, error frames and 29-bit frames are not CANopen traffic of these nodes and are ignored.
"""
from __future__ import annotations

import time
from typing import Callable

import can

from gateway.bus import FrameSender


class Router:
    def __init__(self, bus: can.BusABC, *, on_sync: Callable[[int | None, float], None] | None = None):
        self.bus = bus
        self.on_sync = on_sync
        self.devices: list = []
        self.sender = FrameSender(bus)        # for a caller that has the frame's timestamp (the plant)
        self._routes: dict[int, object] = {}
        self._sync_devices: dict[int, tuple] = {}      # SYNC COB-ID -> the devices consuming it, in order

    def add(self, device) -> None:
        if any(d.node_id == device.node_id for d in self.devices):
            raise ValueError(f"node {device.node_id} is already on this router")
        self.devices.append(device)
        device.on_routes_changed = self._rebuild
        self._rebuild()

    def _rebuild(self, _device=None) -> None:
        routes: dict[int, tuple] = {}
        for d in self.devices:
            for cob in d.rx_cob_ids():
                routes[cob] = routes.get(cob, ()) + (d,)     # an RPDO may have several consumers
        self._routes = routes
        sync: dict[int, tuple] = {}
        for d in self.devices:
            sync[d.sync_cob_id] = sync.get(d.sync_cob_id, ()) + (d,)
        self._sync_devices = sync

    def dispatch(self, msg: can.Message) -> bool:
        if msg.is_remote_frame or msg.is_error_frame or msg.is_extended_id:
            return False
        cob = msg.arbitration_id
        devs = self._routes.get(cob)
        if devs is not None:
            if len(devs) == 1:
                return devs[0].handle(cob, msg.data)
            data = msg.data
            return any([d.handle(cob, data) for d in devs])
        sync_devices = self._sync_devices.get(cob)
        if sync_devices is not None:
            data = msg.data
            counter = data[0] if len(data) else None
            for d in sync_devices:
                d.sync_received(counter)
            if self.on_sync is not None:
                self.on_sync(counter, msg.timestamp)
            return True
        if cob == 0:
            handled = False
            for d in self.devices:
                handled = d.handle(0, msg.data) or handled
            return handled
        return False

    def poll(self, timeout: float = 0.0) -> int:
        """Receive and dispatch until the bus is empty (waiting at most ``timeout`` s for the first
        frame); returns the number of frames received."""
        recv = self.bus.recv
        msg = recv(timeout)
        if msg is None:
            return 0
        dispatch = self.dispatch
        dispatch(msg)
        n = 1
        take = getattr(self.bus, "take_all", None)      # the in-process virtual bus: what is queued at once
        if take is not None:
            while batch := take():
                for msg in batch:
                    dispatch(msg)
                n += len(batch)
            return n
        while (msg := recv(0)) is not None:
            n += 1
            dispatch(msg)
        return n

    def send(self, cob_id: int, data: bytes, timestamp: float | None = None) -> None:
        """What devices transmit through; ``timestamp`` (virtual bus) is the simulated time of the frame."""
        self.sender.send(cob_id, data, time.time() if timestamp is None else timestamp)


class RouterThread:
    """Pump a router from a background thread (an external controller's bus, or a test peer that blocks,
    like canopen's RemoteNode). ``tick=True`` also advances each device's timers on its clock.
    Use as a context manager; ``stop()`` joins the thread."""

    def __init__(self, router: Router, *, poll: float = 0.002, tick: bool = False):
        import threading
        self.router = router
        self._poll = poll
        self._tick = tick
        self._stop = threading.Event()
        self.error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name="router", daemon=True)

    def _run(self) -> None:
        try:
            while not self._stop.is_set():
                self.router.poll(self._poll)
                if self._tick:
                    for d in self.router.devices:
                        d.tick(d.clock())
        except BaseException as exc:   # kept for the owner: a dead pump must not go unnoticed
            self.error = exc

    def start(self) -> "RouterThread":
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._thread.join()
        if self.error is not None:
            raise RuntimeError(f"router thread failed: {self.error!r}") from self.error

    def __enter__(self) -> "RouterThread":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()
