"""SDO server of our device: every transfer kind with our SdoClient and with canopen.RemoteNode, and each
abort code provoked by a request (raw frames where no client makes the mistake)."""
import struct

import can
import canopen
import pytest

from drives.router import RouterThread
from gateway.bus import open_bus
from gateway.protocol import sdo as p
from gateway.protocol.abort import SdoAbort
from gateway.sdo_client import BusFrameIO, SdoAbortedError, SdoClient

from device_rig import EDS, DeviceRig

NODE = 7
NAME = b"HIL servo drive SD-402"


@pytest.fixture
def plant():
    r = DeviceRig(NODE, "sdo", t0=10.0)
    r.dev.power_on()
    yield r.chan, r.router, r.dev, r.clock
    r.close()


@pytest.fixture
def client(plant):
    chan, router, dev, _ = plant
    bus = open_bus(f"virtual:{chan}")
    od = dev.od
    with RouterThread(router):
        yield SdoClient(BusFrameIO(bus), NODE, timeout=1.0, od=od), dev
    bus.shutdown()


@pytest.fixture
def remote(plant):
    chan, router, dev, _ = plant
    net = canopen.Network(open_bus(f"virtual:{chan}"))
    net.NOTIFIER_CYCLE = 0.02   # its notifier thread stops within one cycle
    net.connect()
    node = net.add_node(NODE, str(EDS))
    with RouterThread(router):
        yield node, dev
    net.disconnect()


# ---- our client ----

def test_expedited_both_ways_with_our_client(client):
    c, dev = client
    assert c.upload(0x1000, 0) == struct.pack("<I", 0x00020192)
    c.download(0x6065, 0, struct.pack("<I", 5000))
    assert dev.values[(0x6065, 0)] == 5000
    c.write("Interpolation time period.Interpolation time index", value=-4)
    assert c.read(0x60C2, 2) == -4 and dev.values[(0x60C2, 2)] == -4
    c.write("Position loop gain", value=123.5)
    assert c.read("Position loop gain") == pytest.approx(123.5)


def test_segmented_both_ways_with_our_client(client):
    c, dev = client
    assert c.upload(0x1008, 0) == NAME
    dev.on_read[(0x1009, 0)] = lambda: "x" * 20
    assert c.upload(0x1009, 0) == b"x" * 20            # live value through the hook
    c.download(0x2030, 0, b"J2 shoulder, gear 121:1")
    assert dev.values[(0x2030, 0)] == "J2 shoulder, gear 121:1"
    c.write("Axis name", value="J1")                    # 2 bytes: expedited
    assert c.read("Axis name") == "J1"


def test_block_both_ways_with_our_client(client):
    c, dev = client
    assert c.upload(0x1008, 0, block=True) == NAME
    c.download(0x6065, 0, struct.pack("<I", 777), block=True)
    assert dev.values[(0x6065, 0)] == 777
    c.download(0x2001, 0, struct.pack("<f", 0.25), block=True)
    assert dev.values[(0x2001, 0)] == 0.25


def test_block_upload_protocol_switch(client):
    c, dev = client
    c.protocol_switch_threshold = 21
    assert c.upload(0x1008, 0, block=True) == NAME       # 22 bytes > threshold: block
    c.protocol_switch_threshold = 22
    assert c.upload(0x1008, 0, block=True) == NAME       # server switched to a segmented upload


def test_abort_codes_through_our_client(client):
    c, dev = client
    cases = [
        (lambda: c.upload(0x1234, 0), 0x06020000),
        (lambda: c.upload(0x6040, 3), 0x06090011),
        (lambda: c.download(0x6041, 0, b"\x00\x00"), 0x06010002),
        (lambda: c.download(0x6040, 0, b"\x00\x00\x00\x00"), 0x06070012),
        (lambda: c.download(0x6065, 0, b"\x00\x00"), 0x06070013),
        (lambda: c.download(0x6072, 0, struct.pack("<H", 5001)), 0x06090031),
        (lambda: c.download(0x6091, 1, struct.pack("<I", 0)), 0x06090032),
        (lambda: c.download(0x2000, 0, struct.pack("<f", float("nan"))), 0x06090030),
        (lambda: c.download(0x1010, 1, b"nope"), 0x08000020),
        (lambda: c.download(0x1003, 0, b"\x02"), 0x06090030),
        (lambda: c.download(0x1A00, 1, struct.pack("<I", 0x60410010)), 0x08000022),
    ]
    for call, code in cases:
        with pytest.raises(SdoAbortedError) as exc:
            call()
        assert exc.value.code == code, exc.value
    assert "0x06090031 value of parameter written too high" in str(
        pytest.raises(SdoAbortedError, c.download, 0x6072, 0, struct.pack("<H", 9000)).value)


