"""Store (0x1010) / restore (0x1011): parameters survive a new Device and a new process; restore returns
the defaults at the next reset."""
import json
import struct
import subprocess
import sys
import uuid
from pathlib import Path

import can
import pytest

import drives
from drives.device import Device
from drives.router import Router
from drives.storage import StorageError
from gateway.bus import open_bus

EDS = Path(drives.__path__[0]) / "eds" / "servo.eds"
NODE = 2
SAVE = struct.pack("<I", 0x65766173)
LOAD = struct.pack("<I", 0x64616F6C)


class Node:
    def __init__(self, storage, factory=None):
        chan = f"store-{uuid.uuid4().hex}"
        self.plant, self.tester = open_bus(f"virtual:{chan}"), open_bus(f"virtual:{chan}")
        self.router = Router(self.plant)
        self.dev = Device(EDS, NODE, self.router.send, storage=storage, factory=factory)
        self.router.add(self.dev)
        self.dev.power_on()

    def sdo(self, data):
        self.tester.send(can.Message(arbitration_id=0x600 + NODE, data=bytes(data), is_extended_id=False))
        self.router.poll(0)
        out = []
        while (m := self.tester.recv(0)) is not None:
            if m.arbitration_id == 0x580 + NODE:
                out.append(bytes(m.data))
        return out

    def write(self, index, sub, payload):
        n = len(payload)
        frame = bytes([0x23 | (4 - n) << 2, index & 0xFF, index >> 8, sub]) + payload.ljust(4, b"\x00")
        r = self.sdo(frame)
        assert len(r) == 1
        return r[0]

    def close(self):
        self.plant.shutdown()
        self.tester.shutdown()


def abort_of(resp):
    return struct.unpack_from("<I", resp, 4)[0] if resp[0] == 0x80 else None


def test_store_then_new_device_keeps_values(tmp_path):
    path = tmp_path / "node2.json"
    a = Node(path, factory={(0x1018, 4): 1002})
    a.write(0x6065, 0, struct.pack("<I", 12345))
    a.write(0x2000, 0, struct.pack("<f", 42.5))
    a.write(0x1017, 0, struct.pack("<H", 250))
    a.write(0x6060, 0, struct.pack("<b", 8))                     # rww process data: not a stored parameter
    assert a.write(0x1010, 1, SAVE)[0] == 0x60
    a.close()
    stored = json.loads(path.read_text())
    assert stored["groups"]["application"]["0x6065:00"] == 12345
    b = Node(path, factory={(0x1018, 4): 1002})
    v = b.dev.values
    assert (v[(0x6065, 0)], v[(0x2000, 0)], v[(0x1017, 0)]) == (12345, 42.5, 250)
    assert v[(0x6060, 0)] == 0 and v[(0x1018, 4)] == 1002
    b.close()


def test_values_survive_a_new_process(tmp_path):
    path = tmp_path / "node2.json"
    a = Node(path)
    a.write(0x6066, 0, struct.pack("<H", 77))
    a.write(0x1010, 3, SAVE)                                     # application parameters only
    a.close()
    code = ("from drives.device import Device; import sys; d = Device(sys.argv[1], 2, lambda c, x: None, "
            "storage=sys.argv[2]); d.power_on(); print(d.values[(0x6066, 0)])")
    out = subprocess.run([sys.executable, "-c", code, str(EDS), str(path)], capture_output=True, text=True,
                         timeout=60, check=True)
    assert out.stdout.strip() == "77"


def test_store_groups_and_signatures(tmp_path):
    path = tmp_path / "n.json"
    a = Node(path)
    a.write(0x6065, 0, struct.pack("<I", 1))
    a.write(0x2003, 0, struct.pack("<f", 900.0))
    assert abort_of(a.write(0x1010, 1, b"savE")) == 0x08000020
    assert abort_of(a.write(0x1011, 1, SAVE)) == 0x08000020
    assert not path.exists()
    a.write(0x1010, 4, SAVE)                                     # manufacturer group only
    assert set(json.loads(path.read_text())["groups"]) == {"manufacturer"}
    assert a.sdo([0x40, 0x10, 0x10, 1, 0, 0, 0, 0])[0][4] == 1  # reads 1: saves on command
    a.close()
    b = Node(path)
    assert b.dev.values[(0x2003, 0)] == 900.0 and b.dev.values[(0x6065, 0)] == 262144
    b.close()


def test_restore_defaults_at_next_reset(tmp_path):
    path = tmp_path / "n.json"
    a = Node(path)
    a.write(0x6065, 0, struct.pack("<I", 999))
    a.write(0x1010, 1, SAVE)
    assert a.write(0x1011, 1, LOAD)[0] == 0x60
    assert a.dev.values[(0x6065, 0)] == 999                      # not before the reset
    a.dev.handle(0x000, bytes([0x81, NODE]))
    assert a.dev.values[(0x6065, 0)] == 262144
    a.close()
    b = Node(path)
    assert b.dev.values[(0x6065, 0)] == 262144
    b.close()


def test_no_storage_refuses_store():
    a = Node(None)
    assert abort_of(a.write(0x1010, 1, SAVE)) == 0x08000020
    a.close()


def test_bad_parameter_file_is_one_line(tmp_path):
    path = tmp_path / "bad.json"
    path.write_text('{"format": "hil-gateway device parameters", "version": 1, "groups": '
                    '{"application": {"0x6072:00": 99999}}}')
    dev = Device(EDS, NODE, lambda cob, data: None, storage=path)
    with pytest.raises(StorageError, match=r"bad.json: application 0x6072:00: 99999 does not fit Max torque") as e:
        dev.power_on()
    assert "\n" not in str(e.value)
    path.write_text("{not json")
    with pytest.raises(StorageError, match="not JSON"):
        dev.power_on()
