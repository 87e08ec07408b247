"""PDOs of our device on a virtual bus: the default CSP cycle, remapping by SDO (canopen.RemoteNode's
procedure and our client's refusals), synchronous and event-driven transmission with a fake clock."""
import struct

import can
import canopen
import pytest

from drives.device import Device
from drives.router import RouterThread
from gateway.bus import open_bus
from gateway.sdo_client import BusFrameIO, SdoAbortedError, SdoClient

from device_rig import EDS, DeviceRig

NODE = 3


class Rig(DeviceRig):
    def __init__(self):
        self.syncs = []
        super().__init__(NODE, "pdo", t0=50.0,
                         on_sync=lambda c, ts: self.syncs.append((c, dict(self.dev.values))))
        self.rpdos = []
        self.dev.on_rpdo = self.rpdos.append
        self.dev.power_on()

    def start(self):
        return self.send(0x000, [0x01, NODE])

    def sync(self, counter=None):
        self.send(0x080, [] if counter is None else [counter])
        self.dev.send_sync_tpdos(counter)
        return self.frames()

    def tick(self, dt):
        self.clock.t += dt
        self.dev.tick(self.clock.t)
        return self.frames()

    def client(self):
        return SdoClient(BusFrameIO(open_bus(f"virtual:{self.chan}")), NODE, timeout=1.0, od=self.dev.od)


@pytest.fixture
def rig():
    r = Rig()
    r.frames()
    yield r
    r.close()


def test_default_csp_cycle(rig):
    v = rig.dev.values
    assert rig.sync() == []                          # PRE-OPERATIONAL: no PDO
    assert rig.send(0x203, struct.pack("<Hi", 0x0F, 1000)) == [] and v[(0x607A, 0)] == 0
    rig.start()
    assert rig.send(0x203, struct.pack("<Hi", 0x0F, -123456)) == []
    assert (v[(0x6040, 0)], v[(0x607A, 0)]) == (0x0F, -123456) and rig.rpdos == [1]
    v[(0x6041, 0)] = 0x1237
    v[(0x6064, 0)] = -123400
    assert rig.sync() == [(0x183, struct.pack("<Hi", 0x1237, -123400))]    # one TPDO: TPDO2-4 are off
    assert len(rig.syncs) == 2                       # the plant hears every SYNC, in any state
    for cob in (0x303, 0x403, 0x503):                 # RPDO2-4 disabled: not routed
        assert not rig.router.dispatch(can.Message(arbitration_id=cob, data=bytes(6), is_extended_id=False))


def test_synchronous_rpdo_is_applied_at_the_next_sync(rig):
    c = rig.client()
    with RouterThread(rig.router):
        c.write(0x1400, 2, 1)                          # RPDO1 transmission type 1
    rig.start()
    rig.send(0x203, struct.pack("<Hi", 0x0F, 777))
    assert rig.dev.values[(0x607A, 0)] == 0 and rig.rpdos == []
    rig.sync()
    assert rig.rpdos == [1] and rig.syncs[-1][1][(0x607A, 0)] == 777      # applied before on_sync ran
    c.io.bus.shutdown()


def test_rpdo_length_errors(rig):
    rig.start()
    frames = rig.send(0x203, b"\x0f\x00\x01")          # 3 bytes, the mapping has 6
    assert frames == [(0x083, bytes([0x10, 0x82, 0x11, 1, 0, 0, 0, 0]))]   # EMCY 0x8210, generic|communication
    assert rig.dev.values[(0x6040, 0)] == 0 and rig.rpdos == []
    assert rig.send(0x203, b"\x0f\x00\x01") == []       # reported once until a right frame comes
    assert rig.send(0x203, struct.pack("<Hi", 6, 5)) == [] and rig.dev.values[(0x6040, 0)] == 6
    frames = rig.send(0x203, struct.pack("<Hi", 7, 5) + b"\x00\x00")      # 8 bytes: used, reported
    assert frames == [(0x083, bytes([0x20, 0x82, 0x11, 1, 0, 0, 0, 0]))]   # EMCY 0x8220
    assert rig.dev.values[(0x6040, 0)] == 7
    assert [rig.dev.values[(0x1003, s)] for s in range(3)] == [2, 0x8220, 0x8210]