def test_application_hook_refuses_with_device_state(client):
    c, dev = client

    def refuse(value):
        raise SdoAbort(0x08000022)
    dev.on_write[(0x6060, 0)] = refuse
    with pytest.raises(SdoAbortedError) as exc:
        c.write(0x6060, 0, 8)
    assert exc.value.code == 0x08000022 and dev.values[(0x6060, 0)] == 0
    seen = []
    dev.on_write[(0x6060, 0)] = seen.append
    c.write(0x6060, 0, 8)
    assert seen == [8] and dev.values[(0x6060, 0)] == 8


# ---- canopen.RemoteNode as an independent peer ----

def test_remote_node_expedited_and_segmented(remote):
    node, dev = remote
    assert node.sdo.upload(0x1018, 2) == struct.pack("<I", 0x402)
    assert node.sdo["Manufacturer device name"].raw == NAME.decode()
    node.sdo.download(0x6065, 0, struct.pack("<I", 4321))
    assert dev.values[(0x6065, 0)] == 4321
    node.sdo.download(0x6065, 0, struct.pack("<I", 4322), force_segment=True)     # segmented download
    assert dev.values[(0x6065, 0)] == 4322
    node.sdo["Software position limit"]["Min position limit"].raw = -1000
    assert dev.values[(0x607D, 1)] == -1000
    with pytest.raises(canopen.SdoAbortedError) as exc:
        node.sdo["Max torque"].raw = 6000
    assert exc.value.code == 0x06090031


def test_remote_node_block_transfers(remote):
    node, dev = remote
    with node.sdo[0x1008].open("rb", block_transfer=True) as fp:
        assert fp.read() == NAME
    with node.sdo[0x6067].open("wb", block_transfer=True, size=4) as fp:
        fp.write(struct.pack("<I", 99))
    assert dev.values[(0x6067, 0)] == 99


def test_remote_node_block_upload_without_crc(remote):
    node, dev = remote
    with node.sdo[0x1008].open("rb", block_transfer=True, request_crc_support=False) as fp:
        assert fp.read() == NAME


# ---- raw frames: mistakes no client makes ----

class Raw:
    def __init__(self, chan, router):
        self.bus = open_bus(f"virtual:{chan}")
        self.router = router

    def send(self, data, cob=0x600 + NODE):
        self.bus.send(can.Message(arbitration_id=cob, data=bytes(data), is_extended_id=False))
        self.router.poll(0)
        out = []
        while (m := self.bus.recv(0)) is not None:
            out.append(bytes(m.data))
        return out


@pytest.fixture
def raw(plant):
    chan, router, dev, clock = plant
    r = Raw(chan, router)
    yield r, dev, clock
    r.bus.shutdown()


def abort_code(frames):
    assert len(frames) == 1 and frames[0][0] == 0x80, frames
    return struct.unpack_from("<I", frames[0], 4)[0]


def test_toggle_error_segmented_upload(raw):
    r, dev, _ = raw
    first = r.send(p.initiate_upload_request(0x1008, 0))
    assert first[0][0] == 0x41
    assert r.send(p.segment_upload_request(0))[0][0] & 0x10 == 0
    assert abort_code(r.send(p.segment_upload_request(0))) == 0x05030000     # toggle not alternated


def test_toggle_error_segmented_download(raw):
    r, dev, _ = raw
    assert r.send(p.initiate_download_request(0x6065, 0, size=4))[0][0] == 0x60
    assert abort_code(r.send(p.segment_download_request(1, b"\x01\x02\x03\x04", True))) == 0x05030000
    assert dev.values[(0x6065, 0)] == 262144


def test_unknown_command_and_stray_segment(raw):
    r, _, _ = raw
    assert abort_code(r.send([0xE0, 0x00, 0x10, 0, 0, 0, 0, 0])) == 0x05040001          # ccs 7
    assert abort_code(r.send(p.segment_upload_request(0))) == 0x05040001                # no transfer open
    assert r.send([0x40, 0x00, 0x10, 0]) == []                                          # DLC 4: ignored


def test_segmented_download_length_mismatch(raw):
    r, dev, _ = raw
    r.send(p.initiate_download_request(0x6065, 0, size=4))
    assert abort_code(r.send(p.segment_download_request(0, b"\x01\x02\x03", True))) == 0x06070010
    assert abort_code(r.send(p.initiate_download_request(0x6065, 0, size=6))) == 0x06070012


def test_expedited_without_size_takes_the_object_size(raw):
    r, dev, _ = raw
    frame = bytes([0x22, 0x40, 0x60, 0x00, 0x0F, 0x00, 0xAA, 0xBB])     # e=1, s=0: 4 bytes, U16 object
    assert r.send(frame) == [bytes([0x60, 0x40, 0x60, 0, 0, 0, 0, 0])]
    assert dev.values[(0x6040, 0)] == 0x000F


def test_read_of_write_only(plant, raw):
    r, dev, _ = raw
    from dataclasses import replace
    od = dev.od
    e = od.entries[(0x6040, 0)]
    od.entries[(0x6040, 0)] = replace(e, access="wo")
    try:
        assert abort_code(r.send(p.initiate_upload_request(0x6040, 0))) == 0x06010001
    finally:
        od.entries[(0x6040, 0)] = e


