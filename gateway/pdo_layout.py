"""The PDO layout the master configures on each drive, per mode, and its wire codecs.

One RPDO and one TPDO per axis and cycle, 8 bytes each, so the cycle stays at SYNC + 2 frames per axis
(DESIGN.md §2): the master sends controlword, target and a torque feed-forward; the drive answers with
statusword, position actual and torque actual. Velocity is estimated by the master from positions, as real
controllers do, rather than spending a second TPDO per axis on it.
"""
from __future__ import annotations

import struct
from dataclasses import dataclass

from gateway.protocol.cia402 import Mode

# (index, subindex, bits)
Entry = tuple[int, int, int]


@dataclass(frozen=True)
class PdoMap:
    number: int                    # 1..4
    entries: tuple[Entry, ...]
    transmission_type: int = 1     # synchronous, every SYNC

    @property
    def length(self) -> int:
        return sum(bits for _, _, bits in self.entries) // 8

    def struct(self) -> struct.Struct:
        return struct.Struct("<" + "".join(_FORMAT[(i, bits)] for i, _, bits in self.entries))


_FORMAT = {
    (0x6040, 16): "H", (0x6041, 16): "H", (0x607A, 32): "i", (0x60FF, 32): "i", (0x6071, 16): "h",
    (0x6064, 32): "i", (0x6077, 16): "h", (0x60B1, 32): "i", (0x60B2, 16): "h", (0x606C, 32): "i",
    (0x60F4, 32): "i", (0x6061, 8): "b", (0x603F, 16): "H",
}


@dataclass(frozen=True)
class Layout:
    mode: Mode
    rpdos: tuple[PdoMap, ...]
    tpdos: tuple[PdoMap, ...]

    def frames_per_cycle(self) -> tuple[list[int], list[int]]:
        """Data lengths of the frames one axis puts on the wire per SYNC: (master → drive, drive → master)."""
        return [p.length for p in self.rpdos], [p.length for p in self.tpdos]


_FEEDBACK = PdoMap(1, ((0x6041, 0, 16), (0x6064, 0, 32), (0x6077, 0, 16)))

LAYOUTS = {
    Mode.CYCLIC_SYNC_POSITION: Layout(Mode.CYCLIC_SYNC_POSITION,
                                      (PdoMap(1, ((0x6040, 0, 16), (0x607A, 0, 32), (0x60B2, 0, 16))),),
                                      (_FEEDBACK,)),
    Mode.CYCLIC_SYNC_VELOCITY: Layout(Mode.CYCLIC_SYNC_VELOCITY,
                                      (PdoMap(1, ((0x6040, 0, 16), (0x60FF, 0, 32), (0x60B2, 0, 16))),),
                                      (_FEEDBACK,)),
    Mode.CYCLIC_SYNC_TORQUE: Layout(Mode.CYCLIC_SYNC_TORQUE,
                                    (PdoMap(1, ((0x6040, 0, 16), (0x6071, 0, 16))),),
                                    (_FEEDBACK,)),
}
