"""Fault injection: what goes wrong on a real rig, on purpose, at a given (simulated) time.

Bus faults wrap the plant's side of the bus (``FaultyBus``): frames of chosen COB-IDs are lost from a time on,
as with a broken cable or a node whose CAN controller went bus-off. Physical faults act on the plant: an
external torque on a joint (a collision), which a real drive meets with a following error.

Spec strings (``hil run --fault``), times in seconds of the run's clock:
    drop:0x703@2.5          frames with COB-ID 0x703 are lost from t = 2.5 s (node 3's heartbeat)
    drop:0x183,0x703@2.5    several COB-IDs
    silence:3@2.5           everything node 3 sends is lost (TPDOs, heartbeat, EMCY, SDO answers)
    collide:2:-800@3.0      −800 N·m on joint 2's link from t = 3.0 s for 0.2 s (a collision)
    collide:2:-800@3.0+0.5  the same for 0.5 s

The run's clock is the master's (the timestamps of its SYNCs): nothing is injected before cyclic operation.
"""
from __future__ import annotations

import re
from dataclasses import dataclass

import can


class FaultSpecError(ValueError):
    """A fault spec that cannot be parsed; one line."""


@dataclass(frozen=True)
class Drop:
    cob_ids: frozenset
    after: float = 0.0

    def hits(self, cob_id: int, now: float) -> bool:
        return cob_id in self.cob_ids and now >= self.after


@dataclass(frozen=True)
class Collide:
    node: int
    torque: float
    after: float
    duration: float = 0.2


def node_cob_ids(node: int) -> frozenset:
    """Every COB-ID a node sends in the pre-defined connection set."""
    return frozenset({0x80 + node, 0x180 + node, 0x280 + node, 0x380 + node, 0x480 + node, 0x580 + node,
                      0x700 + node})


_NUM = r"(?:0x[0-9a-fA-F]+|\d+)"


def parse(spec: str):
    """One fault from its spec string."""
    text = spec.strip()
    m = re.fullmatch(rf"drop:({_NUM}(?:,{_NUM})*)@(\d+(?:\.\d+)?)", text)
    if m:
        return Drop(frozenset(int(x, 0) for x in m[1].split(",")), float(m[2]))
    m = re.fullmatch(r"silence:(\d+)@(\d+(?:\.\d+)?)", text)
    if m:
        return Drop(node_cob_ids(int(m[1])), float(m[2]))
    m = re.fullmatch(r"collide:(\d+):(-?\d+(?:\.\d+)?)@(\d+(?:\.\d+)?)(?:\+(\d+(?:\.\d+)?))?", text)
    if m:
        return Collide(int(m[1]), float(m[2]), float(m[3]), float(m[4]) if m[4] else 0.2)
    raise FaultSpecError(f"fault {spec!r}: expected drop:COBID[,COBID]@T, silence:NODE@T or "
                         f"collide:NODE:NM@T[+DURATION]")


class FaultyBus(can.BusABC):
    """A bus whose sent frames go through drop rules first (the plant's transmit side).

    ``clock()`` is the run's time, or None before the run's clock starts (no rule applies then)."""

    def __init__(self, inner: can.BusABC, drops=(), clock=lambda: None):
        self.inner = inner
        self.drops = list(drops)
        self.clock = clock
        self.dropped = 0
        self.channel_info = f"{inner.channel_info} with fault injection"
        super().__init__(channel=getattr(inner, "channel_id", None))

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        now = self.clock()
        if now is not None:
            for rule in self.drops:
                if rule.hits(msg.arbitration_id, now):
                    self.dropped += 1
                    return
        self.inner.send(msg, timeout)

    def _recv_internal(self, timeout):
        return self.inner.recv(timeout), True

    def recv(self, timeout=None):
        return self.inner.recv(timeout)

    def shutdown(self) -> None:
        super().shutdown()
        self.inner.shutdown()


class Collisions:
    """Plant peripheral applying the collide faults at their time on the master's clock (SYNC timestamps)."""

    def __init__(self, faults):
        self.pending = sorted(faults, key=lambda f: f.after)
        self.active: list[tuple[float, Collide]] = []

    def on_cycle(self, plant) -> None:
        pass

    def on_sync(self, counter, plant) -> None:
        now = plant.sync_time
        while self.pending and now >= self.pending[0].after:
            f = self.pending.pop(0)
            plant.push(f.node, f.torque)
            self.active.append((f.after + f.duration, f))
        for end, f in list(self.active):
            if now >= end:
                plant.push(f.node, 0.0)
                self.active.remove((end, f))