def test_sdo_timeout(raw):
    r, dev, clock = raw
    r.send(p.initiate_upload_request(0x1008, 0))
    clock.t += 0.5
    dev.tick(clock.t)
    r.router.poll(0)
    assert r.bus.recv(0) is None
    clock.t += 0.6
    dev.tick(clock.t)
    m = r.bus.recv(0.1)
    assert m.data[0] == 0x80 and struct.unpack_from("<I", m.data, 4)[0] == 0x05040000
    assert struct.unpack_from("<HB", m.data, 1) == (0x1008, 0)
    assert not dev.sdo.busy


def test_block_download_bad_sequence_and_crc(raw):
    r, dev, _ = raw
    resp = r.send(p.block_download_initiate_request(0x6065, 0, 4))
    assert resp[0][0] == 0xA4 and 1 <= resp[0][4] <= 127
    assert abort_code(r.send(bytes([0x00]) + b"\x01\x02\x03\x04\x00\x00\x00")) == 0x05040003   # seqno 0

    r.send(p.block_download_initiate_request(0x6065, 0, 4))
    ack = r.send(p.block_segment(1, struct.pack("<I", 55), True))
    assert ack == [bytes([0xA2, 1, resp[0][4], 0, 0, 0, 0, 0])]
    bad_crc = p.crc16(struct.pack("<I", 55)) ^ 0xFFFF
    assert abort_code(r.send(p.block_download_end_request(3, bad_crc))) == 0x05040004
    assert dev.values[(0x6065, 0)] == 262144

    r.send(p.block_download_initiate_request(0x6065, 0, 4))
    r.send(p.block_segment(1, struct.pack("<I", 56), True))
    assert r.send(p.block_download_end_request(3, p.crc16(struct.pack("<I", 56)))) == [
        bytes([0xA1, 0, 0, 0, 0, 0, 0, 0])]
    assert dev.values[(0x6065, 0)] == 56


def test_block_download_out_of_order_segment_is_retransmitted(raw):
    r, dev, _ = raw
    text = b"base joint, 20 chars"
    dev.sdo.block_size = 3
    resp = r.send(p.block_download_initiate_request(0x2030, 0, len(text)))
    assert resp[0][4] == 3
    segs = [text[0:7], text[7:14], text[14:21]]
    assert r.send(p.block_segment(1, segs[0], False)) == []
    ack = r.send(p.block_segment(3, segs[2], True))            # segment 2 lost
    assert ack == [bytes([0xA2, 1, 3, 0, 0, 0, 0, 0])]         # only 1 acknowledged
    assert r.send(p.block_segment(1, segs[1], False)) == []    # resent as a new sub-block
    assert r.send(p.block_segment(2, segs[2], True)) == [bytes([0xA2, 2, 3, 0, 0, 0, 0, 0])]
    assert r.send(p.block_download_end_request(1, p.crc16(text))) == [bytes([0xA1, 0, 0, 0, 0, 0, 0, 0])]
    assert dev.values[(0x2030, 0)] == text.decode()
    assert abort_code(r.send(p.block_download_initiate_request(0x1008, 0, 14))) == 0x06010002   # const


def test_block_size_errors(raw):
    r, dev, _ = raw
    assert abort_code(r.send(p.block_upload_initiate_request(0x1008, 0, 0))) == 0x05040002
    assert abort_code(r.send(p.block_upload_initiate_request(0x1008, 0, 128))) == 0x05040002
    assert r.send(p.block_upload_initiate_request(0x1008, 0, 2))[0][0] == 0xC6
    segs = r.send(p.block_upload_start_request())
    assert [s[0] for s in segs] == [1, 2]
    assert abort_code(r.send(p.block_ack(p.CCS_BLOCK_UPLOAD, 2, 0))) == 0x05040002


def test_block_upload_retransmits_after_partial_ack(raw):
    r, dev, _ = raw
    r.send(p.block_upload_initiate_request(0x1008, 0, 2))
    first = r.send(p.block_upload_start_request())
    assert [s[1:] for s in first] == [NAME[0:7], NAME[7:14]]
    again = r.send(p.block_ack(p.CCS_BLOCK_UPLOAD, 1, 2))        # only the first arrived
    assert [s[0] for s in again] == [1, 2] and [s[1:] for s in again] == [NAME[7:14], NAME[14:21]]
    last = r.send(p.block_ack(p.CCS_BLOCK_UPLOAD, 2, 2))
    assert last[0][0] == 0x81 and last[0][1:2] == NAME[21:22]
    end = r.send(p.block_ack(p.CCS_BLOCK_UPLOAD, 1, 2))
    unused, crc = p.parse_block_end(end[0])
    assert unused == 6 and crc == p.crc16(NAME)
    assert r.send(p.block_upload_end_request()) == [] and not dev.sdo.busy
