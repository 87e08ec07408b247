"""NMT, heartbeat and the state rules of the device, frame by frame on a virtual bus (no physics)."""
import pytest

from drives.device import Device, DeviceError

from device_rig import EDS, DeviceRig

NODE = 5


class Rig(DeviceRig):
    def __init__(self, node=NODE, **kw):
        super().__init__(node, "nmt", t0=100.0, **kw)


@pytest.fixture
def rig():
    r = Rig()
    yield r
    r.close()


def sdo_read_u8(index, sub=0):
    return bytes([0x40, index & 0xFF, index >> 8, sub, 0, 0, 0, 0])


def test_boot_up_and_transitions(rig):
    seen = []
    rig.dev.on_nmt = lambda old, new, cmd: seen.append((old, new, cmd))
    rig.dev.power_on()
    assert rig.frames() == [(0x705, b"\x00")]
    assert rig.dev.nmt_state == "PRE-OPERATIONAL"
    rig.send(0x000, [0x01, NODE])
    assert rig.dev.nmt_state == "OPERATIONAL"
    rig.send(0x000, [0x02, 0])                     # broadcast
    assert rig.dev.nmt_state == "STOPPED"
    rig.send(0x000, [0x80, NODE])
    assert rig.dev.nmt_state == "PRE-OPERATIONAL"
    rig.send(0x000, [0x01, NODE + 1])              # another node's command
    assert rig.dev.nmt_state == "PRE-OPERATIONAL"
    assert seen == [("INITIALISING", "PRE-OPERATIONAL", None), ("PRE-OPERATIONAL", "OPERATIONAL", 1),
                    ("OPERATIONAL", "STOPPED", 2), ("STOPPED", "PRE-OPERATIONAL", 0x80)]


def test_sdo_only_in_pre_operational_and_operational(rig):
    rig.dev.power_on()
    rig.frames()
    assert rig.send(0x605, sdo_read_u8(0x1001)) == [(0x585, bytes([0x4F, 0x01, 0x10, 0, 0, 0, 0, 0]))]
    rig.send(0x000, [0x02, NODE])
    assert rig.send(0x605, sdo_read_u8(0x1001)) == []          # STOPPED: no SDO
    rig.send(0x000, [0x01, NODE])
    assert len(rig.send(0x605, sdo_read_u8(0x1001))) == 1


def test_heartbeat_producer_with_state_byte(rig):
    rig.dev.power_on()
    rig.frames()
    rig.send(0x605, [0x2B, 0x17, 0x10, 0, 100, 0, 0, 0])          # 0x1017 = 100 ms
    rig.frames()
    rig.clock.t += 0.099
    rig.dev.tick(rig.clock.t)
    assert rig.frames() == []
    rig.clock.t += 0.002
    rig.dev.tick(rig.clock.t)
    assert rig.frames() == [(0x705, b"\x7f")]
    rig.send(0x000, [0x02, NODE])
    rig.clock.t += 0.1
    rig.dev.tick(rig.clock.t)
    assert rig.frames() == [(0x705, b"\x04")]                      # heartbeat goes on in STOPPED
    rig.send(0x000, [0x01, NODE])
    rig.clock.t += 0.1
    rig.dev.tick(rig.clock.t)
    assert rig.frames() == [(0x705, b"\x05")]
    rig.clock.t += 0.35                                             # a late tick sends one, not a burst
    rig.dev.tick(rig.clock.t)
    assert rig.frames() == [(0x705, b"\x05")]


