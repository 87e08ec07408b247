"""CiA 306 device configuration files (DCF): an EDS whose objects carry ``ParameterValue=``, with
[DeviceComissioning] NodeID / Baudrate (kbit/s) / NodeName.

``read_dcf`` keeps the line of every value, so that a refusal on load can say file:line. ``write_dcf`` copies
the EDS text and adds the values, so the DCF describes exactly the objects of the EDS and
``canopen.import_od`` reads it as it reads the EDS. Values are written the way canopen reads them back:
signed integers in decimal (canopen takes no two's-complement hex in a ParameterValue), REAL32 with the
fewest digits that give the same float32, and a node's pre-defined COB-IDs as ``$NODEID+offset`` so the
file can configure another node.

``load_plan`` orders the values of a DCF for writing to a node (see its docstring); the SDO transfers are
gateway/sdo_command.py's.
"""
from __future__ import annotations

import math
import os
import re
import struct
import time
from dataclasses import dataclass, field
from pathlib import Path

from drives import pdo as pdos
from drives.od import (BOOLEAN, BYTES_TYPES, FLOAT_TYPES, INTEGER8, INTEGER16, INTEGER32, INTEGER64, REAL32,
                       STRING_TYPES, TYPE_NAMES, UNSIGNED8, UNSIGNED16, UNSIGNED32, UNSIGNED64, Entry, OdModel,
                       key_text)

INT_RANGES = {BOOLEAN: (0, 1), INTEGER8: (-2**7, 2**7 - 1), INTEGER16: (-2**15, 2**15 - 1),
              INTEGER32: (-2**31, 2**31 - 1), INTEGER64: (-2**63, 2**63 - 1), UNSIGNED8: (0, 2**8 - 1),
              UNSIGNED16: (0, 2**16 - 1), UNSIGNED32: (0, 2**32 - 1), UNSIGNED64: (0, 2**64 - 1)}
SIGNED_TYPES = (INTEGER8, INTEGER16, INTEGER32, INTEGER64)
REAL32_MAX = struct.unpack("<f", b"\xff\xff\x7f\x7f")[0]
COMMISSIONING = "DeviceComissioning"      # sic: CiA 306 spells it so

# An integer whose bits mean something (identifiers, bit fields, codes) reads better in hex.
_HEX_NAME = re.compile(r"cob-id|word\b|\bcode\b|register|^application object \d|device type|digital (in|out)puts"
                       r"|drive modes|vendor|product|revision|error field|consumer heartbeat time \d", re.I)
_NODEID = re.compile(r"^\$NODEID\+(?P<a>.+)$|^(?P<b>.+)\+\$NODEID$|^\$NODEID$", re.I)


class DcfError(ValueError):
    """A DCF that cannot be read or written; one line starting with file:line."""


# ---- values as text ----

def hex_view(e: Entry) -> bool:
    """Whether an integer entry is an identifier, bit field or code, better read in hex."""
    return (e.data_type in INT_RANGES and e.data_type not in SIGNED_TYPES and e.data_type != BOOLEAN
            and bool(_HEX_NAME.search(e.name)))


def real_text(value: float, data_type: int = REAL32) -> str:
    """The shortest decimal that reads back as the same REAL32 (or REAL64)."""
    if not math.isfinite(value) or data_type != REAL32:
        return repr(float(value))
    for digits in range(1, 10):
        text = f"{value:.{digits}g}"
        if struct.unpack("<f", struct.pack("<f", float(text)))[0] == value:
            return repr(float(text))
    return repr(float(value))


def value_text(e: Entry, value) -> str:
    """A value as a ParameterValue (raises DcfError for a string an INI line cannot carry)."""
    dt = e.data_type
    if dt in INT_RANGES:
        if hex_view(e):
            return f"0x{value:0{(e.size or 32) // 4}X}"
        return str(int(value))
    if dt in FLOAT_TYPES:
        return real_text(value, dt)
    if dt in STRING_TYPES:
        why = _unwritable(value)
        if why:
            raise DcfError(f"{key_text(e.index, e.sub)} {e.qualname}: {value!r} cannot be written in a DCF ({why})")
        return value
    return bytes(value).hex().upper()