def test_remap_with_remote_node_then_frames_on_sync(rig):
    net = canopen.Network(open_bus(f"virtual:{rig.chan}"))
    net.NOTIFIER_CYCLE = 0.02
    net.connect()
    node = net.add_node(NODE, str(EDS))
    try:
        with RouterThread(rig.router):
            node.tpdo.read()
            node.rpdo.read()
            t2 = node.tpdo[2]
            t2.clear()
            t2.add_variable(0x606C)            # velocity actual value
            t2.add_variable(0x60F4)            # following error actual value
            t2.trans_type = 2
            t2.enabled = True
            t2.save()
            r1 = node.rpdo[1]
            r1.clear()
            r1.add_variable(0x6040)
            r1.add_variable(0x60FF)            # target velocity
            r1.add_variable(0x6060)            # modes of operation
            r1.cob_id = 0x210 + NODE
            r1.enabled = True
            r1.save()
    finally:
        net.disconnect()
    v = rig.dev.values
    assert v[(0x1A01, 0)] == 2 and v[(0x1A01, 1)] == 0x606C0020 and v[(0x1A01, 2)] == 0x60F40020
    assert not v[(0x1801, 1)] & 0x80000000
    rig.frames()
    rig.start()
    v[(0x606C, 0)] = -2500
    v[(0x60F4, 0)] = 17
    first = rig.sync()
    second = rig.sync()
    assert (0x283, struct.pack("<ii", -2500, 17)) not in first
    assert (0x283, struct.pack("<ii", -2500, 17)) in second      # every 2nd SYNC
    assert rig.send(0x203, struct.pack("<Hi", 0x0F, 1)) == [] and v[(0x607A, 0)] == 0   # old COB-ID gone
    rig.send(0x213, struct.pack("<Hib", 0x0F, 40000, 9))
    assert (v[(0x60FF, 0)], v[(0x6060, 0)]) == (40000, 9)


def test_remapping_refusals(rig):
    c = rig.client()
    codes = []

    def attempt(index, sub, value):
        try:
            c.write(index, sub, value)
            codes.append(None)
        except SdoAbortedError as exc:
            codes.append(exc.code)

    with RouterThread(rig.router):
        attempt(0x1A00, 0, 0)                      # mapping of a valid PDO
        attempt(0x1800, 1, 0x40000190)             # other COB-ID while valid
        attempt(0x1800, 2, 252)                    # RTR-only: no RTR here
        attempt(0x1800, 3, 10)                     # inhibit time while valid
        attempt(0x1800, 1, 0xC0000183)             # disable: allowed
        attempt(0x1A00, 1, 0x60410010)             # entry while sub 0 != 0
        attempt(0x1A00, 0, 0)                      # allowed now
        attempt(0x1A00, 1, 0x10000020)             # device type: not mappable
        attempt(0x1A00, 1, 0x60640010)             # wrong length for INTEGER32
        attempt(0x1A00, 1, 0x12340010)             # no such object
        attempt(0x1A00, 1, 0x60640020)
        attempt(0x1A00, 2, 0x60640020)
        attempt(0x1A00, 3, 0x60F40020)
        attempt(0x1A00, 0, 3)                      # 96 bits
        attempt(0x1A00, 0, 2)
        attempt(0x1800, 1, 0x40000183)             # enable again
        attempt(0x1600, 0, 0)                      # RPDO1 is valid
        attempt(0x1400, 1, 0x80000203)
        attempt(0x1600, 0, 0)
        attempt(0x1600, 1, 0x60410010)             # statusword is read-only: not in an RPDO
        attempt(0x1400, 1, 0x00000703)             # restricted COB-ID (heartbeat range)
    assert codes == [0x08000022, 0x06090030, 0x06090030, 0x06090030, None, 0x08000022, None,
                     0x06040041, 0x06040041, 0x06040041, None, None, None, 0x06040042, None, None,
                     0x08000022, None, None, 0x06040041, 0x06090030]
    rig.frames()
    rig.start()
    rig.dev.values[(0x6064, 0)] = 99
    assert rig.sync() == [(0x183, struct.pack("<ii", 99, 99))]
    c.io.bus.shutdown()


