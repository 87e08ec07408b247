"""CiA 306 DCF files without a bus: write_dcf → canopen.import_od (an independent reader) and read_dcf agree
with the values written; $NODEID, REAL32 and signed values as canopen reads them; malformed files give
file:line; the load plan's order and what it leaves out."""
import logging
import struct
import warnings

import canopen
import pytest

import drives
from drives.od import REAL32, OdModel
from gateway.dcf import DcfError, PdoGroup, load_plan, read_dcf, write_dcf

NODE = 5


@pytest.fixture(scope="module")
def od():
    return OdModel.from_eds(drives.SERVO_EDS)


def f32(x):
    return struct.unpack("<f", struct.pack("<f", x))[0]


def configured(od):
    """EDS defaults for NODE with a few values a commissioning engineer changed."""
    values = {e.key: f32(e.default) if e.data_type == REAL32 else e.default_for(NODE)   # as read over SDO
              for e in od if e.storable}
    values.update({(0x2000, 0): f32(0.1), (0x2002, 0): f32(123.456), (0x60C2, 2): -4, (0x607D, 1): -2**31,
                   (0x2030, 0): "J1 base", (0x1401, 1): 0x305,            # RPDO2 switched on: still node-relative
                   (0x1402, 1): 0x222,                                   # a COB-ID of the engineer's own
                   (0x1016, 1): (3 << 16) | 250, (0x6065, 0): 0xFFFFFFFF})
    return values


def canopen_value(cod, key):
    index, sub = key
    obj = cod[index]
    return obj.value if isinstance(obj, canopen.objectdictionary.ODVariable) else obj[sub].value


def test_canopen_reads_what_write_dcf_wrote_without_warnings(od, tmp_path, caplog):
    values = configured(od)
    path = tmp_path / "axis.dcf"
    write_dcf(path, od, values, NODE, 500_000, "axis 1")
    caplog.set_level(logging.DEBUG, logger="canopen")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        cod = canopen.import_od(str(path))
    assert [r for r in caplog.records if r.levelno >= logging.WARNING] == []
    assert (cod.node_id, cod.bitrate) == (NODE, 500_000)
    for key, value in values.items():
        got = canopen_value(cod, key)
        if od.entry(*key).data_type == REAL32:       # canopen keeps the decimal; as REAL32 it is the same
            got = f32(got)
        assert got == value, key
    # objects without a value stay without one
    assert canopen_value(cod, (0x6041, 0)) is None and canopen_value(cod, (0x1018, 4)) is None


def test_file_text_is_portable_and_exact(od, tmp_path):
    path = tmp_path / "axis.dcf"
    write_dcf(path, od, configured(od), NODE, None, None)
    text = path.read_text()
    section = {}
    cur = None
    for line in text.splitlines():
        if line.startswith("["):
            cur = line[1:-1]
        elif "=" in line and cur:
            k, v = line.split("=", 1)
            section.setdefault(cur, {})[k] = v
    assert section["1400sub1"]["ParameterValue"] == "$NODEID+0x200"
    assert section["1401sub1"]["ParameterValue"] == "$NODEID+0x300"
    assert section["1402sub1"]["ParameterValue"] == "0x00000222"
    assert section["2000"]["ParameterValue"] == "0.1"           # the shortest text of float32(0.1)
    assert section["60C2sub2"]["ParameterValue"] == "-4"        # signed: decimal, as canopen reads it
    assert section["DeviceComissioning"] == {"NodeID": "5", "NodeName": "node 5"}   # no bit rate given
    assert section["FileInfo"]["FileName"] == "axis.dcf" and section["FileInfo"]["LastEDS"] == "servo.eds"
    assert "ParameterValue" not in section["6041"]


def test_read_dcf_round_trip_and_another_node(od, tmp_path):
    values = configured(od)
    path = tmp_path / "axis.dcf"
    write_dcf(path, od, values, NODE, 1_000_000, "axis 1")
    for typed_by in (od, None):                   # by the EDS, or by the DCF's own DataType
        dcf = read_dcf(path, typed_by)
        assert (dcf.node_id, dcf.bitrate, dcf.node_name) == (NODE, 1_000_000, "axis 1")
        assert dcf.values == values
    other = read_dcf(path, od).values_for(9)
    assert other[(0x1400, 1)] == 0x209 and other[(0x1800, 1)] == 0x40000189 and other[(0x1014, 0)] == 0x89
    assert other[(0x1402, 1)] == 0x222 and other[(0x2000, 0)] == values[(0x2000, 0)]
    text = path.read_text().splitlines()
    line = next(i for i, s in enumerate(text, 1) if s == "[2000]")
    assert dcf.entries[(0x2000, 0)].line > line and text[dcf.entries[(0x2000, 0)].line - 1] == "ParameterValue=0.1"


def test_strings_an_ini_line_cannot_carry_are_refused(od, tmp_path):
    for bad in ("J1 ; wrist", " padded", "two\nlines"):
        with pytest.raises(DcfError, match="Axis name"):
            write_dcf(tmp_path / "x.dcf", od, {(0x2030, 0): bad}, NODE)
    assert not (tmp_path / "x.dcf").exists()


def _dcf_with(tmp_path, od, edit):
    """A written DCF, with ``edit(lines)`` applied; returns (path, lines)."""
    path = tmp_path / "axis.dcf"
    write_dcf(path, od, configured(od), NODE, 500_000, "axis 1")
    lines = path.read_text().splitlines()
    edit(lines)
    path.write_text("\n".join(lines) + "\n")
    return path, lines


def _value_line(lines, section):
    start = lines.index(f"[{section}]")
    return next(i for i in range(start, len(lines)) if lines[i].startswith("ParameterValue="))