def _unwritable(text: str) -> str | None:
    if text != text.strip():
        return "leading or trailing white space is lost in an INI file"
    if any(c in text for c in "\r\n"):
        return "a line break"
    if re.search(r"\s;", text) or text.startswith((";", "#")):
        return "';' after a space or a leading ';'/'#' starts a comment"
    return None


def parse_text(data_type: int, text: str, where: str):
    """A ParameterValue as canopen reads it, strictly: (value, relative). ``relative`` values are the
    offset to add to the node id. Raises DcfError naming ``where``."""
    dt = data_type
    if dt in STRING_TYPES:
        return text, False
    if dt in BYTES_TYPES:
        try:
            return bytes.fromhex(text), False
        except ValueError:
            raise DcfError(f"{where}: {text!r} is not hex bytes ({_type_name(dt)})") from None
    t = text.replace(" ", "")
    if dt in FLOAT_TYPES:
        try:
            value = float(t)
        except ValueError:
            raise DcfError(f"{where}: {text!r} is not a number ({_type_name(dt)})") from None
        if dt == REAL32:
            if math.isfinite(value) and abs(value) > REAL32_MAX:
                raise DcfError(f"{where}: {text!r} does not fit REAL32")
            value = struct.unpack("<f", struct.pack("<f", value))[0]    # the value the node will hold
        return value, False
    if dt not in INT_RANGES:
        raise DcfError(f"{where}: data type 0x{dt:04X} is not supported")
    relative = False
    m = _NODEID.match(t)
    if m:
        relative = True
        t = m["a"] or m["b"] or "0"
    try:
        value = int(t, 0)
    except ValueError:
        raise DcfError(f"{where}: {text!r} is not an integer ({_type_name(dt)}; decimal, 0x hex"
                       f"{' or $NODEID+offset' if dt in (UNSIGNED32, UNSIGNED16) else ''})") from None
    if not relative:
        lo, hi = INT_RANGES[dt]
        if not lo <= value <= hi:
            hint = " (write negative values in decimal)" if dt in SIGNED_TYPES and t.lower().startswith("0x") else ""
            raise DcfError(f"{where}: {text!r} is outside {_type_name(dt)} {lo}..{hi}{hint}")
    return value, relative


def _type_name(dt: int) -> str:
    return TYPE_NAMES.get(dt, f"0x{dt:04X}")


# ---- INI lines with their numbers ----

@dataclass
class _Section:
    name: str
    line: int                                    # 1-based line of the header
    keys: dict[str, tuple[str, int]] = field(default_factory=dict)   # key -> (value, line)
    last: int = 0                                 # 1-based line of the last key (the header if none)


def _read_text(path: Path, what: str) -> str:
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise DcfError(f"{path}: cannot read {what}: {exc.strerror}") from None
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        return raw.decode("latin-1")      # EDS files from Windows tools are often latin-1


def _scan(text: str, path: Path) -> tuple[list[str], list[_Section]]:
    """Lines and sections as configparser (canopen's reader, strict) sees them, each with its line number."""
    lines = text.splitlines()
    sections: list[_Section] = []
    seen: dict[str, int] = {}
    cur: _Section | None = None
    for n, line in enumerate(lines, 1):
        s = line.strip()
        if not s or s.startswith(("#", ";")):
            continue
        if line[0].isspace():
            raise DcfError(f"{path}:{n}: line starts with white space (an INI continuation line, not EDS)")
        if s.startswith("["):
            if not s.endswith("]") or len(s) < 3:
                raise DcfError(f"{path}:{n}: malformed section header {s!r}")
            name = s[1:-1]
            if name.lower() in seen:
                raise DcfError(f"{path}:{n}: section [{name}] again (first at line {seen[name.lower()]})")
            seen[name.lower()] = n
            cur = _Section(name, n, last=n)
            sections.append(cur)
            continue
        m = re.match(r"^(?P<key>.*?)\s*[=:]\s*(?P<value>.*)$", s)
        if not m or not m["key"]:
            raise DcfError(f"{path}:{n}: expected KEY=VALUE, got {s!r}")
        if cur is None:
            raise DcfError(f"{path}:{n}: {m['key']}= before any [section]")
        value = _strip_comment(m["value"])
        key = m["key"]
        if key in cur.keys:
            raise DcfError(f"{path}:{n}: {key}= again in [{cur.name}] (first at line {cur.keys[key][1]})")
        if key.lower() == "parametervalue" and key != "ParameterValue":
            raise DcfError(f"{path}:{n}: {key}= is ignored by CANopen tools: keys are case-sensitive, "
                           f"write ParameterValue=")
        cur.keys[key] = (value, n)
        cur.last = n
    return lines, sections


