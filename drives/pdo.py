"""PDOs of a device (CiA 301 §7.2.2, §7.4.8): 4 RPDOs and 4 TPDOs compiled from the values of their
communication (0x1400+/0x1800+) and mapping (0x1600+/0x1A00+) objects, and the checks of the standard
re-mapping procedure.

Transmission types: 0 acyclic synchronous, 1..240 every n-th SYNC, 254/255 event-driven (inhibit time in
sub 3 ×100 µs, event timer in sub 5 ms). RTR-only types 252/253 are refused: this device has no RTR.
"""
from __future__ import annotations

from drives.od import OdModel, key_text
from gateway.protocol import abort as ab
from gateway.protocol.pdo import MAX_BITS, MappedEntry, PdoLayout, PdoMappingError, unpack_entry

COUNT = 4
RPDO_COMM, RPDO_MAP, TPDO_COMM, TPDO_MAP = 0x1400, 0x1600, 0x1800, 0x1A00
INVALID = 0x80000000       # COB-ID bit 31: PDO does not exist
NO_RTR = 0x40000000        # bit 30 (TPDO): no RTR allowed
EXTENDED = 0x20000000      # bit 29: 29-bit identifier, not supported

# CiA 301 §7.3.5 restricted CAN-IDs: none of these may be a PDO's
_RESTRICTED = ((0x000, 0x000), (0x001, 0x07F), (0x101, 0x180), (0x581, 0x5FF), (0x601, 0x67F),
               (0x6E0, 0x6FF), (0x701, 0x77F), (0x780, 0x7FF))


class PdoConfigError(ValueError):
    """PDO parameters (from factory settings or a parameter file) that do not make a valid PDO."""


def restricted(cob_id: int) -> bool:
    return any(lo <= cob_id <= hi for lo, hi in _RESTRICTED)


def pdo_of(index: int) -> tuple[str, str, int] | None:
    """('rx'|'tx', 'comm'|'map', number 1..4) of a PDO parameter index."""
    for base, kind, part in ((RPDO_COMM, "rx", "comm"), (RPDO_MAP, "rx", "map"),
                             (TPDO_COMM, "tx", "comm"), (TPDO_MAP, "tx", "map")):
        if base <= index < base + COUNT:
            return kind, part, index - base + 1
    return None


class Pdo:
    """Configuration and run-time state of one PDO."""
    __slots__ = ("kind", "number", "cob_id", "valid", "trans_type", "inhibit", "event_timer", "sync_start",
                 "layout", "count", "started", "last_tx", "pending", "flagged", "deadline", "last_data",
                 "latched", "length_error")

    def __init__(self, kind: str, number: int):
        self.kind, self.number = kind, number
        self.cob_id, self.valid, self.trans_type = 0, False, 255
        self.inhibit = self.event_timer = 0.0
        self.sync_start = 0
        self.layout: PdoLayout | None = None
        self.reset_runtime()

    def reset_runtime(self):
        self.count = 0
        self.started = False
        self.last_tx = float("-inf")
        self.pending = False
        self.flagged = False
        self.deadline = float("inf")
        self.last_data = None
        self.latched = None
        self.length_error = False

    @property
    def name(self) -> str:
        return f"{'RPDO' if self.kind == 'rx' else 'TPDO'}{self.number}"

    @property
    def synchronous(self) -> bool:
        return self.trans_type <= 240

    @property
    def event_driven(self) -> bool:
        return self.trans_type >= 254


def compile_pdo(od: OdModel, values: dict, kind: str, number: int, pdo: Pdo | None = None) -> Pdo:
    """(Re)build a PDO from the values of its objects; raises PdoConfigError for an invalid mapping."""
    comm = (RPDO_COMM if kind == "rx" else TPDO_COMM) + number - 1
    mapi = (RPDO_MAP if kind == "rx" else TPDO_MAP) + number - 1
    p = pdo or Pdo(kind, number)
    cob = values[(comm, 1)]
    p.cob_id = cob & 0x7FF
    p.valid = not cob & INVALID
    p.trans_type = values[(comm, 2)]
    if kind == "tx":
        p.inhibit = values.get((comm, 3), 0) * 1e-4
        p.event_timer = values.get((comm, 5), 0) * 1e-3
        p.sync_start = values.get((comm, 6), 0)
    entries = []
    for sub in range(1, values[(mapi, 0)] + 1):
        index, esub, bits = unpack_entry(values[(mapi, sub)])
        why = mapping_problem(od, kind, index, esub, bits)
        if why:
            raise PdoConfigError(f"{p.name} mapping {key_text(mapi, sub)} = 0x{values[(mapi, sub)]:08X}: {why}")
        entries.append(MappedEntry((index, esub), od.entries[(index, esub)].data_type, bits))
    try:
        p.layout = PdoLayout(entries)
    except PdoMappingError as exc:
        raise PdoConfigError(f"{p.name} mapping 0x{mapi:04X}: {exc}") from None
    p.reset_runtime()
    return p


