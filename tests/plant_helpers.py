"""A bare lockstep SYNC producer for the plant tests (not a master: no boot-up logic, no configuration rules).

``Lockstep`` puts a plant in cooperative mode (``threaded=False``) on a fresh virtual channel and gives the
test the master's side of the bus: raw frames, NMT, SDO (a client whose waits pump the plant), RPDOs and
``sync()``, which sends one SYNC stamped with the simulated time, pumps the plant and returns what it
answered. Every frame the master's bus received is kept in ``frames`` as ``Frame(t, cob_id, data)``.
"""
from __future__ import annotations

import struct
import time
import uuid
from dataclasses import dataclass

import can

from drives.plant import Plant
from gateway.bus import open_bus
from gateway.protocol import cia402 as w
from gateway.protocol import nmt
from gateway.sdo_client import SdoClient

SYNC = 0x080
CW_SHUTDOWN, CW_SWITCH_ON, CW_ENABLE = 0x06, 0x07, 0x0F


@dataclass(frozen=True)
class Frame:
    t: float           # the frame's timestamp (simulated time once the plant is SYNC-locked)
    cob_id: int
    data: bytes


class PumpingIO:
    """BusFrameIO's interface for our SdoClient: every wait for a response pumps the cooperative plant."""

    def __init__(self, rig: "Lockstep"):
        self.rig = rig

    def send(self, cob_id: int, data: bytes) -> None:
        self.rig.send(cob_id, data)

    def recv(self, cob_id: int, timeout: float) -> bytes | None:
        end = time.monotonic() + timeout
        rig = self.rig
        while True:
            for i, f in enumerate(rig._unread):
                if f.cob_id == cob_id:
                    del rig._unread[i]
                    return f.data
            if time.monotonic() > end:
                return None
            rig.pump()


class Lockstep:
    """A plant (cooperative) and the master's bus on one new virtual channel. A context manager."""

    def __init__(self, nodes=(2,), *, robot="weld6", storage=None, q_start=None, start_sync: bool = True,
                 **plant_options):
        self.channel = f"plant-test-{uuid.uuid4().hex[:12]}"
        self.spec = f"virtual:{self.channel}"
        self.bus = open_bus(self.spec)               # opened first: the boot-up frames are on it
        self.frames: list[Frame] = []
        self._unread: list[Frame] = []
        self.sync_count = 0
        self.plant = Plant(self.spec, nodes, robot, storage=storage, q_start=q_start, threaded=False,
                           **plant_options)
        self.plant.start()
        self.nodes = sorted(self.plant.axes)
        if start_sync:                               # lock the plant before anything else: deterministic runs
            self.sync()

    # ---- bus ----------------------------------------------------------------------------------------------
    @property
    def t(self) -> float:
        """Simulated time of the last SYNC sent, s."""
        return self.sync_count * self.plant.cycle

    def send(self, cob_id: int, data=b"") -> None:
        self.bus.send(can.Message(arbitration_id=cob_id, data=bytes(data), is_extended_id=False,
                                  timestamp=self.t, check=False))

    def pump(self) -> list[Frame]:
        """Let the plant handle what is on the bus; returns (and records) what it sent."""
        self.plant.pump()
        self.plant.check()
        got = []
        while (m := self.bus.recv(0)) is not None:
            got.append(Frame(m.timestamp, m.arbitration_id, bytes(m.data)))
        self.frames += got
        self._unread += got
        return got

    def take(self, cob_id: int | None = None) -> list[Frame]:
        """The frames received and not yet taken (of one COB-ID, or all)."""
        self.pump()
        if cob_id is None:
            out, self._unread = self._unread, []
            return out
        out = [f for f in self._unread if f.cob_id == cob_id]
        self._unread = [f for f in self._unread if f.cob_id != cob_id]
        return out

    def sync(self, n: int = 1, counter: int | None = None) -> list[Frame]:
        """Send ``n`` SYNCs, pumping after each; returns the frames that came back."""
        out = []
        for _ in range(n):
            self.sync_count += 1
            self.send(SYNC, b"" if counter is None else bytes((counter,)))
            out += self.pump()
        return out

    def nmt(self, command: int, node: int = 0) -> list[Frame]:
        self.send(nmt.NMT_COB_ID, nmt.command_frame(command, node))
        return self.pump()

    # ---- SDO ----------------------------------------------------------------------------------------------
    def sdo(self, node: int) -> SdoClient:
        return SdoClient(PumpingIO(self), node, timeout=1.0, od=self.plant.od)

    def read(self, node: int, index: int, sub: int = 0):
        return self.sdo(node).read(index, sub)

    def write(self, node: int, index: int, sub: int, value) -> None:
        self.sdo(node).write(index, sub, value)

    # ---- CiA 402 by the default PDOs ----------------------------------------------------------------------
    def rpdo1(self, node: int, controlword: int, target: int = 0) -> None:
        """RPDO1 (controlword, target position), event-driven in the factory mapping: applied on reception."""
        self.send(0x200 + node, struct.pack("<Hi", controlword, target))
        self.pump()

    def controlword(self, node: int, cw: int) -> int:
        """Write the controlword by SDO; returns the statusword read back at once (before the next SYNC)."""
        self.write(node, 0x6040, 0, cw)
        return self.read(node, 0x6041, 0)

    def statusword(self, node: int) -> int:
        return self.read(node, 0x6041, 0)

    def enable(self, node: int, mode: int) -> None:
        """Mode, then shutdown / switch on / enable operation, by SDO (PRE-OPERATIONAL is enough)."""
        self.write(node, 0x6060, 0, mode)
        for cw in (CW_SHUTDOWN, CW_SWITCH_ON, CW_ENABLE):
            self.write(node, 0x6040, 0, cw)
        state = w.decode_state(self.statusword(node))
        if state is not w.State.OPERATION_ENABLED:
            raise AssertionError(f"node {node} did not enable: {state}")

    def start_operational(self, node: int = 0) -> None:
        self.nmt(nmt.START, node)

    def tpdos(self, cob_id: int) -> list[Frame]:
        return [f for f in self.frames if f.cob_id == cob_id]

    # ---- life cycle ---------------------------------------------------------------------------------------
    def close(self) -> None:
        self.plant.close()
        self.bus.shutdown()

    def __enter__(self) -> "Lockstep":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def tpdo1(frame: Frame) -> tuple[int, int]:
    """(statusword, position actual) of the factory TPDO1."""
    return struct.unpack("<Hi", frame.data)


def state_of(statusword: int) -> w.State:
    return w.decode_state(statusword)
