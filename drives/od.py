"""The object dictionary model of a device, built once from its EDS.

``OdModel`` is constant (one per EDS file, cached): the entries with data type, access, default, limits and
PDO mappability. The live values of a node are not here; they are ``Device.values`` (drives/device.py).
The EDS is parsed by ``canopen.import_od``; REAL limits (which canopen does not read) and ``$NODEID``
defaults are read here.
"""
from __future__ import annotations

import math
import os
import re
import struct
from configparser import RawConfigParser
from dataclasses import dataclass, field
from pathlib import Path

import canopen
from canopen.objectdictionary import ODRecord, ODVariable

BOOLEAN, INTEGER8, INTEGER16, INTEGER32, UNSIGNED8, UNSIGNED16, UNSIGNED32, REAL32 = 1, 2, 3, 4, 5, 6, 7, 8
VISIBLE_STRING, OCTET_STRING, UNICODE_STRING, DOMAIN = 0x9, 0xA, 0xB, 0xF
REAL64, INTEGER64, UNSIGNED64 = 0x11, 0x15, 0x1B

TYPE_NAMES = {BOOLEAN: "BOOLEAN", INTEGER8: "INTEGER8", INTEGER16: "INTEGER16", INTEGER32: "INTEGER32",
              UNSIGNED8: "UNSIGNED8", UNSIGNED16: "UNSIGNED16", UNSIGNED32: "UNSIGNED32", REAL32: "REAL32",
              VISIBLE_STRING: "VISIBLE_STRING", OCTET_STRING: "OCTET_STRING", UNICODE_STRING: "UNICODE_STRING",
              DOMAIN: "DOMAIN", REAL64: "REAL64", INTEGER64: "INTEGER64", UNSIGNED64: "UNSIGNED64"}
_STRUCTS = {BOOLEAN: struct.Struct("<?"), INTEGER8: struct.Struct("<b"), INTEGER16: struct.Struct("<h"),
            INTEGER32: struct.Struct("<i"), UNSIGNED8: struct.Struct("<B"), UNSIGNED16: struct.Struct("<H"),
            UNSIGNED32: struct.Struct("<I"), REAL32: struct.Struct("<f"), REAL64: struct.Struct("<d"),
            INTEGER64: struct.Struct("<q"), UNSIGNED64: struct.Struct("<Q")}
_INT_RANGE = {BOOLEAN: (0, 1), INTEGER8: (-2**7, 2**7 - 1), INTEGER16: (-2**15, 2**15 - 1),
              INTEGER32: (-2**31, 2**31 - 1), INTEGER64: (-2**63, 2**63 - 1), UNSIGNED8: (0, 2**8 - 1),
              UNSIGNED16: (0, 2**16 - 1), UNSIGNED32: (0, 2**32 - 1), UNSIGNED64: (0, 2**64 - 1)}
FLOAT_TYPES = (REAL32, REAL64)
STRING_TYPES = (VISIBLE_STRING, UNICODE_STRING)
BYTES_TYPES = (OCTET_STRING, DOMAIN)
ACCESS_TYPES = ("ro", "wo", "rw", "rwr", "rww", "const")

# Objects whose value is a command or a history, never a stored parameter.
_NOT_STORABLE = (0x1003, 0x1010, 0x1011)


class OdError(ValueError):
    """An EDS that cannot be used, or a value that does not fit an entry; one line, naming the object."""


class OdLookupError(OdError):
    """An object named that the EDS does not have."""


def key_text(index: int, sub: int) -> str:
    return f"0x{index:04X}:{sub:02X}"