def test_reset_node_and_reset_communication(rig):
    rig.dev.power_on()
    rig.send(0x605, [0x2B, 0x17, 0x10, 0, 50, 0, 0, 0])           # communication object
    rig.send(0x605, [0x23, 0x65, 0x60, 0, 0x10, 0x27, 0, 0])      # 0x6065 = 10000, application object
    assert rig.dev.values[(0x1017, 0)] == 50 and rig.dev.values[(0x6065, 0)] == 10000
    rig.send(0x000, [0x01, NODE])
    rig.frames()
    assert rig.send(0x000, [0x82, NODE]) == [(0x705, b"\x00")]    # reset communication: boot-up again
    assert rig.dev.nmt_state == "PRE-OPERATIONAL"
    assert rig.dev.values[(0x1017, 0)] == 0                         # back to the EDS default
    assert rig.dev.values[(0x6065, 0)] == 10000                     # 0x6000 range untouched
    assert rig.send(0x000, [0x81, 0]) == [(0x705, b"\x00")]        # reset node
    assert rig.dev.values[(0x6065, 0)] == 262144


def test_factory_settings_survive_reset():
    r = Rig(factory={(0x1018, 4): 424242, (0x6091, 1): 120})
    try:
        r.dev.power_on()
        r.dev.values[(0x1018, 4)] = 1
        r.send(0x000, [0x81, NODE])
        assert r.dev.values[(0x1018, 4)] == 424242 and r.dev.values[(0x6091, 1)] == 120
        frames = r.send(0x605, sdo_read_u8(0x1018, 4))
        assert frames == [(0x585, bytes([0x43, 0x18, 0x10, 4]) + (424242).to_bytes(4, "little"))]
    finally:
        r.close()


def test_bad_factory_setting_is_refused():
    with pytest.raises(DeviceError, match="0x6091:01"):
        Device(EDS, 1, lambda c, d: None, factory={(0x6091, 1): 0})        # below LowLimit 1
    with pytest.raises(DeviceError, match="0x6091:09"):
        Device(EDS, 1, lambda c, d: None, factory={(0x6091, 9): 1})
    with pytest.raises(DeviceError, match="node id"):
        Device(EDS, 128, lambda c, d: None)


def test_heartbeat_consumer_loss_gives_emcy_and_pre_operational(rig):
    lost = []
    rig.dev.on_heartbeat_lost = lost.append
    rig.dev.power_on()
    # monitor node 0x7F (the master) with 50 ms: 0x1016:01 = 0x007F0032
    assert rig.send(0x605, [0x23, 0x16, 0x10, 1, 0x32, 0x00, 0x7F, 0x00])[-1][1][0] == 0x60
    assert rig.send(0x605, [0x23, 0x16, 0x10, 1, 0x32, 0x00, NODE, 0x00])[-1][1][4:] == bytes(
        [0x30, 0, 0x09, 0x06])                                     # its own node id: invalid value
    rig.send(0x000, [0x01, NODE])
    rig.clock.t += 1.0
    rig.dev.tick(rig.clock.t)
    assert rig.frames() == [] and rig.dev.nmt_state == "OPERATIONAL"    # no heartbeat seen yet: not monitored
    rig.send(0x77F, [0x05])
    rig.clock.t += 0.04
    rig.dev.tick(rig.clock.t)
    rig.send(0x77F, [0x05])
    rig.clock.t += 0.049
    rig.dev.tick(rig.clock.t)
    assert rig.frames() == [] and rig.dev.nmt_state == "OPERATIONAL"
    rig.clock.t += 0.002
    rig.dev.tick(rig.clock.t)
    assert rig.frames() == [(0x085, bytes([0x30, 0x81, 0x11, 0x7F, 0, 0, 0, 0]))]   # EMCY 0x8130
    assert lost == [0x7F] and rig.dev.nmt_state == "PRE-OPERATIONAL"              # 0x1029:01 = 0
    rig.dev.tick(rig.clock.t + 1)
    assert rig.frames() == []                                                      # reported once


def test_router_stamps_frames_with_the_plant_time(rig):
    stamped = Device(EDS, 9, lambda cob, data: rig.router.send(cob, data, timestamp=12.5))
    stamped.power_on()
    m = rig.tester.recv(0.1)
    assert (m.arbitration_id, bytes(m.data), m.timestamp) == (0x709, b"\x00", 12.5)
