"""PDO mapping codec (CiA 301 §7.4.8): mapping entries 0xIIIISSLL and compiled layouts of a mapping.

A layout packs / unpacks a PDO's data in one ``struct`` call; entries must be whole bytes (the types the
project maps: 8/16/32/64-bit integers, REAL32/REAL64), dummy entries (key None) are skipped padding.
"""
from __future__ import annotations

import struct
from dataclasses import dataclass
from operator import itemgetter

MAX_BITS = 64

# CiA 301 data type -> struct code
STRUCT_CODES = {0x01: "?", 0x02: "b", 0x03: "h", 0x04: "i", 0x05: "B", 0x06: "H", 0x07: "I",
                0x08: "f", 0x11: "d", 0x15: "q", 0x1B: "Q"}


class PdoMappingError(ValueError):
    """A mapping that cannot be laid out."""


def pack_entry(index: int, sub: int, bits: int) -> int:
    if not (0 <= index <= 0xFFFF and 0 <= sub <= 0xFF and 0 <= bits <= 0xFF):
        raise PdoMappingError(f"mapping entry {index:#x}:{sub} {bits} bits does not fit 0xIIIISSLL")
    return index << 16 | sub << 8 | bits


def unpack_entry(value: int) -> tuple[int, int, int]:
    """(index, sub, length in bits) of a mapping entry."""
    return value >> 16 & 0xFFFF, value >> 8 & 0xFF, value & 0xFF


@dataclass(frozen=True)
class MappedEntry:
    key: tuple[int, int] | None   # (index, sub); None for a dummy entry
    data_type: int
    bits: int


class PdoLayout:
    """A compiled mapping: ``pack(values)`` reads the mapped keys from a values dict, ``unpack(data)``
    returns [(key, value), ...] for the non-dummy entries."""

    __slots__ = ("entries", "keys", "size", "_struct", "_get", "_single")

    def __init__(self, entries: list[MappedEntry]):
        fmt = "<"
        bits = 0
        for e in entries:
            if e.bits % 8:
                raise PdoMappingError(f"mapping entry of {e.bits} bits is not a whole number of bytes")
            if e.key is None:
                fmt += f"{e.bits // 8}x"
            else:
                code = STRUCT_CODES.get(e.data_type)
                if code is None or struct.calcsize("<" + code) * 8 != e.bits:
                    raise PdoMappingError(
                        f"0x{e.key[0]:04X}:{e.key[1]:02X}: data type 0x{e.data_type:X} cannot be mapped with {e.bits} bits")
                fmt += code
            bits += e.bits
        if bits > MAX_BITS:
            raise PdoMappingError(f"mapping of {bits} bits exceeds {MAX_BITS}")
        self.entries = tuple(entries)
        self.keys = tuple(e.key for e in entries if e.key is not None)
        self._struct = struct.Struct(fmt)
        self.size = self._struct.size
        self._single = len(self.keys) == 1
        self._get = itemgetter(*self.keys) if self.keys else None

    def pack(self, values: dict) -> bytes:
        if self._get is None:
            return self._struct.pack()
        if self._single:
            return self._struct.pack(self._get(values))
        return self._struct.pack(*self._get(values))

    def unpack(self, data: bytes) -> list:
        return list(zip(self.keys, self._struct.unpack(data)))

    def unpack_values(self, data: bytes) -> tuple:
        return self._struct.unpack(data)
