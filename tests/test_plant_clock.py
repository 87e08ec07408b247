"""The plant's clock (DESIGN.md §2): SYNC-locked runs are deterministic; before the first SYNC the plant
free-runs on the wall clock (an SDO-only script sees a drive move); once locked, a pause of the SYNC
producer stops time instead of letting the plant run on; with ``sync_loss`` the drives fault instead."""
import struct
import time
import uuid
from contextlib import contextmanager

import can
import pytest

import drives
from gateway.bus import open_bus
from gateway.protocol.cia402 import State
from gateway.sdo_client import BusFrameIO, SdoClient
from plant_helpers import Lockstep, Frame

NODES = (1, 2, 3, 4, 5, 6)


def lockstep_run() -> list[Frame]:
    """All six axes enabled in CSP, each streamed a smooth 0.02 rad move; every frame the master got."""
    with Lockstep(NODES) as rig:
        rig.start_operational()
        for n in NODES:
            rig.write(n, 0x1801, 1, 0x40000280 + n)                  # TPDO2 too: velocity and torque
            rig.enable(n, 8)
        holds = {n: rig.read(n, 0x6064) for n in NODES}
        rig.take()
        start = len(rig.frames)
        for i in range(400):
            s = min(i, 200) / 200.0
            shift = 3 * s * s - 2 * s ** 3                            # smooth 0 -> 1 over 0.2 s
            for n in NODES:
                step = rig.plant.axis(n).model.increments_per_link_rad * 0.02
                rig.send(0x200 + n, struct.pack("<Hi", 0x0F, holds[n] + round(shift * step)))
            rig.sync()
        return rig.frames[start:]


def test_two_lockstep_runs_give_bit_identical_streams():
    first, second = lockstep_run(), lockstep_run()
    tpdos = [f for f in first if 0x180 <= f.cob_id < 0x300]
    assert len(tpdos) == 400 * 6 * 2
    assert len({f.data for f in tpdos if 0x180 < f.cob_id < 0x200}) > 100       # the positions really moved
    assert first == second                                                     # timestamps, ids, data


def wait_until(condition, timeout: float = 5.0) -> None:
    """For the threaded plant: give its pump the time it needs on a loaded machine (not a timing test)."""
    end = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < end, "the plant's thread did not get there"
        time.sleep(0.002)


def send_sync(bus) -> None:
    bus.send(can.Message(arbitration_id=0x80, data=b"", is_extended_id=False, timestamp=time.time()))


@contextmanager
def served(**options):
    """Drive 1 served from its thread on a channel of its own; the test's bus there, and an SDO client on it."""
    channel = f"virtual:plant-clock-{uuid.uuid4().hex[:10]}"
    bus = open_bus(channel)
    try:
        with drives.serve(channel, nodes=(1,), robot="weld6", **options) as plant:
            yield plant, bus, SdoClient(BusFrameIO(bus), 1, timeout=3.0, od=plant.od)
    finally:
        bus.shutdown()


def test_an_sdo_only_script_moves_a_drive_before_any_sync():
    with served() as (plant, bus, sdo):
        k = plant.axis(1).model.increments_per_motor_rad
        sdo.write(0x6060, 0, 1)                                    # profile position
        for cw in (0x06, 0x07, 0x0F):
            sdo.write(0x6040, 0, cw)
        start = sdo.read(0x6064, 0)
        target = start + round(20.0 * k)                           # 20 motor rad
        sdo.write(0x6081, 0, round(200.0 * k))
        sdo.write(0x607A, 0, target)
        sdo.write(0x6040, 0, 0x1F)
        t0 = time.monotonic()
        reached = False
        while time.monotonic() - t0 < 20.0:                        # a bound, not a timing
            if sdo.read(0x6041, 0) & 0x0400:
                reached = True
                break
            time.sleep(0.01)
        moved = sdo.read(0x6064, 0)
        plant.check()
        assert reached                                             # target reached, on the wall clock
        # the axis holds there; at rest its integral and stiction may let it hunt about the window's edge
        assert moved == pytest.approx(target, abs=2 * sdo.read(0x6067, 0))
        assert not plant.synced and plant.time > 0.1                 # free-running: time went on by itself


def test_a_paused_sync_producer_stops_the_plant():
    with served() as (plant, bus, sdo):
        k = plant.axis(1).model.increments_per_motor_rad
        sync = lambda: send_sync(bus)
        sync()
        sdo.write(0x6060, 0, 3)                                    # profile velocity, turning
        sdo.write(0x60FF, 0, round(50.0 * k))
        for cw in (0x06, 0x07, 0x0F):
            sdo.write(0x6040, 0, cw)
        t_locked = plant.time
        for _ in range(100):
            sync()
            time.sleep(0.0005)
        wait_until(lambda: plant.time >= t_locked + 0.100 - 1e-9)    # the pump has caught up
        t_paused, p_paused = plant.time, plant.axis(1).motor_position
        assert t_paused == pytest.approx(t_locked + 0.100, abs=1e-9)
        assert plant.synced and plant.axis(1).state is State.OPERATION_ENABLED
        time.sleep(0.4)                                            # the master stalls for 400 ms
        assert plant.time == t_paused and plant.axis(1).motor_position == p_paused
        assert sdo.read(0x6064, 0) == sdo.read(0x6064, 0)          # SDO still answered, nothing moves
        for _ in range(10):
            sync()
        wait_until(lambda: plant.time >= t_paused + 0.010 - 1e-9)
        plant.check()
        assert plant.time == pytest.approx(t_paused + 0.010, abs=1e-9)
        assert plant.axis(1).motor_position > p_paused + 0.4        # 50 rad/s for 10 ms


def test_sync_loss_monitor_faults_the_drive_when_asked_for():
    with served(sync_loss=True) as (plant, bus, sdo):
        send_sync(bus)
        sdo.write(0x6060, 0, 3)
        for cw in (0x06, 0x07, 0x0F):
            sdo.write(0x6040, 0, cw)
        for _ in range(20):
            send_sync(bus)
            time.sleep(0.001)
        wait_until(lambda: plant.axis(1).fault_code != 0)            # the producer fell silent
        plant.check()
        assert plant.axis(1).fault_code == 0x8700
        assert sdo.read(0x603F, 0) == 0x8700
