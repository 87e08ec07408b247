"""One CANopen node with the generic CiA 301 behaviour: NMT, SDO server, PDOs, EMCY, heartbeat,
store/restore. The CiA-402 drive (drives/cia402.py) sits on top of it through ``values`` and the hooks.

Time: every timer (heartbeat, TPDO inhibit / event timer, EMCY inhibit, SDO timeout) runs on ``clock``,
the plant's time, and advances in ``tick(now)``.

Synchronous RPDOs (transmission type 0..240) are latched when they arrive and applied (stored into
``values``, then ``on_rpdo(n)``) when the next SYNC arrives, before the plant's SYNC callback: CiA 301's
"actuate at the next SYNC". Event-driven RPDOs (254/255) are applied on reception. RPDO data is not range
checked (a PDO cannot be refused); a frame shorter than the mapping is dropped with EMCY 0x8210, a longer
one is used and reported with EMCY 0x8220 (each once until a frame of the right length comes).
"""
from __future__ import annotations

import logging
import math
import time
from typing import Callable

from drives import pdo as pdos
from drives.od import FLOAT_TYPES, OdError, OdModel, key_text
from drives.sdo_server import SdoServer
from drives.storage import GROUPS, SUB_GROUPS, ParameterFile, group_of
from gateway.protocol import abort as ab
from gateway.protocol import emcy as em
from gateway.protocol import nmt
from gateway.protocol.abort import SdoAbort

log = logging.getLogger(__name__)

SAVE = 0x65766173   # "save"
LOAD = 0x64616F6C   # "load"
_INVALID = 0x80000000


class DeviceError(ValueError):
    """A device set up with values that cannot work (node id, factory settings); one line."""