@dataclass(frozen=True, eq=False)
class Entry:
    """One sub-entry of the object dictionary (a VAR is its own sub 0)."""
    index: int
    sub: int
    name: str            # the entry's own name ("Serial number")
    qualname: str        # with its object's name ("Identity object.Serial number"), as canopen names it
    data_type: int
    access: str          # 'ro', 'wo', 'rw', 'rwr', 'rww', 'const'
    default: object      # python value; for $NODEID entries the part without the node id (see default_for)
    low: float | int | None
    high: float | int | None
    pdo_mappable: bool
    size: int | None     # bits; None for strings and domains (variable length)
    relative: bool = False   # default is "$NODEID + default"
    unit: str = ""
    description: str = ""
    _struct: struct.Struct | None = field(default=None, repr=False)

    @property
    def key(self) -> tuple[int, int]:
        return self.index, self.sub

    @property
    def readable(self) -> bool:
        return self.access != "wo"

    @property
    def writable(self) -> bool:
        return self.access in ("rw", "rww", "rwr", "wo")

    @property
    def storable(self) -> bool:
        """A parameter that store (0x1010) saves: plain 'rw' (process data 'rww'/'rwr' is not stored)."""
        return self.access == "rw" and self.index not in _NOT_STORABLE and self.data_type not in BYTES_TYPES

    @property
    def type_name(self) -> str:
        return TYPE_NAMES.get(self.data_type, f"0x{self.data_type:04X}")

    def default_for(self, node_id: int):
        return self.default + node_id if self.relative else self.default

    def encode(self, value) -> bytes:
        s = self._struct
        if s is not None:
            try:
                return s.pack(value)
            except (struct.error, TypeError):
                raise OdError(f"{key_text(self.index, self.sub)} {self.qualname}: {value!r} does not fit "
                              f"{self.type_name}") from None
        if self.data_type == VISIBLE_STRING:
            return str(value).encode("ascii", errors="replace")
        if self.data_type == UNICODE_STRING:
            return str(value).encode("utf_16_le")
        return bytes(value)

    def decode(self, data: bytes):
        s = self._struct
        if s is not None:
            if len(data) != s.size:
                raise OdError(f"{key_text(self.index, self.sub)} {self.qualname}: {len(data)} bytes, "
                              f"{self.type_name} has {s.size}")
            return s.unpack(data)[0]
        if self.data_type == VISIBLE_STRING:
            return bytes(data).decode("ascii", errors="replace").rstrip("\x00")
        if self.data_type == UNICODE_STRING:
            return bytes(data).decode("utf_16_le", errors="replace").rstrip("\x00")
        return bytes(data)

    def check_value(self, value) -> str | None:
        """Why ``value`` does not fit this entry's type and limits ('type', 'low', 'high', 'nan'), or None."""
        dt = self.data_type
        if dt in _INT_RANGE:
            if isinstance(value, bool) and dt != BOOLEAN or not isinstance(value, int):
                return "type"
            lo, hi = _INT_RANGE[dt]
            if value < lo:
                return "low"
            if value > hi:
                return "high"
        elif dt in FLOAT_TYPES:
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                return "type"
            if math.isnan(value):
                return "nan"
        elif dt in STRING_TYPES:
            return None if isinstance(value, str) else "type"
        else:
            return None if isinstance(value, (bytes, bytearray)) else "type"
        if self.low is not None and value < self.low:
            return "low"
        if self.high is not None and value > self.high:
            return "high"
        return None


@dataclass(frozen=True)
class ObjectInfo:
    index: int
    name: str
    kind: str                  # 'var', 'record', 'array'
    subs: tuple[int, ...]


_FIND = re.compile(r"^(?:0x)?([0-9a-fA-F]{1,4})(?:(?::|sub)(?:0x)?([0-9a-fA-F]{1,2}))?$")
_CACHE: dict[tuple, "OdModel"] = {}


class OdModel:
    """The constant object dictionary of one EDS: ``entries[(index, sub)] -> Entry``, ``objects[index]``."""

    def __init__(self, path: Path, entries: dict[tuple[int, int], Entry], objects: dict[int, ObjectInfo],
                 device_info):
        self.path = path
        self.name = path.name
        self.entries = entries
        self.objects = objects
        self.device_info = device_info
        self._by_name = {}
        for e in entries.values():
            self._by_name.setdefault(e.qualname.lower(), e)
            if objects[e.index].kind == "var":
                self._by_name.setdefault(e.name.lower(), e)

    @classmethod
    def from_eds(cls, path) -> "OdModel":
        """Load (once per file version: cached) the model of an EDS. Raises OdError for a file that cannot
        be read or an entry canopen cannot give a type to."""
        path = Path(path)
        try:
            st = os.stat(path)
        except OSError as exc:
            raise OdError(f"EDS {path}: cannot read: {exc.strerror}") from None
        cache_key = (str(path.resolve()), st.st_mtime_ns, st.st_size)
        model = _CACHE.get(cache_key)
        if model is None:
            model = _CACHE[cache_key] = cls._load(path)
        return model

    @classmethod
    def _load(cls, path: Path) -> "OdModel":
        try:
            od = canopen.import_od(str(path))
            raw = RawConfigParser(inline_comment_prefixes=(";",))
            raw.optionxform = str
            with open(path, encoding="latin-1") as fp:
                raw.read_file(fp)
        except Exception as exc:  # canopen raises many kinds for a broken file
            reason = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise OdError(f"EDS {path}: cannot parse: {reason}") from None
        entries: dict[tuple[int, int], Entry] = {}
        objects: dict[int, ObjectInfo] = {}
        for index in od:
            obj = od[index]
            if isinstance(obj, ODVariable):
                section = f"{index:04X}"
                entries[(index, 0)] = _entry(path, raw, section, obj, obj.name)
                objects[index] = ObjectInfo(index, obj.name, "var", (0,))
            else:
                kind = "record" if isinstance(obj, ODRecord) else "array"
                for sub in obj.subindices:
                    var = obj.subindices[sub]
                    section = _sub_section(raw, index, sub)
                    entries[(index, sub)] = _entry(path, raw, section, var, f"{obj.name}.{var.name}")
                objects[index] = ObjectInfo(index, obj.name, kind, tuple(sorted(obj.subindices)))
        return cls(path, entries, objects, od.device_information)

    def entry(self, index: int, sub: int = 0) -> Entry:
        e = self.entries.get((index, sub))
        if e is None:
            if index in self.objects:
                raise OdLookupError(f"{key_text(index, sub)}: object 0x{index:04X} "
                                    f"{self.objects[index].name!r} has no sub-index {sub} in {self.name}")
            raise OdLookupError(f"{key_text(index, sub)}: no such object in {self.name}")
        return e

    def find(self, text) -> Entry:
        """An entry by "0x6040", "6040:00", "0x6060:0", "607Dsub1", or an EDS name ("Controlword",
        "Identity object.Serial number"; case does not matter)."""
        if isinstance(text, tuple):
            return self.entry(*text)
        s = str(text).strip()
        m = _FIND.match(s)
        if m and (s.lower().startswith("0x") or m[2] is not None or len(m[1]) == 4):
            index = int(m[1], 16)
            if m[2] is None:
                info = self.objects.get(index)
                if info is not None and info.kind != "var":
                    subs = ", ".join(str(x) for x in info.subs)
                    raise OdLookupError(f"{s}: 0x{index:04X} {info.name!r} is a {info.kind}: name a sub-index "
                                        f"(0x{index:04X}:<sub>, subs {subs})")
                return self.entry(index, 0)
            return self.entry(index, int(m[2], 16))
        e = self._by_name.get(s.lower())
        if e is None:
            info = next((o for o in self.objects.values() if o.name.lower() == s.lower()), None)
            if info is not None:
                raise OdLookupError(f"{s!r} is a {info.kind} (0x{info.index:04X}): name a member, "
                                    f"e.g. '{info.name}.{self.entries[(info.index, info.subs[-1])].name}'")
            raise OdLookupError(f"{s!r}: no object of that index or name in {self.name}")
        return e

    def default_values(self, node_id: int) -> dict[tuple[int, int], object]:
        return {k: e.default_for(node_id) for k, e in self.entries.items()}

    def __iter__(self):
        return iter(self.entries.values())

    def __len__(self) -> int:
        return len(self.entries)


