"""``hil sdo`` read / write / dump / store / restore against the simulated device on a virtual bus, run
in-process through the argparse parser, checking stdout, stderr and the exit code."""
import argparse
import re
import struct

import canopen
import pytest

import drives
from drives.device import Device
from drives.router import RouterThread
from gateway import sdo_command
from gateway.bus import open_bus
from gateway.protocol.abort import SdoAbort

from device_rig import ServedNodes

NODE = 5
SERIAL = 0x1234ABCD


@pytest.fixture
def plant(tmp_path):
    p = ServedNodes(tmp_path, "sdocmd")
    p.add(NODE, SERIAL)
    with RouterThread(p.router):
        yield p
    p.close()


@pytest.fixture
def hil(plant, capsys):
    parser = argparse.ArgumentParser(prog="hil")
    sdo_command.add_parser(parser.add_subparsers(dest="command"))

    def call(*argv, bus=None, node=NODE, timeout="1"):
        args = parser.parse_args(["sdo", "--bus", bus or f"virtual:{plant.chan}", "--timeout", timeout,
                                  str(node), *argv])
        code = sdo_command.run(args)
        out, err = capsys.readouterr()
        return code, out, err
    return call


class Sniffer:
    """A third bus instance on the channel: sees every SDO request the command sends."""

    def __init__(self, plant):
        self.bus = open_bus(f"virtual:{plant.chan}")

    def requests(self, node=NODE):
        out = []
        while (m := self.bus.recv(0)) is not None:
            if m.arbitration_id == 0x600 + node:
                out.append(bytes(m.data))
        return out

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.bus.shutdown()


def one_line(err):
    assert err.endswith("\n") and err.count("\n") == 1, err
    assert "Traceback" not in err
    return err


def test_read_by_index_and_by_name_typed_by_the_eds(plant, hil):
    v = plant.devices[NODE].values
    v[(0x6064, 0)] = -123456
    v[(0x6041, 0)] = 0x1237
    code, out, err = hil("read", "0x6064", "Identity object.Serial number", "6041:00", "Position loop gain",
                         "Manufacturer device name", "0x1800:1")
    assert code == 0 and err == ""
    lines = out.splitlines()
    assert len(lines) == 6
    assert lines[0].startswith("0x6064:00  Position actual value") and lines[0].endswith("  -123456 inc")
    assert lines[1].startswith("0x1018:04  Identity object.Serial number") and lines[1].endswith(f"  {SERIAL}")
    assert lines[2].endswith(f"  {0x1237} (0x1237)")                               # statusword: hex helps
    assert lines[3].endswith("  80.0 1/s")                                          # EDS default, REAL32
    assert lines[4].endswith('  "HIL servo drive SD-402"')
    assert lines[5].endswith(f"  {0x40000180 + NODE} (0x{0x40000180 + NODE:08X})")  # TPDO1 COB-ID


def test_read_one_object_by_sub_without_leading_zero(plant, hil):
    code, out, _ = hil("read", "0x1018:4")
    assert code == 0 and out == f"0x1018:04 Identity object.Serial number = {SERIAL}\n"


def test_unknown_name_suggests_the_nearest(hil):
    code, out, err = hil("read", "Position actul value")
    assert code == 2 and out == ""
    one_line(err)
    assert "'Position actul value'" in err and "did you mean 'Position actual value'" in err
    code, _, err = hil("read", "Serial number")            # a member, named without its record
    assert code == 2 and "'Identity object.Serial number'" in one_line(err)


def test_write_typed_values_and_read_back(plant, hil):
    v = plant.devices[NODE].values
    code, out, err = hil("write", "Following error window", "0x2000")
    assert (code, err) == (0, "") and v[(0x6065, 0)] == 0x2000 and out.endswith("= 8192 inc\n")
    assert hil("write", "0x2000", "95.25")[0] == 0 and v[(0x2000, 0)] == 95.25
    assert hil("write", "0x60C2:2", "-4")[0] == 0 and v[(0x60C2, 2)] == -4
    assert hil("write", "0x60C2:2", "0xFB")[0] == 0 and v[(0x60C2, 2)] == -5      # hex: two's complement
    code, out, _ = hil("write", "Axis name", "J1 base")
    assert code == 0 and v[(0x2030, 0)] == "J1 base" and out == '0x2030:00 Axis name = "J1 base"\n'


@pytest.mark.parametrize("obj,value,match", [
    ("Position loop gain", "2500", "above the EDS limit 2000.0"),
    ("Position loop gain", "-1", "below the EDS limit 0.0"),
    ("0x6065", "1.5", "is a float; UNSIGNED32 takes an integer"),
    ("0x6065", "-1", "does not fit UNSIGNED32 \\(0..4294967295\\)"),
    ("0x605A", "9", "above the EDS limit 8"),
    ("0x6098", "0x100", "does not fit INTEGER8"),
    ("Axis name", "Achse Zwölf", "printable ASCII"),
    ("0x2000", "nan", "NaN"),
    ("0x2000", "1e39", "does not fit REAL32"),
])
def test_write_refused_before_sending(plant, hil, obj, value, match):
    before = dict(plant.devices[NODE].values)
    with Sniffer(plant) as sniff:
        code, out, err = hil("write", obj, value)
        assert sniff.requests() == []
    assert code == 2 and out == ""
    assert re.search(match, one_line(err)), err
    assert plant.devices[NODE].values == before


