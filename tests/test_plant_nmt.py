"""NMT of the plant's drives seen from the bus: boot-up, heartbeat bytes, PDOs and SDO per state, resets.

Lockstep on a virtual bus (tests/plant_helpers.py): every frame here is what a master would read.
"""
import pytest

from gateway.protocol import nmt
from gateway.protocol.cia402 import State
from gateway.sdo_client import SdoClient, SdoTimeoutError
from plant_helpers import Lockstep, PumpingIO, state_of

NODES = (1, 2, 3)


@pytest.fixture
def rig():
    with Lockstep(NODES) as r:
        yield r


def heartbeat_bytes(frames, node):
    return [f.data for f in frames if f.cob_id == 0x700 + node]


def test_every_node_boots_up_once_with_its_own_frame(rig):
    boot = [(f.cob_id, f.data) for f in rig.frames if 0x700 <= f.cob_id < 0x780]
    assert boot == [(0x700 + n, b"\x00") for n in NODES]
    for n in NODES:                                       # the drives come up in SWITCH ON DISABLED
        assert rig.read(n, 0x6041) & 0x4F == 0x40


def test_heartbeat_state_bytes_and_pdos_through_every_state(rig):
    for n in NODES:
        rig.write(n, 0x1017, 0, 10)                         # heartbeat every 10 ms of plant time
    rig.take()
    frames = rig.sync(20)
    assert heartbeat_bytes(frames, 2) == [b"\x7f", b"\x7f"]       # PRE-OPERATIONAL
    assert not [f for f in frames if 0x180 <= f.cob_id < 0x500]   # no PDO before start
    beats = [f.t for f in frames if f.cob_id == 0x702]
    assert beats[1] - beats[0] == pytest.approx(0.010, abs=1e-9)  # stamped in simulated time

    rig.nmt(nmt.START, 2)                                  # addressed: node 2 only
    frames = rig.sync(10)
    assert heartbeat_bytes(frames, 2) == [b"\x05"] and heartbeat_bytes(frames, 1) == [b"\x7f"]
    assert [f.cob_id for f in frames if 0x180 <= f.cob_id < 0x200] == [0x182] * 10   # TPDO1 each SYNC

    rig.nmt(nmt.START, 0)                                  # broadcast
    frames = rig.sync(10)
    assert {f.cob_id for f in frames if 0x180 <= f.cob_id < 0x200} == {0x181, 0x182, 0x183}

    rig.nmt(nmt.STOP, 3)
    frames = rig.sync(10)
    assert heartbeat_bytes(frames, 3) == [b"\x04"]                # heartbeat goes on in STOPPED
    assert 0x183 not in {f.cob_id for f in frames}
    quiet = SdoClient(PumpingIO(rig), 3, timeout=0.05, od=rig.plant.od)
    with pytest.raises(SdoTimeoutError):
        quiet.read(0x1000, 0)                               # no SDO in STOPPED

    rig.nmt(nmt.ENTER_PRE_OPERATIONAL, 3)
    frames = rig.sync(10)
    assert heartbeat_bytes(frames, 3) == [b"\x7f"] and 0x183 not in {f.cob_id for f in frames}
    assert rig.read(3, 0x1000) == 0x00020192                # SDO again


def holding_in_csp(rig, node: int) -> None:
    """All nodes operational, ``node`` enabled in CSP holding where it is for five cycles; the frames so far taken."""
    rig.start_operational()
    rig.enable(node, 8)
    rig.rpdo1(node, 0x0F, rig.read(node, 0x6064))
    rig.sync(5)
    rig.take()


def test_reset_communication_keeps_the_drive_and_its_application_values(rig):
    rig.write(2, 0x1017, 0, 10)
    rig.write(2, 0x6065, 0, 123456)                         # application object
    rig.write(2, 0x6081, 0, 777777)
    holding_in_csp(rig, 2)
    frames = rig.nmt(nmt.RESET_COMMUNICATION, 2)
    assert [(f.cob_id, f.data) for f in frames] == [(0x702, b"\x00")]
    frames = rig.sync(30)
    assert heartbeat_bytes(frames, 2) == []                  # 0x1017 is communication: back to 0
    assert 0x182 not in {f.cob_id for f in frames}           # PRE-OPERATIONAL again: no PDO
    assert rig.read(2, 0x6065) == 123456 and rig.read(2, 0x6081) == 777777
    assert state_of(rig.read(2, 0x6041)) is State.OPERATION_ENABLED   # the power stage is not NMT's


def test_reset_node_is_a_power_cycle_of_the_drive(rig):
    factory = rig.read(2, 0x6065)
    rig.write(2, 0x6065, 0, factory // 2)
    holding_in_csp(rig, 2)
    frames = rig.nmt(nmt.RESET_NODE, 2)
    assert [(f.cob_id, f.data) for f in frames] == [(0x702, b"\x00")]
    assert rig.read(2, 0x6065) == factory
    assert state_of(rig.read(2, 0x6041)) is State.SWITCH_ON_DISABLED
    assert rig.plant.axis(2).psm.log[-2:] == [(0, State.NOT_READY_TO_SWITCH_ON), (1, State.SWITCH_ON_DISABLED)]
    rig.nmt(nmt.START, 2)
    (tpdo,) = [f for f in rig.sync() if f.cob_id == 0x182]
    assert tpdo.data[0] & 0x4F == 0x40                       # statusword on the bus: SWITCH ON DISABLED
