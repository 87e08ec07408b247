"""One simulated device (CiA 301/402 protocol, no physics) on a virtual channel of its own, a tester's bus beside
it and a clock the test sets: for frame-by-frame tests of NMT, SDO, PDO and EMCY."""
from __future__ import annotations

import uuid
from pathlib import Path

import can

import drives
from drives.device import Device
from drives.router import Router
from gateway.bus import open_bus

EDS = Path(drives.__path__[0]) / "eds" / "servo.eds"


class ManualClock:
    """The device's clock: time stands still until the test moves ``t``."""

    def __init__(self, t: float = 0.0):
        self.t = t

    def __call__(self) -> float:
        return self.t


class DeviceRig:
    """``dev`` on ``plant_bus`` behind a Router (polled by ``send``, not by a thread), ``tester`` on the same
    channel; ``frames()`` is what the tester received since the last call, as (COB-ID, data) pairs."""

    def __init__(self, node: int, name: str, *, t0: float = 0.0, on_sync=None, **device_kw):
        self.node = node
        self.chan = f"{name}-{uuid.uuid4().hex}"
        self.plant_bus = open_bus(f"virtual:{self.chan}")
        self.tester = open_bus(f"virtual:{self.chan}")
        self.clock = ManualClock(t0)
        self.router = Router(self.plant_bus, on_sync=on_sync)
        self.dev = Device(EDS, node, self.router.send, clock=self.clock, **device_kw)
        self.router.add(self.dev)

    def send(self, cob: int, data=b"") -> list[tuple[int, bytes]]:
        """A frame from the tester, the device's answer to it."""
        self.tester.send(can.Message(arbitration_id=cob, data=bytes(data), is_extended_id=False))
        self.router.poll(0)
        return self.frames()

    def sdo(self, data) -> list[tuple[int, bytes]]:
        """A raw SDO request to the device, its answer."""
        return self.send(0x600 + self.node, data)

    def frames(self) -> list[tuple[int, bytes]]:
        out = []
        while (m := self.tester.recv(0)) is not None:
            out.append((m.arbitration_id, bytes(m.data)))
        return out

    def close(self) -> None:
        self.plant_bus.shutdown()
        self.tester.shutdown()


class ServedNodes:
    """Servo devices (protocol, no physics) behind one Router on a virtual channel of their own, each storing
    its parameters in ``storage_dir``: a plant for the commands' tests, served with ``RouterThread(router)``."""

    def __init__(self, storage_dir: Path, name: str):
        self.chan = f"{name}-{uuid.uuid4().hex}"
        self.bus = open_bus(f"virtual:{self.chan}")
        self.router = Router(self.bus)
        self.storage_dir = Path(storage_dir)
        self.devices: dict[int, Device] = {}

    def add(self, node: int, serial: int) -> Device:
        dev = Device(drives.SERVO_EDS, node, self.router.send, factory={(0x1018, 4): serial},
                     storage=self.storage_dir / f"node{node}.json")
        self.router.add(dev)
        dev.power_on()
        self.devices[node] = dev
        return dev

    def close(self) -> None:
        self.bus.shutdown()