def mapping_problem(od: OdModel, kind: str, index: int, sub: int, bits: int) -> str | None:
    e = od.entries.get((index, sub))
    if e is None:
        return f"{key_text(index, sub)} does not exist"
    if not e.pdo_mappable:
        return f"{key_text(index, sub)} {e.qualname} is not PDO-mappable"
    if kind == "rx" and not e.writable:
        return f"{key_text(index, sub)} {e.qualname} is read-only: it cannot be mapped to an RPDO"
    if kind == "tx" and not e.readable:
        return f"{key_text(index, sub)} {e.qualname} is write-only: it cannot be mapped to a TPDO"
    if e.size is None or bits != e.size:
        return f"{key_text(index, sub)} {e.qualname} is {e.size} bits, mapped with {bits}"
    return None


def check_write(od: OdModel, values: dict, index: int, sub: int, value: int) -> None:
    """Refuse (SdoAbort) a write to a PDO parameter that CiA 301's procedure does not allow."""
    kind, part, number = pdo_of(index)
    comm = (RPDO_COMM if kind == "rx" else TPDO_COMM) + number - 1
    mapi = (RPDO_MAP if kind == "rx" else TPDO_MAP) + number - 1
    cur_cob = values[(comm, 1)]
    valid = not cur_cob & INVALID
    name = f"{'RPDO' if kind == 'rx' else 'TPDO'}{number}"
    if part == "comm":
        if sub == 1:
            if value & EXTENDED:
                raise ab.SdoAbort(ab.INVALID_VALUE, f"{name}: 29-bit COB-IDs are not supported")
            new_valid = not value & INVALID
            if valid and new_valid and (value & 0x7FF) != (cur_cob & 0x7FF):
                raise ab.SdoAbort(ab.INVALID_VALUE, f"{name}: COB-ID changed while the PDO exists (set bit 31 first)")
            if new_valid and restricted(value & 0x7FF):
                raise ab.SdoAbort(ab.INVALID_VALUE, f"{name}: COB-ID 0x{value & 0x7FF:03X} is restricted")
        elif sub == 2:
            if 241 <= value <= 253:
                raise ab.SdoAbort(ab.INVALID_VALUE, f"{name}: transmission type {value} is not supported")
        elif sub in (3, 6) and valid:
            raise ab.SdoAbort(ab.INVALID_VALUE, f"{name}: sub {sub} cannot change while the PDO exists")
        elif sub == 6 and value > 240:
            raise ab.SdoAbort(ab.VALUE_TOO_HIGH, f"{name}: SYNC start value above 240")
        return
    # mapping
    if valid:
        raise ab.SdoAbort(ab.DEVICE_STATE, f"{name}: mapping changed while the PDO exists (set COB-ID bit 31 first)")
    if sub == 0:
        bits = 0
        for s in range(1, value + 1):
            i, es, nbits = unpack_entry(values[(mapi, s)])
            why = mapping_problem(od, kind, i, es, nbits)
            if why:
                raise ab.SdoAbort(ab.CANNOT_MAP, f"{name}: entry {s}: {why}")
            bits += nbits
        if bits > MAX_BITS:
            raise ab.SdoAbort(ab.PDO_LENGTH_EXCEEDED, f"{name}: {bits} bits mapped, at most {MAX_BITS}")
        return
    if values[(mapi, 0)] != 0:
        raise ab.SdoAbort(ab.DEVICE_STATE, f"{name}: mapping entries change only while sub 0 is 0")
    if value:
        i, es, nbits = unpack_entry(value)
        why = mapping_problem(od, kind, i, es, nbits)
        if why:
            raise ab.SdoAbort(ab.CANNOT_MAP, f"{name}: {why}")