def _strip_comment(value: str) -> str:
    m = re.search(r"\s;", value)
    return (value[:m.start()] if m else value).strip()


_INDEX = re.compile(r"^([0-9A-Fa-f]{4})$")
_SUB = re.compile(r"^([0-9A-Fa-f]{4})[Ss]ub([0-9A-Fa-f]+)$")


def _object_key(name: str) -> tuple[int, int | None] | None:
    """(index, None) for an object's section, (index, sub) for a sub-index section, None for others."""
    m = _INDEX.match(name)
    if m:
        return int(m[1], 16), None
    m = _SUB.match(name)
    if m:
        return int(m[1], 16), int(m[2], 16)
    return None


# ---- reading ----

@dataclass(frozen=True)
class DcfValue:
    """One ParameterValue: typed by the EDS; a ``relative`` one holds the offset to the node id."""
    key: tuple[int, int]
    data_type: int
    value: object
    relative: bool
    line: int
    text: str

    def value_for(self, node_id: int | None):
        if not self.relative:
            return self.value
        if node_id is None:
            raise ValueError("a $NODEID value needs a node id")
        return self.value + node_id


@dataclass(frozen=True)
class Dcf:
    path: Path
    node_id: int | None          # [DeviceComissioning] NodeID
    bitrate: int | None          # bit/s ([DeviceComissioning] Baudrate is in kbit/s)
    node_name: str | None
    entries: dict[tuple[int, int], DcfValue]      # in the order of the file

    def where(self, key: tuple[int, int]) -> str:
        return f"{self.path}:{self.entries[key].line}"

    def values_for(self, node_id: int | None) -> dict[tuple[int, int], object]:
        """The values for a node: $NODEID values resolved with ``node_id``. Raises DcfError where a
        resolved value does not fit its type."""
        out = {}
        for key, v in self.entries.items():
            if v.relative and node_id is None:
                raise DcfError(f"{self.where(key)}: {v.text!r} needs a node id, and the DCF has no "
                               f"[{COMMISSIONING}] NodeID")
            value = v.value_for(node_id)
            if v.relative:
                lo, hi = INT_RANGES[v.data_type]
                if not lo <= value <= hi:
                    raise DcfError(f"{self.where(key)}: {v.text!r} for node {node_id} is outside "
                                   f"{_type_name(v.data_type)} {lo}..{hi}")
            out[key] = value
        return out

    @property
    def values(self) -> dict[tuple[int, int], object]:
        """{(index, sub): value} for the DCF's own node id."""
        return self.values_for(self.node_id)


