"""Our SdoClient against canopen.LocalNode, an SDO server nobody here wrote."""
import struct
import uuid
from pathlib import Path

import can
import canopen
import pytest

import drives
from gateway.bus import open_bus
from gateway.sdo_client import BusFrameIO, SdoAbortedError, SdoTimeoutError, SdoClient
from drives.od import OdModel

EDS = Path(drives.__path__[0]) / "eds" / "servo.eds"
NODE = 9


@pytest.fixture
def local():
    chan = f"cli-{uuid.uuid4().hex}"
    net = canopen.Network(open_bus(f"virtual:{chan}"))
    net.NOTIFIER_CYCLE = 0.02   # its notifier thread stops within one cycle
    net.connect()
    node = canopen.LocalNode(NODE, str(EDS))
    net.add_node(node)
    bus = open_bus(f"virtual:{chan}")
    others = []
    client = SdoClient(BusFrameIO(bus, on_other=others.append), NODE, timeout=1.0, od=OdModel.from_eds(EDS))
    yield client, node, chan, others
    bus.shutdown()
    net.disconnect()


def test_expedited_against_local_node(local):
    c, node, _, _ = local
    assert c.upload(0x1000, 0) == struct.pack("<I", 0x00020192)
    c.download(0x6065, 0, struct.pack("<I", 31337))
    assert node.data_store[0x6065][0] == struct.pack("<I", 31337)
    assert c.read("Following error window") == 31337
    c.write("Interpolation time period.Interpolation time index", value=-6)
    assert node.data_store[0x60C2][2] == struct.pack("<b", -6)


def test_segmented_against_local_node(local):
    c, node, _, _ = local
    assert c.upload(0x1008, 0) == b"HIL servo drive SD-402"
    text = b"wrist 3, hollow shaft 50:1"
    c.download(0x2030, 0, text)
    assert node.data_store[0x2030][0] == text
    assert c.upload(0x2030, 0) == text


def test_block_against_local_node(local):
    c, node, _, _ = local
    # LocalNode has no block upload: it answers with a plain upload, which CiA 301 allows the server
    assert c.upload(0x1008, 0, block=True) == b"HIL servo drive SD-402"
    # ... and refuses block download: the client reports the server's abort
    with pytest.raises(SdoAbortedError) as exc:
        c.download(0x2030, 0, b"never written", block=True)
    assert exc.value.code == 0x05040001
    assert "node 9 0x2030:00" in str(exc.value) and "command specifier" in str(exc.value)


def test_abort_from_local_node(local):
    c, node, _, _ = local
    with pytest.raises(SdoAbortedError) as exc:
        c.upload(0x1234, 0)
    assert exc.value.code == 0x06020000
    with pytest.raises(SdoAbortedError) as exc:
        c.download(0x6041, 0, b"\x00\x00")
    assert exc.value.code == 0x06010002


def test_timeout_names_node_and_object(local):
    c, node, chan, _ = local
    silent = SdoClient(c.io, 42, timeout=0.05)
    with pytest.raises(SdoTimeoutError, match=r"node 42 0x1018:01: no SDO response within 0.05 s"):
        silent.upload(0x1018, 1)


def test_other_frames_go_to_on_other(local):
    c, node, chan, others = local
    third = open_bus(f"virtual:{chan}")
    try:
        third.send(can.Message(arbitration_id=0x089, data=bytes(8), is_extended_id=False))   # an EMCY
        third.send(can.Message(arbitration_id=0x709, data=b"\x05", is_extended_id=False))   # a heartbeat
        assert c.upload(0x1018, 2) == struct.pack("<I", 0x402)
        assert [(m.arbitration_id, bytes(m.data)) for m in others] == [(0x089, bytes(8)), (0x709, b"\x05")]
    finally:
        third.shutdown()