def test_read_only_object_is_refused_by_the_device(plant, hil):
    code, out, err = hil("write", "Identity object.Serial number", "7")
    assert code == 1 and out == ""
    assert "0x06010002 attempt to write a read only object" in one_line(err)
    assert plant.devices[NODE].values[(0x1018, 4)] == SERIAL


def test_node_that_does_not_answer(hil):
    code, out, err = hil("read", "0x1000", node=9, timeout="0.05")
    assert code == 1 and out == ""
    assert one_line(err).startswith("hil sdo: node 9 0x1000:00 Device type: no SDO answer within 0.05 s")


def test_bad_bus_spec(hil):
    code, _, err = hil("read", "0x1000", bus="virtual")
    assert code == 2 and "expected INTERFACE:CHANNEL" in one_line(err)
    code, _, err = hil("read", "0x1000", bus="nosuchcan:x")
    assert code == 2 and "unknown interface 'nosuchcan'" in one_line(err)


def test_dump_lists_every_object_and_refusals(plant, hil):
    def refuse():
        raise SdoAbort(0x06060000)
    plant.devices[NODE].on_read[(0x2010, 3)] = refuse
    code, out, err = hil("dump", "--all")
    assert code == 0 and err == ""
    cod = canopen.import_od(str(drives.SERVO_EDS))         # an independent list of the readable objects
    readable = set()
    for obj in cod.values():
        for var in (obj.values() if hasattr(obj, "subindices") else [obj]):
            if var.access_type != "wo":
                readable.add(f"0x{var.index:04X}:{var.subindex:02X}")
    listed = {line.split()[0] for line in out.splitlines()[:-1]}
    assert listed == readable
    refused = [line for line in out.splitlines() if "refused" in line and line.startswith("0x")]
    assert len(refused) == 1 and refused[0].startswith("0x2010:03") and "0x06060000" in refused[0]
    assert out.splitlines()[-1] == f"node {NODE}: {len(readable)} objects (servo.eds), 1 refused"

    code, out, _ = hil("dump")
    listed = {line.split()[0] for line in out.splitlines()[:-1]}
    assert code == 0 and {k[:6] for k in listed} == {k[:6] for k in readable}   # every object still there
    assert "0x1018:00" not in listed and "0x1A00:03" not in listed              # counts, unused map entries
    assert {"0x1A00:00", "0x1A00:01", "0x1A00:02", "0x1003:00"} <= listed


def test_store_then_restart_and_restore(plant, hil, tmp_path):
    assert hil("write", "0x6065", "777")[0] == 0
    code, out, err = hil("store")
    assert (code, err) == (0, "") and out == f'node {NODE}: parameters stored (0x1010:01 = "save")\n'
    again = Device(drives.SERVO_EDS, NODE, lambda cob, data: None, storage=tmp_path / f"node{NODE}.json")
    again.power_on()
    assert again.values[(0x6065, 0)] == 777
    code, out, _ = hil("restore")
    assert code == 0 and '(0x1011:01 = "load")' in out
    fresh = Device(drives.SERVO_EDS, NODE, lambda cob, data: None, storage=tmp_path / f"node{NODE}.json")
    fresh.power_on()
    assert fresh.values[(0x6065, 0)] == fresh.od.entry(0x6065).default


def test_store_on_a_node_without_storage_is_refused(plant, hil):
    plant.router.devices.remove(plant.devices[NODE])
    bare = Device(drives.SERVO_EDS, 7, plant.router.send)
    plant.router.add(bare)
    bare.power_on()
    code, _, err = hil("store", node=7)
    assert code == 1 and "0x08000020" in one_line(err)


def test_block_transfers(plant, hil):
    name = "a name longer than one segment and one block frame"
    with Sniffer(plant) as sniff:
        code, out, _ = hil("--block", "write", "Axis name", name)
        requests = sniff.requests()
    assert code == 0 and plant.devices[NODE].values[(0x2030, 0)] == name and f'"{name}"' in out
    assert requests[0][0] >> 5 == 6 and requests[0][0] & 1 == 0     # block download initiate (ccs 6, cs 0)
    assert requests[-1][0] >> 5 == 5                                 # the read-back: block upload (ccs 5)
    with Sniffer(plant) as sniff:
        code, out, _ = hil("--block", "read", "0x1008")
        assert sniff.requests()[0][0] >> 5 == 5
    assert code == 0 and out.endswith('"HIL servo drive SD-402"\n')
    assert struct.pack("<I", sdo_command.SAVE) == b"save" and struct.pack("<I", sdo_command.LOAD) == b"load"