def read_dcf(path, od: OdModel | None = None) -> Dcf:
    """Read a DCF. With ``od`` the values are typed by that EDS, and an object it does not have, a data type
    other than its, or a [DeviceInfo] vendor/product other than its is an error; without, by the DCF's own
    DataType. Raises DcfError (file:line) for anything canopen would read differently or not at all."""
    path = Path(path)
    _, sections = _scan(_read_text(path, "the DCF"), path)
    by_name = {s.name.lower(): s for s in sections}
    if od is not None:
        _check_device(path, by_name.get("deviceinfo"), od)
    node_id = bitrate = name = None
    com = by_name.get(COMMISSIONING.lower())
    if com is not None:
        node_id = _commissioning_int(path, com, "NodeID", 1, 127)
        kbit = _commissioning_int(path, com, "Baudrate", 1, 8000, base=10)
        bitrate = kbit * 1000 if kbit is not None else None
        if "NodeName" in com.keys:
            name = com.keys["NodeName"][0]
    kinds = {}
    for s in sections:
        k = _object_key(s.name)
        if k is not None and k[1] is None:
            kinds[k[0]] = s
    entries: dict[tuple[int, int], DcfValue] = {}
    for s in sections:
        k = _object_key(s.name)
        if k is None or "ParameterValue" not in s.keys:
            continue
        text, line = s.keys["ParameterValue"]
        index, sub = k
        where = f"{path}:{line}"
        if sub is None:
            obj_type = _int_key(path, s, "ObjectType", default=7)
            if obj_type not in (7, 2):
                raise DcfError(f"{where}: ParameterValue on [{s.name}], a record/array: give it in its "
                               f"[{s.name}subN] sections")
            sub = 0
        elif index not in kinds:
            raise DcfError(f"{where}: [{s.name}] has no object section [{index:04X}]")
        key = (index, sub)
        if key in entries:
            raise DcfError(f"{where}: a second value for {key_text(*key)} (first at line {entries[key].line})")
        declared = _int_key(path, s, "DataType", default=None)
        if od is not None:
            e = od.entries.get(key)
            if e is None:
                raise DcfError(f"{where}: {key_text(*key)} is not an object of {od.name}")
            if declared is not None and declared != e.data_type:
                raise DcfError(f"{path}:{s.keys['DataType'][1]}: {key_text(*key)} {e.qualname} is DataType "
                               f"0x{declared:04X} here, {e.type_name} in {od.name}")
            dt = e.data_type
            where = f"{where}: {key_text(*key)} {e.qualname}"
        else:
            if declared is None:
                raise DcfError(f"{where}: [{s.name}] has a ParameterValue but no DataType")
            dt = declared
            where = f"{where}: {key_text(*key)} {s.keys.get('ParameterName', ('?', 0))[0]}"
        value, relative = parse_text(dt, text, where)
        if relative and node_id is not None:
            lo, hi = INT_RANGES[dt]
            if not lo <= value + node_id <= hi:
                raise DcfError(f"{where}: {text!r} for node {node_id} is outside {_type_name(dt)} {lo}..{hi}")
        entries[key] = DcfValue(key, dt, value, relative, line, text)
    return Dcf(path, node_id, bitrate, name, entries)


def _int_key(path: Path, s: _Section, key: str, default, base: int = 0):
    if key not in s.keys:
        return default
    text, line = s.keys[key]
    try:
        return int(text, base)
    except ValueError:
        raise DcfError(f"{path}:{line}: [{s.name}] {key}={text!r} is not an integer") from None


def _commissioning_int(path: Path, s: _Section, key: str, lo: int, hi: int, base: int = 0):
    value = _int_key(path, s, key, None, base)
    if value is not None and not lo <= value <= hi:
        raise DcfError(f"{path}:{s.keys[key][1]}: [{s.name}] {key}={value} is outside {lo}..{hi}"
                       + (" (kbit/s)" if key == "Baudrate" else ""))
    return value


def _check_device(path: Path, info: _Section | None, od: OdModel) -> None:
    if info is None:
        return
    for key, attr in (("VendorNumber", "vendor_number"), ("ProductNumber", "product_number")):
        ours = getattr(od.device_info, attr, None)
        theirs = _int_key(path, info, key, None)
        if ours is not None and theirs is not None and ours != theirs:
            raise DcfError(f"{path}:{info.keys[key][1]}: {key} 0x{theirs:X} is not {od.name}'s 0x{ours:X}: "
                           f"this DCF is for another device")


# ---- writing ----

def relative_offset(e: Entry, value, node_id: int) -> int | None:
    """For a node-relative entry ($NODEID default) whose value is its pre-defined COB-ID (bit 31/30 aside),
    the offset to write as $NODEID+offset; else None."""
    if not e.relative or not isinstance(value, int):
        return None
    default = e.default_for(node_id)
    if (value ^ default) & ~0xC0000000 & 0xFFFFFFFF:
        return None
    return value - node_id