def _configure(rig, writes):
    c = rig.client()
    with RouterThread(rig.router):
        for index, sub, value in writes:
            c.write(index, sub, value)
    c.io.bus.shutdown()
    rig.frames()


def test_event_driven_tpdo_inhibit_and_event_timer(rig):
    # TPDO3 (defaults: type 255, inhibit 10 ms, event timer 100 ms): mode display, error code, inputs
    _configure(rig, [(0x1802, 1, 0x40000383)])
    v = rig.dev.values
    frame = lambda: (0x383, struct.pack("<bHI", v[(0x6061, 0)], v[(0x603F, 0)], v[(0x60FD, 0)]))
    assert rig.start() == [frame()]                        # sent once on entering OPERATIONAL
    v[(0x60FD, 0)] = 0b100
    rig.dev.tpdo_event(3)
    assert rig.frames() == []                              # inhibit time (10 ms) not over
    assert rig.tick(0.009) == []
    assert rig.tick(0.0015) == [frame()]                   # sent when the inhibit time has passed
    assert rig.tick(0.05) == []
    v[(0x6061, 0)] = 8                                     # change of state seen without tpdo_event
    assert rig.tick(0.001) == [frame()]
    assert rig.tick(0.0995) == []
    assert rig.tick(0.001) == [frame()]                    # event timer: 100 ms without a change
    rig.send(0x000, [0x80, NODE])
    v[(0x6061, 0)] = 9
    assert rig.tick(0.2) == []                             # not in PRE-OPERATIONAL


def test_acyclic_synchronous_tpdo(rig):
    _configure(rig, [(0x1801, 2, 0), (0x1801, 1, 0x40000283)])
    v = rig.dev.values
    rig.start()
    first = rig.sync()
    assert (0x283, struct.pack("<ih", 0, 0)) in first      # first SYNC: data never sent yet
    assert all(c != 0x283 for c, _ in rig.sync())          # unchanged: nothing
    rig.dev.tpdo_event(2)
    assert (0x283, struct.pack("<ih", 0, 0)) in rig.sync() # flagged by the application
    v[(0x6077, 0)] = -40
    assert (0x283, struct.pack("<ih", 0, -40)) in rig.sync()


def test_sync_start_value(rig):
    _configure(rig, [(0x1800, 1, 0xC0000183), (0x1800, 2, 2), (0x1800, 6, 5), (0x1800, 1, 0x40000183)])
    rig.start()
    sent = [bool(rig.sync(counter)) for counter in (3, 4, 5, 6, 7, 8)]
    assert sent == [False, False, False, True, False, True]   # counting starts at the SYNC with counter 5


def test_router_feeds_one_rpdo_to_several_consumers(rig):
    other = Device(EDS, NODE + 1, rig.router.send, clock=rig.clock)
    rig.router.add(other)
    other.power_on()
    seen = []
    other.on_rpdo = seen.append
    rig.frames()
    # both nodes consume COB-ID 0x203 (node 4 set up by its application, then reloaded)
    other.values[(0x1400, 1)] = 0x203
    other.reload_pdos()
    rig.start()
    rig.send(0x000, [0x01, NODE + 1])
    rig.send(0x203, struct.pack("<Hi", 0x0F, 4242))
    assert rig.dev.values[(0x607A, 0)] == 4242 and other.values[(0x607A, 0)] == 4242 and seen == [1]