class Device:
    def __init__(self, od: "OdModel | str", node_id: int, transmit: Callable[[int, bytes], None], *,
                 factory: dict | None = None, storage=None, clock: Callable[[], float] = time.monotonic):
        if isinstance(od, (str, bytes)) or hasattr(od, "__fspath__"):
            od = OdModel.from_eds(od)
        if not isinstance(node_id, int) or not 1 <= node_id <= 127:
            raise DeviceError(f"node id {node_id!r} is outside 1..127")
        self.od = od
        self.node_id = node_id
        self.transmit = transmit
        self.clock = clock
        self.factory = self._check_factory(factory or {})
        self.storage = ParameterFile(storage, od) if storage is not None else None
        self.values: dict[tuple[int, int], object] = {}
        self.nmt_state = nmt.INITIALISING
        self.on_write: dict[tuple[int, int], Callable] = {}
        self.on_read: dict[tuple[int, int], Callable] = {}
        self.on_rpdo: Callable[[int], None] | None = None
        self.on_nmt: Callable[[str, str, int | None], None] | None = None
        self.on_sync = None
        self.on_routes_changed: Callable[["Device"], None] | None = None   # set by the Router
        self.sdo = SdoServer(self, self._send_sdo)
        self.tpdos = [pdos.Pdo("tx", n) for n in range(1, pdos.COUNT + 1)]
        self.rpdos = [pdos.Pdo("rx", n) for n in range(1, pdos.COUNT + 1)]
        self._sync_tpdos: list[pdos.Pdo] = []
        self._event_tpdos: list[pdos.Pdo] = []
        self.pdo_generation = 0
        self._rpdo_by_cob: dict[int, pdos.Pdo] = {}
        self._latched: list[pdos.Pdo] = []
        self._hb_next = float("inf")
        self._emcy_last = float("-inf")
        self._emcy_queue: list[bytes] = []
        self._sdo_rx = 0x600 + node_id
        self._sdo_tx = 0x580 + node_id
        self.on_heartbeat_lost: Callable[[int], None] | None = None
        self._hb_consumer: tuple[int, float] | None = None    # (COB-ID, timeout s) from 0x1016:01
        self._hb_seen = float("inf")                             # monitoring starts with the first heartbeat
        self._hb_lost = False

    # ---- set-up ----

    def _check_factory(self, factory: dict) -> dict:
        out = {}
        for key, value in factory.items():
            try:
                index, sub = key
                e = self.od.entry(index, sub)
            except (TypeError, ValueError) as exc:
                raise DeviceError(f"node {self.node_id} factory setting {key!r}: {exc}") from None
            if e.data_type in FLOAT_TYPES and isinstance(value, int) and not isinstance(value, bool):
                value = float(value)
            why = e.check_value(value)
            if why is not None:
                raise DeviceError(f"node {self.node_id} factory setting {key_text(index, sub)} {e.qualname}: "
                                  f"{value!r} does not fit {e.type_name}"
                                  + (f" {e.low}..{e.high}" if e.low is not None or e.high is not None else ""))
            out[(index, sub)] = value
        return out

    def _initial_values(self, groups) -> dict:
        """EDS defaults ⊕ factory ⊕ stored, for the objects of ``groups``."""
        stored = self.storage.load(groups) if self.storage else {}
        out = {}
        for key, e in self.od.entries.items():
            g = group_of(key[0])
            if g is None or g in groups:
                out[key] = e.default_for(self.node_id)
        for src in (self.factory, stored):
            for key, value in src.items():
                if group_of(key[0]) in groups:
                    out[key] = value
        return out

    def power_on(self) -> None:
        """Values = EDS defaults ⊕ factory ⊕ stored file; boot-up frame; pre-operational."""
        self._reset(GROUPS, None)

    def _reset(self, groups, command) -> None:
        old = self.nmt_state
        new_values = self._initial_values(groups)
        self.nmt_state = nmt.INITIALISING
        self.sdo.reset()
        self.values.update(new_values)
        self._compile_pdos()
        self._configure_heartbeat_consumer()
        self._emcy_queue.clear()
        self._emcy_last = float("-inf")
        self.transmit(0x700 + self.node_id, b"\x00")      # boot-up
        self.nmt_state = nmt.PRE_OPERATIONAL
        self._schedule_heartbeat(self.clock())
        if self.on_routes_changed:
            self.on_routes_changed(self)
        if self.on_nmt:
            self.on_nmt(old, self.nmt_state, command)

    def _compile_pdos(self) -> None:
        for lst in (self.tpdos, self.rpdos):
            for p in lst:
                try:
                    pdos.compile_pdo(self.od, self.values, p.kind, p.number, p)
                except pdos.PdoConfigError as exc:
                    raise DeviceError(f"node {self.node_id}: {exc}") from None
        self._index_pdos()

    def _index_pdos(self) -> None:
        self.pdo_generation += 1          # tells the application its PDO configuration may have changed
        self._sync_tpdos = [p for p in self.tpdos if p.valid and p.synchronous]
        self._event_tpdos = [p for p in self.tpdos if p.valid and p.event_driven]
        self._rpdo_by_cob = {p.cob_id: p for p in self.rpdos if p.valid}
        for p in self.rpdos:          # a new configuration drops synchronous data not yet applied
            p.latched = None
        self._latched = []

    def reload_pdos(self) -> None:
        """Rebuild the PDOs after the application changed 0x14xx-0x1Axx in ``values`` directly (SDO writes
        do this by themselves)."""
        self._compile_pdos()
        if self.on_routes_changed:
            self.on_routes_changed(self)

    # ---- what the router asks ----

    @property
    def sync_cob_id(self) -> int | None:
        v = self.values.get((0x1005, 0), 0x80)
        return v & 0x7FF

    def rx_cob_ids(self) -> set[int]:
        """COB-IDs this node consumes besides NMT and SYNC: its SDO request, its valid RPDOs and the
        heartbeat it monitors (0x1016)."""
        ids = {self._sdo_rx, *self._rpdo_by_cob}
        if self._hb_consumer:
            ids.add(self._hb_consumer[0])
        return ids

    def _configure_heartbeat_consumer(self) -> None:
        v = self.values.get((0x1016, 1), 0)
        node, ms = v >> 16 & 0x7F, v & 0xFFFF
        self._hb_consumer = (0x700 + node, ms * 1e-3) if node and ms else None
        self._hb_seen = float("inf")
        self._hb_lost = False

    # ---- frames in ----

    def handle(self, cob_id: int, data: bytes) -> bool:
        """A received frame; True if it was for this node (NMT, SDO request, RPDO). Before power_on the
        node is not on the bus: nothing is handled."""
        if self.nmt_state == nmt.INITIALISING:
            return False
        if cob_id == self._sdo_rx:
            if self.nmt_state == nmt.OPERATIONAL or self.nmt_state == nmt.PRE_OPERATIONAL:
                self.sdo.handle(data, self.clock())
            return True
        p = self._rpdo_by_cob.get(cob_id)
        if p is not None:
            if self.nmt_state == nmt.OPERATIONAL:
                self._receive_rpdo(p, data)
            return True
        if self._hb_consumer is not None and cob_id == self._hb_consumer[0]:
            self._hb_seen = self.clock()
            self._hb_lost = False
            return True
        if cob_id == 0:
            if len(data) == 2 and (data[1] == 0 or data[1] == self.node_id):
                self._nmt_command(data[0])
                return True
            return False
        return False

    def _receive_rpdo(self, p: pdos.Pdo, data: bytes) -> None:
        size = p.layout.size
        n = len(data)
        if n != size:
            if n < size:
                if not p.length_error:
                    p.length_error = True
                    self.emcy(em.PDO_LENGTH, bytes((p.number,)))
                return
            if not p.length_error:
                p.length_error = True
                self.emcy(em.PDO_LENGTH_EXCEEDED, bytes((p.number,)))
            data = data[:size]
        else:
            p.length_error = False
        if p.trans_type <= 240:
            if p.latched is None:
                self._latched.append(p)
            p.latched = bytes(data)
            return
        self._apply_rpdo(p, data)

    def _apply_rpdo(self, p: pdos.Pdo, data: bytes) -> None:
        layout = p.layout
        self.values.update(zip(layout.keys, layout.unpack_values(data)))
        if self.on_rpdo is not None:
            self.on_rpdo(p.number)

    def sync_received(self, counter: int | None = None) -> None:
        """A SYNC arrived (the router calls this before its on_sync): apply the latched synchronous RPDOs."""
        if self._latched:
            latched, self._latched = self._latched, []
            for p in latched:
                data, p.latched = p.latched, None
                if self.nmt_state == nmt.OPERATIONAL:
                    p.count += 1
                    if p.trans_type == 0 or p.count >= p.trans_type:
                        p.count = 0
                        layout = p.layout                   # _apply_rpdo, inline
                        self.values.update(zip(layout.keys, layout.unpack_values(data)))
                        if self.on_rpdo is not None:
                            self.on_rpdo(p.number)
                    else:
                        p.latched = data
                        self._latched.append(p)

    # ---- NMT ----

    def _nmt_command(self, command: int) -> None:
        if command == nmt.START:
            self._enter(nmt.OPERATIONAL, command)
        elif command == nmt.STOP:
            self._enter(nmt.STOPPED, command)
        elif command == nmt.ENTER_PRE_OPERATIONAL:
            self._enter(nmt.PRE_OPERATIONAL, command)
        elif command == nmt.RESET_NODE:
            self._reset(GROUPS, command)
        elif command == nmt.RESET_COMMUNICATION:
            self._reset(("communication",), command)

    def _enter(self, state: str, command: int | None) -> None:
        old = self.nmt_state
        if state == old:
            return
        self.nmt_state = state
        if state != nmt.PRE_OPERATIONAL and state != nmt.OPERATIONAL:
            self.sdo.reset()
        for p in self.tpdos:
            p.reset_runtime()
        for p in self.rpdos:
            p.latched = None
            p.count = 0
        self._latched = []
        if state == nmt.OPERATIONAL:
            now = self.clock()
            for p in self._event_tpdos:     # event-driven TPDOs report their data once on start
                p.pending = True
                if p.event_timer:
                    p.deadline = now + p.event_timer
                self._try_event_tpdo(p, now)
        if self.on_nmt:
            self.on_nmt(old, state, command)

    def _heartbeat_lost(self) -> None:
        """The monitored heartbeat (0x1016) stopped: EMCY 0x8130, the application told, then the NMT
        reaction of 0x1029:01 (0 pre-operational if operational, 1 none, 2 stopped)."""
        self._hb_lost = True
        producer = self._hb_consumer[0] - 0x700
        self.emcy(em.HEARTBEAT, bytes((producer,)))
        if self.on_heartbeat_lost is not None:
            self.on_heartbeat_lost(producer)
        reaction = self.values.get((0x1029, 1), 0)
        if reaction == 0 and self.nmt_state == nmt.OPERATIONAL:
            self._enter(nmt.PRE_OPERATIONAL, None)
        elif reaction == 2:
            self._enter(nmt.STOPPED, None)

    def _schedule_heartbeat(self, now: float) -> None:
        period = self.values.get((0x1017, 0), 0) * 1e-3
        self._hb_next = now + period if period > 0 else float("inf")

    # ---- timers ----

    def tick(self, now: float) -> None:
        """Advance timers to ``now`` (the plant's clock): heartbeat, event-driven TPDOs, EMCY inhibit,
        SDO timeout."""
        if now >= self._hb_next:
            period = self.values[(0x1017, 0)] * 1e-3
            self._hb_next += period
            if self._hb_next <= now:
                self._hb_next = now + period
            self.transmit(0x700 + self.node_id, bytes((nmt.STATE_BYTE[self.nmt_state],)))
        if self._hb_consumer is not None and not self._hb_lost and now - self._hb_seen > self._hb_consumer[1]:
            self._heartbeat_lost()
        if self._emcy_queue:
            self._flush_emcy(now)
        if self.sdo.state:
            self.sdo.tick(now)
        if self.nmt_state == nmt.OPERATIONAL:
            for p in self._event_tpdos:
                if not p.pending:
                    if now >= p.deadline:
                        p.pending = True
                    elif self._pack(p) != p.last_data:                  # change of state
                        p.pending = True
                if p.pending:
                    self._try_event_tpdo(p, now)

    # ---- TPDOs ----

    def send_sync_tpdos(self, counter: int | None = None) -> None:
        """On SYNC, after the application updated the values: send the synchronous TPDOs due now."""
        if self.nmt_state != nmt.OPERATIONAL:
            return
        values = self.values
        for p in self._sync_tpdos:
            if p.sync_start and not p.started:
                if counter is None or counter != p.sync_start:
                    continue
                p.started = True
            tt = p.trans_type
            if tt == 0:
                data = self._pack(p)
                if p.flagged or data != p.last_data:
                    p.flagged = False
                    p.last_data = data
                    self.transmit(p.cob_id, data)
                continue
            p.count += 1
            if p.count >= tt:
                p.count = 0
                try:
                    data = p.layout.pack(values)
                except Exception:
                    data = self._pack(p)
                self.transmit(p.cob_id, data)

    def tpdo_event(self, pdo: int | None = None) -> None:
        """The application says the data of an event-driven TPDO (or of all, pdo=None) changed; type 0
        TPDOs are sent at the next SYNC, types 254/255 now or when their inhibit time has passed."""
        if self.nmt_state != nmt.OPERATIONAL:
            return
        now = None
        for p in self.tpdos:
            if not p.valid or (pdo is not None and p.number != pdo):
                continue
            if p.trans_type == 0:
                p.flagged = True
            elif p.event_driven:
                p.pending = True
                if now is None:
                    now = self.clock()
                self._try_event_tpdo(p, now)

    def _try_event_tpdo(self, p: pdos.Pdo, now: float) -> None:
        if now - p.last_tx < p.inhibit:
            return
        data = self._pack(p)
        p.pending = False
        p.last_tx = now
        p.last_data = data
        if p.event_timer:
            p.deadline = now + p.event_timer
        self.transmit(p.cob_id, data)

    def _pack(self, p: pdos.Pdo) -> bytes:
        try:
            return p.layout.pack(self.values)
        except Exception:
            for key in p.layout.keys:
                e = self.od.entries[key]
                try:
                    e.encode(self.values[key])
                except OdError as exc:
                    raise OdError(f"node {self.node_id} {p.name}: {exc}") from None
            raise

    # ---- EMCY ----

    def emcy(self, code: int, manufacturer: bytes = b"", register_bits: int | None = None) -> None:
        """Report an error: sets 0x1001, records it newest-first in 0x1003, sends the EMCY frame (0x1014,
        after the 0x1015 inhibit time) in PRE-OPERATIONAL and OPERATIONAL."""
        bits = em.register_bits_for(code) if register_bits is None else register_bits | em.GENERIC
        reg = (self.values.get((0x1001, 0), 0) | bits) & 0xFF
        self.values[(0x1001, 0)] = reg
        self._history_push(code)
        self._queue_emcy(em.encode(code, reg, manufacturer))

    def emcy_clear(self) -> None:
        """All errors gone: 0x1001 cleared and the "error reset / no error" EMCY (0x0000) sent."""
        self.values[(0x1001, 0)] = 0
        self._queue_emcy(em.encode(em.NO_ERROR, 0, b""))

    def _history_push(self, code: int) -> None:
        v = self.values
        depth = max(s for s in self.od.objects[0x1003].subs)
        for s in range(depth, 1, -1):
            v[(0x1003, s)] = v[(0x1003, s - 1)]
        v[(0x1003, 1)] = code & 0xFFFF
        v[(0x1003, 0)] = min(v[(0x1003, 0)] + 1, depth)

    def _queue_emcy(self, frame: bytes) -> None:
        cob = self.values.get((0x1014, 0), 0x80 + self.node_id)
        if cob & _INVALID or self.nmt_state not in (nmt.PRE_OPERATIONAL, nmt.OPERATIONAL):
            return
        self._emcy_queue.append(frame)
        self._flush_emcy(self.clock())

    def _flush_emcy(self, now: float) -> None:
        inhibit = self.values.get((0x1015, 0), 0) * 1e-4
        cob = self.values.get((0x1014, 0), 0x80 + self.node_id) & 0x7FF
        while self._emcy_queue and now - self._emcy_last >= inhibit:
            self._emcy_last = now
            self.transmit(cob, self._emcy_queue.pop(0))
            if inhibit:
                break

    # ---- SDO access (called by the SDO server) ----

    def _send_sdo(self, data: bytes) -> None:
        self.transmit(self._sdo_tx, data)

    def _entry(self, index: int, sub: int):
        e = self.od.entries.get((index, sub))
        if e is None:
            raise SdoAbort(ab.NO_SUBINDEX if index in self.od.objects else ab.NO_OBJECT)
        return e

    def sdo_upload(self, index: int, sub: int) -> bytes:
        key = (index, sub)
        e = self.od.entries.get(key)
        if e is None:
            raise SdoAbort(ab.NO_SUBINDEX if index in self.od.objects else ab.NO_OBJECT)
        if e.access == "wo":
            raise SdoAbort(ab.READ_WRITE_ONLY)
        fn = self.on_read.get(key)
        value = fn() if fn is not None else self.values[key]
        return e.encode(value)

    def sdo_check_download(self, index: int, sub: int, size: int | None) -> None:
        e = self._entry(index, sub)
        if not e.writable:
            raise SdoAbort(ab.WRITE_READ_ONLY)
        if size is not None and e.size is not None:
            n = e.size // 8
            if size > n:
                raise SdoAbort(ab.LENGTH_TOO_HIGH)
            if size < n:
                raise SdoAbort(ab.LENGTH_TOO_LOW)

    def sdo_download(self, index: int, sub: int, data: bytes, exact: bool = True) -> None:
        key = (index, sub)
        e = self._entry(index, sub)
        if not e.writable:
            raise SdoAbort(ab.WRITE_READ_ONLY)
        if e.size is not None:
            n = e.size // 8
            if len(data) > n:
                if exact:
                    raise SdoAbort(ab.LENGTH_TOO_HIGH)
                data = data[:n]       # expedited without size: 4 bytes carry a shorter object
            elif len(data) < n:
                raise SdoAbort(ab.LENGTH_TOO_LOW)
        value = e.decode(data)
        if e.data_type in FLOAT_TYPES and math.isnan(value):
            raise SdoAbort(ab.INVALID_VALUE)
        if e.low is not None and value < e.low:
            raise SdoAbort(ab.VALUE_TOO_LOW)
        if e.high is not None and value > e.high:
            raise SdoAbort(ab.VALUE_TOO_HIGH)
        keep = self._check_comm_write(index, sub, value) if index < 0x2000 else True
        fn = self.on_write.get(key)
        if fn is not None:
            fn(value)
        if keep:
            self.values[key] = value
            if index < 0x2000:
                self._after_comm_write(index, sub)

    def _check_comm_write(self, index: int, sub: int, value) -> bool:
        """Refuse what CiA 301 forbids for communication objects; False for commands (0x1010/0x1011)
        whose written value is not kept."""
        if 0x1400 <= index <= 0x1A03 and pdos.pdo_of(index):
            pdos.check_write(self.od, self.values, index, sub, value)
        elif index == 0x1003:
            if value != 0:
                raise SdoAbort(ab.INVALID_VALUE, "0x1003:00 accepts only 0 (clear the history)")
        elif index == 0x1016:
            node = value >> 16 & 0xFF
            if value >> 24 or node > 127 or node == self.node_id:
                raise SdoAbort(ab.INVALID_VALUE, f"0x1016:01: producer node {node} is not another node 1..127")
        elif index == 0x1005:
            if value & 0x60000000:
                raise SdoAbort(ab.INVALID_VALUE, "this device consumes SYNC only, 11-bit COB-IDs")
        elif index == 0x1014:
            cur = self.values[(0x1014, 0)]
            if value & 0x20000000:
                raise SdoAbort(ab.INVALID_VALUE, "29-bit COB-IDs are not supported")
            if not cur & _INVALID and not value & _INVALID and (cur ^ value) & 0x7FF:
                raise SdoAbort(ab.INVALID_VALUE, "EMCY COB-ID changed while valid (set bit 31 first)")
        elif index in (0x1010, 0x1011):
            self._store_restore(index, sub, value)
            return False
        return True

    def _after_comm_write(self, index: int, sub: int) -> None:
        if index == 0x1003:
            for s in self.od.objects[0x1003].subs:
                if s:
                    self.values[(0x1003, s)] = 0
        elif index == 0x1017:
            self._schedule_heartbeat(self.clock())
        elif index == 0x1016:
            self._configure_heartbeat_consumer()
            if self.on_routes_changed:
                self.on_routes_changed(self)
        elif index == 0x1005:
            if self.on_routes_changed:
                self.on_routes_changed(self)
        else:
            which = pdos.pdo_of(index)
            if which is None:
                return
            kind, _, number = which
            p = (self.rpdos if kind == "rx" else self.tpdos)[number - 1]
            old_cob, old_valid = p.cob_id, p.valid
            try:
                pdos.compile_pdo(self.od, self.values, kind, number, p)
            except pdos.PdoConfigError:
                # sub 0 = 0 or entries being written: the PDO is invalid meanwhile, its layout empty
                p.layout = pdos.PdoLayout([])
            self._index_pdos()
            if kind == "rx" and (p.cob_id, p.valid) != (old_cob, old_valid) and self.on_routes_changed:
                self.on_routes_changed(self)
            if p.valid and p.event_driven and self.nmt_state == nmt.OPERATIONAL:
                p.pending = True

    def _store_restore(self, index: int, sub: int, value: int) -> None:
        groups = SUB_GROUPS.get(sub)
        if groups is None:
            raise SdoAbort(ab.NO_SUBINDEX)
        if value != (SAVE if index == 0x1010 else LOAD):
            raise SdoAbort(ab.CANNOT_STORE, f"0x{index:04X}:{sub:02X} needs the signature "
                                            f"{'save' if index == 0x1010 else 'load'}")
        if self.storage is None:
            raise SdoAbort(ab.CANNOT_STORE, "this node has no parameter storage")
        try:
            if index == 0x1010:
                self.storage.store(groups, self.values)
            else:
                self.storage.clear(groups)
        except ValueError as exc:
            log.error("node %d: %s", self.node_id, exc)
            raise SdoAbort(ab.HARDWARE_ERROR, str(exc)) from None