def write_dcf(path, od: OdModel, values: dict, node_id: int, bitrate: int | None = None,
              name: str | None = None) -> None:
    """Write a DCF: the EDS of ``od`` with ``ParameterValue=`` for each of ``values`` ({(index, sub): value}),
    [FileInfo] naming the DCF and its EDS, [DeviceComissioning] NodeID / Baudrate (``bitrate`` in bit/s,
    left out when None) / NodeName. Written to a temporary file and renamed, so no half file is left."""
    path = Path(path)
    if not 1 <= node_id <= 127:
        raise DcfError(f"{path}: node id {node_id} is outside 1..127")
    if bitrate is not None and (bitrate % 1000 or not 1000 <= bitrate <= 8_000_000):
        raise DcfError(f"{path}: bit rate {bitrate} bit/s is not a whole number of kbit/s up to 8000")
    node_name = name if name is not None else f"node {node_id}"
    why = _unwritable(node_name)
    if why:
        raise DcfError(f"{path}: node name {node_name!r} cannot be written in a DCF ({why})")
    text = _read_text(od.path, "the EDS")
    newline = "\r\n" if "\r\n" in text else "\n"
    lines, sections = _scan(text, od.path)
    section_of: dict[tuple[int, int], _Section] = {}
    for s in sections:
        k = _object_key(s.name)
        if k is not None:
            index, sub = k
            if sub is None and od.objects.get(index) is not None and od.objects[index].kind == "var":
                section_of[(index, 0)] = s
            elif sub is not None:
                section_of[(index, sub)] = s
    after: dict[int, list[str]] = {}      # line number -> lines to add after it
    replace: dict[int, str] = {}          # line number -> new line
    for key in sorted(values):
        e = od.entry(*key)
        s = section_of.get(key)
        if s is None:
            raise DcfError(f"{od.path}: {key_text(*key)} {e.qualname} has no section of its own to carry a value")
        value = values[key]
        offset = relative_offset(e, value, node_id)
        vtext = f"$NODEID+0x{offset:X}" if offset is not None else value_text(e, value)
        if "ParameterValue" in s.keys:
            replace[s.keys["ParameterValue"][1]] = f"ParameterValue={vtext}"
        else:
            anchor = s.keys["DefaultValue"][1] if "DefaultValue" in s.keys else s.last
            after.setdefault(anchor, []).append(f"ParameterValue={vtext}")
    by_name = {s.name.lower(): s for s in sections}
    stamp = time.localtime()
    file_info = {"FileName": path.name, "LastEDS": od.path.name,
                 "ModificationTime": time.strftime("%I:%M", stamp) + ("AM" if stamp.tm_hour < 12 else "PM"),
                 "ModificationDate": time.strftime("%m-%d-%Y", stamp), "ModifiedBy": "hil sdo save"}
    commissioning = {"NodeID": str(node_id), "NodeName": node_name}
    if bitrate is not None:
        commissioning["Baudrate"] = str(bitrate // 1000)
    _set_keys(by_name.get("fileinfo"), file_info, replace, after)
    com = by_name.get(COMMISSIONING.lower())
    if com is not None:
        if bitrate is None and "Baudrate" in com.keys:
            replace[com.keys["Baudrate"][1]] = None
        _set_keys(com, commissioning, replace, after)
        extra_section = []
    else:
        extra_section = ["", f"[{COMMISSIONING}]"] + [f"{k}={v}" for k, v in commissioning.items()]
    info = by_name.get("deviceinfo")
    insert_section_after = info.last if info is not None else 0
    out: list[str] = []
    if insert_section_after == 0 and extra_section:
        out += extra_section[1:] + [""]
    for n, line in enumerate(lines, 1):
        if n in replace:
            if replace[n] is not None:
                out.append(replace[n])
        else:
            out.append(line)
        out += after.get(n, [])
        if n == insert_section_after and extra_section:
            out += extra_section
    _atomic_write(path, newline.join(out) + newline)


def _set_keys(s: _Section | None, keys: dict[str, str], replace: dict, after: dict) -> None:
    if s is None:
        return
    for k, v in keys.items():
        if k in s.keys:
            replace[s.keys[k][1]] = f"{k}={v}"
        else:
            after.setdefault(s.last, []).append(f"{k}={v}")


def _atomic_write(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".tmp")
    try:
        with open(tmp, "w", encoding="utf-8", newline="") as fp:
            fp.write(text)
            fp.flush()
            os.fsync(fp.fileno())
        os.replace(tmp, path)
    except OSError as exc:
        try:
            tmp.unlink()
        except OSError:
            pass
        raise DcfError(f"{path}: cannot write: {exc.strerror}") from None


# ---- applying a DCF to a node ----

# Objects that are commands or a history, not parameters: loading them would store, restore or clear.
NOT_LOADED = {0x1003: "the error history: a value would clear it", 0x1010: "a command: use --store",
              0x1011: "a command (restore defaults), not a parameter"}
MODES_OF_OPERATION = 0x6060
# Reference values that define the units other application objects are given in (increments, per mille of
# rated torque/current): written first so the objects in those units are read in the right ones.
UNIT_OBJECTS = (0x6075, 0x6076, 0x608F, 0x6091, 0x6092)


@dataclass(frozen=True)
class PdoGroup:
    """The values of one PDO (communication and mapping object), written with CiA 301's procedure:
    COB-ID bit 31 set → communication subs → mapping sub 0 = 0 → entries → sub 0 = n → COB-ID."""
    kind: str                                # 'rx' | 'tx'
    number: int
    comm: dict[int, DcfValue]                # sub -> value
    mapping: dict[int, DcfValue]

    @property
    def name(self) -> str:
        return f"{'RPDO' if self.kind == 'rx' else 'TPDO'}{self.number}"

    @property
    def comm_index(self) -> int:
        return (pdos.RPDO_COMM if self.kind == "rx" else pdos.TPDO_COMM) + self.number - 1

    @property
    def map_index(self) -> int:
        return (pdos.RPDO_MAP if self.kind == "rx" else pdos.TPDO_MAP) + self.number - 1


@dataclass(frozen=True)
class LoadPlan:
    steps: tuple                              # DcfValue (a plain write) or PdoGroup, in writing order
    skipped: tuple[tuple[DcfValue, str], ...]  # not written, with the reason

    @property
    def count(self) -> int:
        return sum(len(s.comm) + len(s.mapping) if isinstance(s, PdoGroup) else 1 for s in self.steps)


def load_plan(dcf: Dcf, od: OdModel) -> LoadPlan:
    """The order to write a DCF's values in:
    1. communication objects (0x1000-0x13FF), by index;
    2. manufacturer objects (0x2000-0x5FFF), by index;
    3. application objects: the unit-defining ones (UNIT_OBJECTS), then 0x6060 modes of operation, then the
       rest, whose meaning depends on the units and the mode, by index;
    4. the PDOs (RPDO1.., TPDO1..) as PdoGroups, last, once the objects they map hold their values.
    Not written: commands and the error history (NOT_LOADED) and the set-points and controlword ('rww'
    process data other than 0x6060): a parameter file never moves an axis or changes its power state."""
    plain: list[tuple[tuple, DcfValue]] = []
    groups: dict[tuple[str, int], dict] = {}
    skipped = []
    for key, v in dcf.entries.items():
        index = key[0]
        e = od.entries.get(key)
        if index in NOT_LOADED:
            skipped.append((v, NOT_LOADED[index]))
            continue
        if e is not None and e.access == "rww" and index != MODES_OF_OPERATION:
            skipped.append((v, "process data the master sends (a set-point or command), not a parameter"))
            continue
        which = pdos.pdo_of(index)
        if which is not None:
            kind, part, number = which
            g = groups.setdefault((kind, number), {"comm": {}, "map": {}})
            g[part][key[1]] = v
            continue
        if index < 0x2000:
            rank = (0, index)
        elif index < 0x6000:
            rank = (1, index)
        elif index in UNIT_OBJECTS:
            rank = (2, UNIT_OBJECTS.index(index))
        elif index == MODES_OF_OPERATION:
            rank = (3, 0)
        else:
            rank = (4, index)
        plain.append(((rank, key[1]), v))
    steps: list = [v for _, v in sorted(plain, key=lambda x: x[0])]
    for kind in ("rx", "tx"):
        for number in range(1, pdos.COUNT + 1):
            g = groups.get((kind, number))
            if g is not None:
                steps.append(PdoGroup(kind, number, dict(sorted(g["comm"].items())), dict(sorted(g["map"].items()))))
    return LoadPlan(tuple(steps), tuple(skipped))