@pytest.mark.parametrize("section,text,match", [
    ("6065", "12abc", "not an integer"),
    ("60C2sub2", "0xFC", "outside INTEGER8 -128..127 \\(write negative values in decimal\\)"),
    ("2000", "fast", "not a number"),
    ("6091sub1", "$NODEID+$NODEID", "not an integer"),
])
def test_bad_values_name_file_and_line(od, tmp_path, section, text, match):
    holder = {}

    def edit(lines):
        i = _value_line(lines, section)
        lines[i] = f"ParameterValue={text}"
        holder["line"] = i + 1
    path, _ = _dcf_with(tmp_path, od, edit)
    with pytest.raises(DcfError, match=match) as exc:
        read_dcf(path, od)
    assert str(exc.value).startswith(f"{path}:{holder['line']}: ") and "\n" not in str(exc.value)


def test_malformed_structure(od, tmp_path):
    def dup(lines):
        lines.append("[2000]")
    path, lines = _dcf_with(tmp_path, od, dup)
    with pytest.raises(DcfError, match=f"{path}:{len(lines)}: section \\[2000\\] again"):
        read_dcf(path)

    def record_value(lines):
        lines.insert(lines.index("[1018]") + 1, "ParameterValue=1")
    path, lines = _dcf_with(tmp_path, od, record_value)
    with pytest.raises(DcfError, match="record/array"):
        read_dcf(path, od)

    def no_equals(lines):
        lines.insert(lines.index("[2000]") + 1, "ParameterValue 3")
    path, lines = _dcf_with(tmp_path, od, no_equals)
    with pytest.raises(DcfError, match=f":{lines.index('ParameterValue 3') + 1}: expected KEY=VALUE"):
        read_dcf(path)

    def wrong_case(lines):
        i = _value_line(lines, "2001")
        lines[i] = lines[i].replace("ParameterValue", "parametervalue")
    path, lines = _dcf_with(tmp_path, od, wrong_case)
    with pytest.raises(DcfError, match="case-sensitive"):
        read_dcf(path)

    def bad_node(lines):
        lines[lines.index("NodeID=5")] = "NodeID=200"
    path, lines = _dcf_with(tmp_path, od, bad_node)
    with pytest.raises(DcfError, match=f":{lines.index('NodeID=200') + 1}: \\[DeviceComissioning\\] NodeID=200 "
                                       "is outside 1..127"):
        read_dcf(path)


def test_a_dcf_for_another_device_is_refused(od, tmp_path):
    def other_type(lines):
        i = lines.index("[2000]")
        j = next(k for k in range(i, len(lines)) if lines[k].startswith("DataType="))
        lines[j] = "DataType=0x0007"
    path, _ = _dcf_with(tmp_path, od, other_type)
    with pytest.raises(DcfError, match="is DataType 0x0007 here, REAL32 in servo.eds"):
        read_dcf(path, od)

    def foreign_object(lines):
        lines += ["[5FFF]", "ParameterName=Vendor thing", "ObjectType=0x7", "DataType=0x0007", "AccessType=rw",
                  "ParameterValue=1"]
    path, lines = _dcf_with(tmp_path, od, foreign_object)
    with pytest.raises(DcfError, match=f":{len(lines)}: 0x5FFF:00 is not an object of servo.eds"):
        read_dcf(path, od)
    assert read_dcf(path).values[(0x5FFF, 0)] == 1       # typed by its own DataType it is fine

    def other_product(lines):
        i = next(k for k, s in enumerate(lines) if s.startswith("ProductNumber="))
        lines[i] = "ProductNumber=0x1234"
    path, _ = _dcf_with(tmp_path, od, other_product)
    with pytest.raises(DcfError, match="another device"):
        read_dcf(path, od)


def test_missing_file(tmp_path):
    with pytest.raises(DcfError, match="cannot read the DCF"):
        read_dcf(tmp_path / "nope.dcf")


def test_load_plan_order_and_what_it_leaves_out(od, tmp_path):
    values = {e.key: e.default_for(NODE) for e in od if e.readable}
    path = tmp_path / "all.dcf"
    write_dcf(path, od, values, NODE)
    plan = load_plan(read_dcf(path, od), od)
    skipped = {v.key[0] for v, _ in plan.skipped}
    assert skipped == {0x1003, 0x1010, 0x1011, 0x6040, 0x607A, 0x60FF, 0x6071, 0x60B1, 0x60B2}
    plain = [s.key for s in plan.steps if not isinstance(s, PdoGroup)]
    groups = [(s.name, s.comm_index, s.map_index) for s in plan.steps if isinstance(s, PdoGroup)]
    assert all(isinstance(s, PdoGroup) for s in plan.steps[len(plain):])        # PDOs come last
    assert [g[0] for g in groups] == [f"RPDO{n}" for n in range(1, 5)] + [f"TPDO{n}" for n in range(1, 5)]
    assert groups[0][1:] == (0x1400, 0x1600) and groups[4][1:] == (0x1800, 0x1A00)
    idx = [k[0] for k in plain]
    first_app = next(i for i, x in enumerate(idx) if x >= 0x6000)
    assert all(x < 0x2000 for x in idx[:next(i for i, x in enumerate(idx) if x >= 0x2000)])
    assert idx == sorted(idx[:first_app]) + idx[first_app:]
    units = {0x6075, 0x6076, 0x608F, 0x6091}
    app = idx[first_app:]
    n_units = sum(1 for x in app if x in units)
    assert set(app[:n_units]) == units and app[n_units] == 0x6060       # units, then the mode, then the rest
    assert app[n_units + 1:] == sorted(app[n_units + 1:])
    assert plan.count + len(plan.skipped) == len(values)
