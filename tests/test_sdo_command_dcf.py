"""``hil sdo save`` / ``load``: a configured simulated node saved as a DCF that canopen.import_od loads
without warnings, loaded into a second fresh node (PDO remap, another node id, EMCY COB-ID) and kept over a
restart with --store; refusals with the device's abort code and file:line; malformed files."""
import argparse
import logging
import struct
import warnings

import canopen
import pytest

import drives
from drives.device import Device
from drives.router import RouterThread
from gateway import sdo_command

from device_rig import ServedNodes

A, B = 5, 6


def f32(x):
    return struct.unpack("<f", struct.pack("<f", x))[0]


def configure(dev):
    """What a commissioning engineer changed on node A (straight into its values, not through the tool):
    gains, limits, a name, TPDO2 remapped to position actual value with a 20 ms event timer, RPDO2 on a COB-ID
    of their own, another EMCY COB-ID."""
    v = dev.values
    v.update({(0x2000, 0): f32(95.3), (0x2001, 0): f32(0.35), (0x6065, 0): 5000, (0x60C2, 2): -4,
              (0x607D, 1): -1_000_000, (0x607D, 2): 1_000_000, (0x2030, 0): "J1 base", (0x1017, 0): 100,
              (0x1016, 1): (3 << 16) | 250, (0x1014, 0): 0xA5,
              (0x1801, 1): 0x40000280 + dev.node_id, (0x1801, 2): 255, (0x1801, 5): 20,
              (0x1A01, 0): 1, (0x1A01, 1): 0x60640020, (0x1A01, 2): 0,
              (0x1401, 1): 0x222, (0x1601, 0): 1, (0x1601, 1): 0x60FF0020, (0x1601, 2): 0})
    dev.reload_pdos()


@pytest.fixture
def plant(tmp_path):
    p = ServedNodes(tmp_path, "dcfcmd")
    configure(p.add(A, serial=1001))
    p.add(B, serial=1002)
    with RouterThread(p.router):
        yield p
    p.close()


@pytest.fixture
def hil(plant, capsys):
    parser = argparse.ArgumentParser(prog="hil")
    sdo_command.add_parser(parser.add_subparsers(dest="command"))

    def call(node, *argv, bus=None):
        args = parser.parse_args(["sdo", "--bus", bus or f"virtual:{plant.chan}", "--timeout", "1", str(node), *argv])
        code = sdo_command.run(args)
        out, err = capsys.readouterr()
        return code, out, err
    return call


def storable(od):
    return [e for e in od if e.storable]


def canopen_values(path, caplog):
    caplog.set_level(logging.DEBUG, logger="canopen")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        cod = canopen.import_od(str(path))
    assert [r.getMessage() for r in caplog.records if r.levelno >= logging.WARNING] == []
    out = {}
    for obj in cod.values():
        for var in (obj.values() if hasattr(obj, "subindices") else [obj]):
            if var.value is not None:
                out[(var.index, var.subindex)] = var.value
    return cod, out


def expected_on(dev_a, node):
    """A's storable values as node ``node`` must hold them: pre-defined COB-IDs follow the node id."""
    out = {}
    for e in storable(dev_a.od):
        value = dev_a.values[e.key]
        if e.relative and (value ^ e.default_for(dev_a.node_id)) & 0x3FFFFFFF == 0:
            value = value - dev_a.node_id + node
        out[e.key] = f32(value) if e.data_type == 8 else value
    return out


def test_save_gives_a_dcf_canopen_loads_with_the_device_values(plant, hil, tmp_path, caplog):
    path = tmp_path / "a.dcf"
    code, out, err = hil(A, "save", str(path), "--name", "J1")
    assert (code, err) == (0, "")
    dev = plant.devices[A]
    assert out == f"node {A}: {len(storable(dev.od))} values saved to {path} (servo.eds, no Baudrate (the bus " \
                  f"spec has no @BITRATE))\n"
    cod, values = canopen_values(path, caplog)
    assert cod.node_id == A
    assert set(values) == {e.key for e in storable(dev.od)}         # parameters only: no statusword, serial
    for key, value in values.items():
        want = dev.values[key]
        if dev.od.entries[key].data_type == 8:                       # REAL32: the same float32
            assert f32(value) == f32(want), key
        else:
            assert value == want, key


def test_save_all_and_bitrate(plant, hil, tmp_path, caplog):
    path = tmp_path / "all.dcf"
    plant.devices[A].values[(0x6064, 0)] = -4242
    code, out, _ = hil(A, "save", str(path), "--all", bus=f"virtual:{plant.chan}@500k")
    assert code == 0 and "500 kbit/s" in out
    cod, values = canopen_values(path, caplog)
    assert cod.bitrate == 500_000
    assert values[(0x6064, 0)] == -4242 and values[(0x1018, 4)] == 1001 and values[(0x6041, 0)] == 0
    readable = {e.key for e in plant.devices[A].od if e.readable}
    assert set(values) == readable


def test_load_into_a_second_fresh_node_reproduces_the_configuration(plant, hil, tmp_path):
    path = tmp_path / "a.dcf"
    assert hil(A, "save", str(path))[0] == 0
    code, out, err = hil(B, "load", str(path))
    assert (code, err) == (0, ""), err
    n = len(storable(plant.devices[A].od))
    assert out.splitlines()[-1] == f"node {B}: {path}: {n} written, 0 skipped, 0 refused"
    b = plant.devices[B]
    want = expected_on(plant.devices[A], B)
    got = {k: (f32(b.values[k]) if b.od.entries[k].data_type == 8 else b.values[k]) for k in want}
    assert got == want
    assert b.values[(0x1801, 1)] == 0x40000280 + B and b.values[(0x1014, 0)] == 0xA5   # own EMCY COB-ID kept
    t2 = b.tpdos[1]
    assert t2.valid and t2.cob_id == 0x280 + B and t2.event_timer == pytest.approx(0.020)
    assert t2.layout.keys == ((0x6064, 0),)                           # the remap took effect in the device
    r2 = b.rpdos[1]
    assert r2.valid and r2.cob_id == 0x222 and r2.layout.keys == ((0x60FF, 0),)
    assert b.values[(0x1018, 4)] == 1002                             # identity untouched