def _sub_section(raw: RawConfigParser, index: int, sub: int) -> str | None:
    for name in (f"{index:04X}sub{sub:X}", f"{index:04x}sub{sub:x}", f"{index:04X}Sub{sub:X}"):
        if raw.has_section(name):
            return name
    return None


def _entry(path: Path, raw: RawConfigParser, section: str | None, var: ODVariable, qualname: str) -> Entry:
    where = f"EDS {path.name} {key_text(var.index, var.subindex)} {qualname}"
    dt = var.data_type
    if dt is None:
        raise OdError(f"{where}: no DataType")
    access = (var.access_type or "").lower()
    if access not in ACCESS_TYPES:
        raise OdError(f"{where}: AccessType {access!r} is not one of {', '.join(ACCESS_TYPES)}")
    opts = dict(raw.items(section)) if section and raw.has_section(section) else {}
    relative = False
    raw_default = opts.get("DefaultValue", getattr(var, "default_raw", None))
    try:
        default, relative = _parse_value(dt, raw_default)
        low = _parse_limit(dt, opts.get("LowLimit"))
        high = _parse_limit(dt, opts.get("HighLimit"))
    except ValueError:
        raise OdError(f"{where}: cannot read DefaultValue/LowLimit/HighLimit "
                      f"{raw_default!r}/{opts.get('LowLimit')!r}/{opts.get('HighLimit')!r}") from None
    s = _STRUCTS.get(dt)
    return Entry(index=var.index, sub=var.subindex, name=var.name, qualname=qualname, data_type=dt, access=access,
                 default=default, low=low, high=high, pdo_mappable=bool(var.pdo_mappable),
                 size=s.size * 8 if s else None, relative=relative, unit=var.unit or "",
                 description=var.description or "", _struct=s)


def _parse_value(dt: int, text: str | None):
    if text is None or text.strip() == "":
        if dt in FLOAT_TYPES:
            return 0.0, False
        if dt in STRING_TYPES:
            return "", False
        if dt in BYTES_TYPES:
            return b"", False
        return 0, False
    if dt in STRING_TYPES:
        return text, False
    if dt in BYTES_TYPES:
        return bytes.fromhex(text.replace(" ", "")), False
    t = text.replace(" ", "")
    relative = "$NODEID" in t.upper()
    if relative:
        t = re.sub(r"\+?\$NODEID\+?", "", t, flags=re.IGNORECASE) or "0"
    if dt in FLOAT_TYPES:
        return float(t), relative
    value = int(t, 0)
    if dt in _INT_RANGE and _INT_RANGE[dt][0] < 0 and value > _INT_RANGE[dt][1] and t.lower().startswith("0x"):
        value -= 1 << (_STRUCTS[dt].size * 8)   # two's complement written in hex
    return value, relative


def _parse_limit(dt: int, text: str | None):
    if text is None or text.strip() == "" or dt in STRING_TYPES or dt in BYTES_TYPES:
        return None
    return _parse_value(dt, text)[0]