def test_load_with_store_survives_a_restart(plant, hil, tmp_path):
    path = tmp_path / "a.dcf"
    assert hil(A, "save", str(path))[0] == 0
    code, out, _ = hil(B, "load", str(path), "--store")
    assert code == 0 and out.rstrip().endswith('stored (0x1010:01 = "save")')
    restarted = Device(drives.SERVO_EDS, B, lambda cob, data: None, storage=tmp_path / f"node{B}.json")
    restarted.power_on()
    want = expected_on(plant.devices[A], B)
    got = {k: (f32(restarted.values[k]) if restarted.od.entries[k].data_type == 8 else restarted.values[k])
           for k in want}
    assert got == want and restarted.tpdos[1].layout.keys == ((0x6064, 0),)


def _edit_value(path, section, text):
    """Give [section] the ParameterValue ``text``; returns its 1-based line."""
    lines = path.read_text().splitlines()
    start = lines.index(f"[{section}]")
    end = next((i for i in range(start + 1, len(lines)) if lines[i].startswith("[")), len(lines))
    for i in range(start, end):
        if lines[i].startswith("ParameterValue="):
            lines[i] = f"ParameterValue={text}"
            break
    else:
        i = start + 1
        lines.insert(i, f"ParameterValue={text}")
    path.write_text("\n".join(lines) + "\n")
    return i + 1


def test_load_refuses_read_only_and_out_of_range_with_the_device_codes(plant, hil, tmp_path):
    path = tmp_path / "a.dcf"
    assert hil(A, "save", str(path))[0] == 0
    ro_line = _edit_value(path, "1018sub4", "4242")              # serial number: read-only
    range_line = _edit_value(path, "2000", "5000.0")             # position loop gain, EDS limit 2000
    b = plant.devices[B]
    before = dict(b.values)
    code, out, err = hil(B, "load", str(path))                   # stops at the first refusal
    assert code == 1
    assert err == f"hil sdo: {path}:{ro_line}: 0x1018:04 Identity object.Serial number = 4242: refused by node " \
                  f"{B}: 0x06010002 attempt to write a read only object\n"
    assert b.values[(0x1018, 4)] == 1002
    n = len(storable(b.od)) + 1
    summary = out.splitlines()[-1]
    # communication objects go first, by index: those before 0x1018 were written, nothing after
    first = sum(1 for e in storable(b.od) if e.index < 0x1018)
    assert summary == f"node {B}: {path}: {first} written, {n - first - 1} skipped, 1 refused (stopped at the " \
                      f"first refusal; --keep-going writes the rest)"
    assert b.values[(0x1017, 0)] == 100 and b.values[(0x1014, 0)] == 0xA5
    assert b.values[(0x2000, 0)] == before[(0x2000, 0)] and b.values[(0x6065, 0)] == before[(0x6065, 0)]

    code, out, err = hil(B, "load", str(path), "--keep-going", "--store")
    assert code == 1
    lines = err.splitlines()
    assert len(lines) == 2 and f"{path}:{ro_line}: " in lines[0]
    assert lines[1] == f"hil sdo: {path}:{range_line}: 0x2000:00 Position loop gain = 5000.0: refused by node {B}: " \
                       f"0x06090031 value of parameter written too high"
    assert out.splitlines()[-1] == f"node {B}: {path}: {n - 2} written, 0 skipped, 2 refused; not stored " \
                                   f"(entries were refused)"
    assert b.values[(0x6065, 0)] == 5000 and b.values[(0x2000, 0)] == before[(0x2000, 0)]
    assert not (tmp_path / f"node{B}.json").exists()


def test_load_skips_commands_and_set_points(plant, hil, tmp_path):
    path = tmp_path / "all.dcf"
    assert hil(A, "save", str(path), "--all")[0] == 0
    line = _edit_value(path, "6040", "0x000F")                   # enable operation, in a parameter file
    b = plant.devices[B]
    code, out, err = hil(B, "load", str(path), "--keep-going")
    assert f"skipped {path}:{line}: 0x6040:00 Controlword = 0x000F: process data" in out
    assert b.values[(0x6040, 0)] == 0
    # B differs from A only in its serial number among the read-only values: that one is refused
    assert code == 1 and err.count("\n") == 1 and "0x1018:04" in err and "0x06010002" in err


def test_malformed_dcf_is_one_line_with_file_and_line(plant, hil, tmp_path):
    path = tmp_path / "a.dcf"
    assert hil(A, "save", str(path))[0] == 0
    line = _edit_value(path, "6065", "50OO")
    before = dict(plant.devices[B].values)
    code, out, err = hil(B, "load", str(path))
    assert code == 1 and out == ""
    assert err == f"hil sdo: {path}:{line}: 0x6065:00 Following error window: '50OO' is not an integer " \
                  f"(UNSIGNED32; decimal, 0x hex or $NODEID+offset)\n"
    assert plant.devices[B].values == before                    # nothing written from a broken file
    code, _, err = hil(B, "load", str(tmp_path / "missing.dcf"))
    assert code == 1 and err.count("\n") == 1 and "cannot read the DCF" in err
