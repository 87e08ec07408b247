"""The CANopen master: boot-up, configuration by SDO, NMT, SYNC, CiA-402 enabling, cyclic streaming, watchdogs.

One bus instance, no threads. The master owns its receive path: every frame it sends or receives passes its
``tap`` (the recorder; ``tap_many`` takes a list of received frames in one call, where given) and is dispatched here — SDO responses to the SDO clients, TPDOs to the axes, heartbeats to
the heartbeat watch, EMCYs to the fault handling.

Two ways of pacing the cycle (DESIGN.md §2):
- lockstep: the next SYNC goes out as soon as the last cycle's TPDOs are in; time is simulated, ``cycle`` per
  SYNC. A plant in the same process is pumped cooperatively (``pump``); elsewhere the master waits for it (with
  a wall-clock bound, ``tpdo_timeout``).
- real time: SYNC paced by the wall clock, its jitter measured; a TPDO not in by the deadline is a miss.

A drive fault (EMCY or statusword), a lost heartbeat or missing TPDOs stop every axis by quick stop; the
reason is kept in ``stop_reason`` and the cycle goes on until the axes are at rest.
"""
from __future__ import annotations

import math
import struct
import time
from dataclasses import dataclass, field

import can
import numpy as np

from gateway.bus import WALL_CLOCK, BusSpecError, FrameSender, open_bus
from gateway.busload import compute as bus_load
from gateway.pdo_layout import LAYOUTS, Layout
from gateway.protocol import emcy, nmt
from gateway.protocol.cia402 import CW_FAULT_RESET, Mode, State, decode_state
from gateway.protocol.pdo import pack_entry
from gateway.sdo_client import SdoAbortedError, SdoClient, SdoError, SdoTimeoutError

DEVICE_TYPE_402_SERVO = 0x00020192
SYNC_COB_ID = 0x080
RPDO_BASE = (0x200, 0x300, 0x400, 0x500)
TPDO_BASE = (0x180, 0x280, 0x380, 0x480)
CW_QUICK_STOP = 0x0B        # enable operation with bit 2 cleared: the quick stop command from OPERATION ENABLED
# for the per-cycle code: ``State.X`` is a metaclass lookup (~90 ns) each time
_FAULT_STATES = (State.FAULT, State.FAULT_REACTION_ACTIVE)
_STATE_OF: dict[int, State] = {}     # decode_state memo: a statusword's state (pure, 16-bit keys)


class MasterError(RuntimeError):
    """The master cannot go on; the message is one line naming the node and what stuck where."""


@dataclass(frozen=True)
class MasterConfig:
    nodes: tuple[int, ...] = (1, 2, 3, 4, 5, 6)
    mode: Mode = Mode.CYCLIC_SYNC_POSITION
    cycle: float = 1e-3                 # s, communication cycle period (0x1006)
    realtime: bool = False              # SYNC paced by the wall clock (else lockstep)
    heartbeat_period: float = 0.1       # s, what the drives are configured to produce (0x1017)
    heartbeat_timeout: float = 0.35     # s, consumer time: no heartbeat for this long → stop
    boot_timeout: float = 5.0           # s (wall), for every expected boot-up after NMT reset
    sdo_timeout: float = 0.5            # s (wall), per SDO response
    state_timeout: float = 1.0          # s (simulated/cycle time), per CiA-402 enabling step
    stop_timeout: float = 3.0           # s (cycle time), for the axes to come to rest after a quick stop
    tpdo_timeout: float = 1.0           # s (wall), lockstep: a cycle's TPDOs not in by then → stop
    deadline: float = 0.8               # real time: fraction of the cycle by which TPDOs must be in
    missed_limit: int = 10              # real time: consecutive cycles with a TPDO missing → stop (10 ms at 1 ms,
                                        # the order of a drive's own SYNC-loss watchdog)
    bitrate: int = 1_000_000            # bit/s the configuration is checked against
    check_identity: bool = True         # device type and vendor/product against the EDS
    peripherals: tuple[int, ...] = ()   # other nodes (a seam sensor): booted and started, not driven

    def __post_init__(self):
        if not self.nodes:
            raise MasterError("the master needs at least one node")
        for n in self.nodes:
            if not 1 <= n <= 127:
                raise MasterError(f"node id {n} is outside 1..127")
        us = self.cycle * 1e6
        if not self.cycle > 0 or abs(us - round(us)) > 1e-6:
            raise MasterError(f"cycle {self.cycle!r} s must be a positive whole number of microseconds")
        if self.mode not in LAYOUTS:
            raise MasterError(f"mode {Mode(self.mode).name} is not a cyclic mode the master streams (CSP, CSV, CST)")


@dataclass
class Axis:
    """The master's view of one drive: its scaling (read at boot) and the last feedback and command."""
    node: int
    increments_per_rad: float = 1.0     # link rad → wire increments
    torque_per_mille: float = 1.0       # N·m (link side) per ‰ of rated motor torque
    statusword: int = 0
    state: State = State.NOT_READY_TO_SWITCH_ON
    position: int = 0                   # increments, last TPDO
    torque: int = 0                     # ‰
    seen: bool = False                  # a TPDO arrived this cycle
    rx_time: float = 0.0                # its timestamp
    controlword: int = 0
    target: int = 0                     # increments
    torque_offset: int = 0              # ‰
    velocity: float = 0.0               # rad/s, estimated from positions
    q_prev: float | None = None         # rad, last cycle's position (for the estimate)
    last_heartbeat: float = math.nan
    nmt_state: str = ""
    lost: bool = False                  # stopped answering: not waited for any more
    emcy: list = field(default_factory=list)


@dataclass(slots=True)
class Feedback:
    """One cycle's feedback, link side, in the order of ``MasterConfig.nodes``."""
    t: float
    position: np.ndarray      # rad (encoder / gear: deflection of the gear is not seen by a motor encoder)
    velocity: np.ndarray      # rad/s, estimated
    torque: np.ndarray        # N·m, link side (motor torque actual × gear)
    statusword: list
    states: list
    late: int                 # TPDOs after the deadline (or missing) this cycle; on a wire model also the set-points
                              # (RPDOs) that reached the wire only after the SYNC they were meant for


@dataclass
class CycleStats:
    cycles: int = 0
    late_frames: int = 0
    missed_cycles: int = 0
    jitter: list = field(default_factory=list)   # real time: SYNC send time − ideal, s
    cycle_compute: list = field(default_factory=list)   # s of the master's own work per cycle (wall)


class Master:
    """A CANopen master on one bus. Use as a context manager, or call ``close()``."""

    def __init__(self, bus, config: MasterConfig | None = None, *, od=None, robot=None, pump=None, tap=None,
                 tap_many=None, log=None):
        self.config = config or MasterConfig()
        self._owns_bus = not hasattr(bus, "send")
        try:
            self.bus = open_bus(bus, wire_clock="wall" if self.config.realtime else "sim") if self._owns_bus else bus
        except BusSpecError as exc:
            raise MasterError(str(exc)) from None
        from drives import SERVO_EDS
        from drives.od import OdModel
        self.od = od or OdModel.from_eds(SERVO_EDS)
        self.robot = robot
        self.pump = pump
        self.tap = tap
        self.tap_many = tap_many if tap is not None else None    # tap_many(msgs, rx): tap of each, in order
        self.log = log or (lambda text: None)
        self.axes = {n: Axis(n) for n in self.config.nodes}
        self._order = [self.axes[n] for n in self.config.nodes]
        self.layout: Layout = LAYOUTS[self.config.mode]
        self._rx_struct = self.layout.rpdos[0].struct()
        self._tx_struct = self.layout.tpdos[0].struct()
        self._tpdo_cob = {TPDO_BASE[0] + n: self.axes[n] for n in self.config.nodes}
        self._rpdo_cob = {n: RPDO_BASE[0] + n for n in self.config.nodes}
        self._rpdo_of = [(a, self._rpdo_cob[a.node]) for a in self._order]
        self._torque_mode = self.config.mode == Mode.CYCLIC_SYNC_TORQUE
        self._sdo_rx: dict[int, list[bytes]] = {0x580 + n: [] for n in range(1, 128)}
        self._sdo: dict[int, SdoClient] = {}
        self._listeners: dict[int, object] = {}
        self.peripheral_boot: dict[int, bool] = {n: False for n in self.config.peripherals}
        self.t = 0.0                       # s: simulated time in lockstep (cycles × period), wall in real time
        self.cycles = 0
        self.stats = CycleStats()
        self.stop_reason: str | None = None
        self.stopping = False
        self.events: list[tuple[float, str]] = []
        self.cyclic = False
        self._t0_wall = 0.0
        self._last_rx = 0.0
        self._missed_run = 0
        self._wired = hasattr(self.bus, "advance")
        self._missed_sync = 0
        self._pending = None               # (compute s, deadline): a cycle out, its feedback not yet in
        self._compute = 0.0                # s spent on set-points since the last SYNC (the cycle's compute time)
        self._tx = FrameSender(self.bus)
        # the in-process virtual bus hands over what it holds in one call (no receive filters are set here)
        self._take_all = getattr(self.bus, "take_all", None)
        self.bus_load = bus_load(self.layout, len(self.config.nodes), self.config.cycle, self.config.bitrate,
                                 self.config.heartbeat_period)

    # ---- life cycle ---------------------------------------------------------------------------------------
    def __enter__(self) -> "Master":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        if self._owns_bus and self.bus is not None:
            self.bus.shutdown()
        self.bus = None

    # ---- frames -------------------------------------------------------------------------------------------
    def send(self, cob_id: int, data: bytes, timestamp: float | None = None) -> None:
        msg = self._tx.send(cob_id, data, time.time() if timestamp is None else timestamp)
        if self.tap is not None:        # it formats the frame at once: the reused Message is safe to hand over
            self.tap(msg, False)

    def _receive(self, timeout: float) -> can.Message | None:
        if self.pump is not None:
            self.pump()
            msg = self.bus.recv(0.0)
            if msg is None and timeout > 0:
                # the peer is in this process: give it the bus again rather than block
                end = time.monotonic() + timeout
                while msg is None and time.monotonic() < end:
                    self.pump()
                    msg = self.bus.recv(0.0)
                    if msg is None:
                        time.sleep(0)
        else:
            msg = self.bus.recv(timeout)
        if msg is not None:
            self._received(msg)
        return msg

    def _drain(self) -> None:
        """Handle every frame already received, without pumping or waiting.

        What _received does, with the cycle's TPDOs handled inline (most frames of a cycle are)."""
        take = self._take_all
        if take is None:
            recv, received = self.bus.recv, self._received
            while (msg := recv(0.0)) is not None:
                received(msg)
            return
        tap, tap_many = self.tap, self.tap_many
        restamp = self.cyclic and not self.config.realtime
        tpdo_axis = self._tpdo_cob.get
        tpdo, dispatch = self._tpdo, self._dispatch
        while batch := take():
            if tap_many is not None:
                # nothing dispatched sends a frame, so the batch is recorded first, then handled
                if restamp:
                    for msg in batch:
                        if msg.timestamp > WALL_CLOCK:
                            msg.timestamp = self.t
                tap_many(batch, True)
            for msg in batch:
                if tap is not None and tap_many is None:
                    if restamp and msg.timestamp > WALL_CLOCK:
                        msg.timestamp = self.t
                    tap(msg, True)
                axis = tpdo_axis(msg.arbitration_id)
                if axis is not None and not (msg.is_error_frame or msg.is_remote_frame or msg.is_extended_id):
                    tpdo(axis, msg)
                else:
                    dispatch(msg)

    def _received(self, msg: can.Message) -> None:
        """A frame in: to the recorder, then to whom it concerns."""
        if self.tap is not None:
            if self.cyclic and not self.config.realtime and msg.timestamp > WALL_CLOCK:
                # lockstep on a real interface: the kernel stamps what arrives with the wall clock; the run's
                # clock is the cycle's (the frames of this cycle answer its SYNC), so the record has one time axis
                msg.timestamp = self.t
            self.tap(msg, True)
        self._dispatch(msg)

    def _dispatch(self, msg: can.Message) -> None:
        if msg.is_error_frame or msg.is_remote_frame or msg.is_extended_id:
            return
        cob = msg.arbitration_id
        axis = self._tpdo_cob.get(cob)
        if axis is not None:
            self._tpdo(axis, msg)
            return
        box = self._sdo_rx.get(cob)
        if box is not None:
            box.append(bytes(msg.data))
            return
        listener = self._listeners.get(cob)
        if listener is not None:
            listener(msg)
            return
        node = cob & 0x7F
        if cob & 0x780 == 0x700 and node in self.peripheral_boot:
            if msg.data[:1] == b"\x00":
                self.peripheral_boot[node] = True
            return
        if cob & 0x780 == 0x700 and node in self.axes:
            self._heartbeat(self.axes[node], msg.data)
        elif cob & 0x780 == 0x080 and node in self.axes and cob != SYNC_COB_ID:
            self._emcy(self.axes[node], msg.data)

    def _tpdo(self, axis: Axis, msg: can.Message) -> None:
        try:
            sw, pos, torque = self._tx_struct.unpack(msg.data)
        except struct.error:
            self._event(f"node {axis.node}: TPDO1 of {len(msg.data)} bytes does not match the configured map")
            return
        axis.statusword, axis.position, axis.torque = sw, pos, torque
        state = _STATE_OF.get(sw)
        if state is None:
            state = _STATE_OF[sw] = decode_state(sw)
        axis.state = state
        axis.seen = True
        stamp = axis.rx_time = msg.timestamp
        if stamp > self._last_rx:
            self._last_rx = stamp

    def _heartbeat(self, axis: Axis, data: bytes) -> None:
        try:
            state = nmt.parse_heartbeat(bytes(data))
        except nmt.NmtError:
            return
        axis.nmt_state = "BOOT-UP" if data[0] == 0 else state
        axis.last_heartbeat = self._now()

    def _emcy(self, axis: Axis, data: bytes) -> None:
        try:
            frame = emcy.decode(bytes(data))
        except emcy.EmcyError:
            return
        axis.emcy.append((self._now(), frame.code))
        if frame.code == emcy.NO_ERROR:
            self._event(f"node {axis.node}: EMCY 0x0000 error reset")
            return
        self._event(f"node {axis.node}: EMCY 0x{frame.code:04X} {frame.name}")
        if self.cyclic:
            self.request_stop(f"node {axis.node} EMCY 0x{frame.code:04X} {frame.name}")

    def _now(self) -> float:
        return self.t if self.cyclic and not self.config.realtime else time.monotonic() - self._t0_wall

    def _event(self, text: str) -> None:
        self.events.append((self._now(), text))
        self.log(text)

    def listen(self, cob_id: int, fn) -> None:
        """Hand every received frame with this COB-ID to ``fn(msg)`` (a peripheral's TPDOs, e.g. seam frames)."""
        self._listeners[cob_id] = fn

    # ---- SDO ----------------------------------------------------------------------------------------------
    def sdo(self, node: int) -> SdoClient:
        """An SDO client to ``node`` (expedited, segmented and block) sharing the master's receive path."""
        client = self._sdo.get(node)
        if client is None:
            client = self._sdo[node] = SdoClient(_MasterIO(self), node, timeout=self.config.sdo_timeout, od=self.od)
        return client

    def _sdo_do(self, node: int, what: str, fn):
        try:
            return fn()
        except SdoAbortedError as exc:
            raise MasterError(f"node {node}: {what}: {exc}") from None
        except SdoTimeoutError:
            raise MasterError(f"node {node}: {what}: no SDO answer within {self.config.sdo_timeout:g} s") from None
        except SdoError as exc:
            raise MasterError(f"node {node}: {what}: {exc}") from None

    # ---- NMT ----------------------------------------------------------------------------------------------
    def nmt(self, command: int, node: int = 0) -> None:
        self.send(nmt.NMT_COB_ID, nmt.command_frame(command, node))

    # ---- boot ---------------------------------------------------------------------------------------------
    def boot(self) -> None:
        """NMT reset, every boot-up, device checks, scaling read, configuration: the nodes end PRE-OPERATIONAL."""
        self._t0_wall = time.monotonic()
        for axis in self._order:
            axis.nmt_state = ""
        for n in self.peripheral_boot:
            self.peripheral_boot[n] = False
        # reset the nodes this master runs, not every node on the bus (a commissioning session shares it)
        for node in list(self.config.nodes) + list(self.config.peripherals):
            self.nmt(nmt.RESET_NODE, node)
        end = time.monotonic() + self.config.boot_timeout

        def waiting():
            return [a.node for a in self._order if a.nmt_state != "BOOT-UP"] + \
                [n for n, up in self.peripheral_boot.items() if not up]
        while time.monotonic() < end and waiting():
            self._receive(0.01)
        missing = waiting()
        if missing:
            names = ", ".join(str(n) for n in missing)
            raise MasterError(f"no boot-up from node{'s' if len(missing) > 1 else ''} {names} within "
                              f"{self.config.boot_timeout:g} s of NMT reset")
        for axis in self._order:
            self._check_device(axis)
            self._read_scaling(axis)
            self._configure(axis)
        if not self.bus_load.fits:
            self.log(f"warning: {len(self._order)} axes at {self.config.cycle * 1e3:g} ms need "
                     f"{self.bus_load.load_worst:.0%} of a {self.config.bitrate / 1e3:g} kbit/s bus in the worst case: "
                     f"this does not fit a real bus (see `hil busload`)")

    def _check_device(self, axis: Axis) -> None:
        sdo = self.sdo(axis.node)
        dtype = self._sdo_do(axis.node, "reading device type 0x1000", lambda: sdo.read(0x1000, 0))
        if self.config.check_identity and dtype != DEVICE_TYPE_402_SERVO:
            raise MasterError(f"node {axis.node}: device type 0x{dtype:08X} is not a CiA-402 servo drive "
                              f"(0x{DEVICE_TYPE_402_SERVO:08X})")
        if self.config.check_identity:
            for sub, what in ((1, "vendor id"), (2, "product code")):
                want = self.od.entry(0x1018, sub).default
                got = self._sdo_do(axis.node, f"reading the {what} 0x1018:{sub}", lambda: sdo.read(0x1018, sub))
                if want is not None and got != want:
                    raise MasterError(f"node {axis.node}: {what} 0x{got:08X} is not the configured 0x{want:08X}")

    def _read_scaling(self, axis: Axis) -> None:
        sdo = self.sdo(axis.node)
        read = lambda i, s: self._sdo_do(axis.node, f"reading 0x{i:04X}:{s}", lambda: sdo.read(i, s))
        inc, revs = read(0x608F, 1), read(0x608F, 2)
        gear_m, gear_s = read(0x6091, 1), read(0x6091, 2)
        rated = read(0x6076, 0) * 1e-3
        gear = gear_m / gear_s
        axis.increments_per_rad = inc / revs * gear / (2 * math.pi)
        axis.torque_per_mille = rated * 1e-3 * gear
        if self.robot is not None:
            j = axis.node - 1                 # node n drives joint n, as the plant maps them
            if 0 <= j < self.robot.n:
                d = self.robot.drives[j]
                if abs(d.gear_ratio - gear) > 1e-9 or d.encoder_increments != inc / revs:
                    raise MasterError(
                        f"node {axis.node}: the drive says {inc / revs:g} increments/rev and gear {gear:g}:1, "
                        f"{self.robot.name} joint {j + 1} has {d.encoder_increments} and {d.gear_ratio:g}:1")

    def _configure(self, axis: Axis) -> None:
        """PDO maps (disable, remap, enable), transmission types, cycle, interpolation period, heartbeat, mode."""
        n = axis.node
        sdo = self.sdo(n)

        def w(index, sub, value, what):
            self._sdo_do(n, f"writing {what} (0x{index:04X}:{sub})", lambda: sdo.write(index, sub, value))

        for kind, maps, comm, mapping, base in (("RPDO", self.layout.rpdos, 0x1400, 0x1600, RPDO_BASE),
                                                ("TPDO", self.layout.tpdos, 0x1800, 0x1A00, TPDO_BASE)):
            for number in range(1, 5):
                pdo = next((p for p in maps if p.number == number), None)
                cob = base[number - 1] + n
                w(comm + number - 1, 1, cob | 0x80000000 | (0x40000000 if kind == "TPDO" else 0),
                  f"{kind}{number} COB-ID (disable)")
                if pdo is None:
                    continue
                w(mapping + number - 1, 0, 0, f"{kind}{number} mapping count")
                for k, (index, sub, bits) in enumerate(pdo.entries, start=1):
                    w(mapping + number - 1, k, pack_entry(index, sub, bits), f"{kind}{number} mapping entry {k}")
                w(mapping + number - 1, 0, len(pdo.entries), f"{kind}{number} mapping count")
                w(comm + number - 1, 2, pdo.transmission_type, f"{kind}{number} transmission type")
                w(comm + number - 1, 1, cob | (0x40000000 if kind == "TPDO" else 0), f"{kind}{number} COB-ID (enable)")
        us = int(round(self.config.cycle * 1e6))
        w(0x1006, 0, us, "communication cycle period")
        # interpolation period as value × 10^index s: microseconds fit the 8-bit value only for short cycles
        value, index = _interpolation_period(us)
        w(0x60C2, 1, value, "interpolation time period")
        w(0x60C2, 2, index, "interpolation time index")
        w(0x1017, 0, int(round(self.config.heartbeat_period * 1e3)), "heartbeat producer time")
        w(0x6060, 0, int(self.config.mode), "modes of operation")

    # ---- cyclic -------------------------------------------------------------------------------------------
    def start(self) -> None:
        """NMT start, then the cyclic exchange begins: positions read, targets held where the axes are."""
        self.nmt(nmt.START)
        self.cyclic = True
        self.t = 0.0
        self._t0_wall = time.monotonic()
        for axis in self._order:
            axis.last_heartbeat = self.t
            axis.seen = False
        # a first SYNC with no set-points: the answers give the positions to hold
        self._exchange(send_rpdos=False)
        if self.config.realtime:
            # a drive just started may answer its first SYNC late (a forked plant's first cycle copies its
            # memory): wait for it as in lockstep; the cycles of the program have their deadline
            end = time.monotonic() + self.config.tpdo_timeout
            while not all(a.seen for a in self._order) and time.monotonic() < end:
                self._receive(0.01)
            self.stats.missed_cycles = self._missed_run = 0
        for axis in self._order:
            if not axis.seen:
                raise MasterError(f"node {axis.node}: no TPDO1 after the first SYNC (is it OPERATIONAL?)")
            axis.target = axis.position if self.config.mode == Mode.CYCLIC_SYNC_POSITION else 0
            axis.controlword = 0x00 if axis.state in (State.FAULT, State.FAULT_REACTION_ACTIVE) else 0x06 \
                if axis.state is State.SWITCH_ON_DISABLED else axis.controlword

    def enable(self, hold_torque=None) -> Feedback:
        """CiA-402 enabling from whatever state each drive is in (fault reset included), targets held at the
        actual positions; returns once every axis is OPERATION ENABLED.

        ``hold_torque``: link N·m per axis sent as torque offset while enabling (the gravity torque), so an axis
        holds its load the moment its brake opens instead of sagging until its integral has found it."""
        if hold_torque is not None:
            for k, a in enumerate(self._order):
                a.torque_offset = _clamp16(hold_torque[k] / a.torque_per_mille)
        deadline_per_step = self.config.state_timeout
        since = {a.node: (self.t, a.state) for a in self._order}
        fb = None
        for _ in range(int(20 * deadline_per_step / self.config.cycle) + 10):
            done = True
            for a in self._order:
                if a.state is not since[a.node][1]:
                    since[a.node] = (self.t, a.state)
                if a.state is not State.OPERATION_ENABLED:
                    done = False
                    # hold: the position in CSP, zero speed or torque in CSV/CST
                    a.target = a.position if self.config.mode == Mode.CYCLIC_SYNC_POSITION else 0
                    a.controlword = _next_controlword(a.state, a.controlword)
                    if self.t - since[a.node][0] > deadline_per_step:
                        raise MasterError(f"node {a.node} stuck in {a.state} after controlword "
                                          f"0x{a.controlword:02X} for {deadline_per_step:g} s "
                                          f"(statusword 0x{a.statusword:04X})")
                else:
                    a.controlword = 0x0F
            if done:
                return fb
            fb = self._exchange()
            if self.stop_reason:
                raise MasterError(f"enabling stopped: {self.stop_reason}")
        raise MasterError("enabling did not finish")

    def cycle(self, targets=None, torque_ff=None, *, raw=None) -> Feedback:
        """One cycle: set-points out (RPDO, then SYNC), feedback in (TPDO).

        ``targets``: link positions (rad, CSP), velocities (rad/s, CSV) or torques (N·m, CST), in the order of the
        nodes; None holds. ``torque_ff``: link N·m added by the drives (0x60B2). ``raw``: increments/‰ as sent.
        While a stop is in progress the drives get quick stop and the targets are ignored.
        """
        self.cycle_out(targets, torque_ff, raw=raw)
        return self.cycle_in()

    def cycle_out(self, targets=None, torque_ff=None, *, raw=None) -> None:
        """The first half of ``cycle``: set-points out and SYNC (``cycle`` tells the arguments)."""
        self.send_setpoints(targets, torque_ff, raw=raw)
        self.send_sync()

    def send_setpoints(self, targets=None, torque_ff=None, *, raw=None) -> None:
        """The set-points (RPDOs) the drives take at the next SYNC, sent now (``cycle`` tells the arguments).

        A loop may send the next cycle's set-points as soon as it has them, before this cycle's feedback is in
        (``cycle_in``), as a master does that uses the whole cycle: the drives latch them at the next SYNC, and
        a stop the feedback calls for then reaches them one cycle later."""
        t_start = time.perf_counter()
        if targets is not None and not self.stopping:
            values = targets.tolist() if hasattr(targets, "tolist") else list(targets)
            if self._torque_mode:
                for a, x in zip(self._order, values):
                    a.target = _clamp16(x / a.torque_per_mille)
            else:
                for a, x in zip(self._order, values):
                    a.target = int(round(x * a.increments_per_rad))
        if raw is not None and not self.stopping:
            for k, a in enumerate(self._order):
                a.target = int(raw[k])
        if torque_ff is not None and not self.stopping:
            values = torque_ff.tolist() if hasattr(torque_ff, "tolist") else list(torque_ff)
            for a, x in zip(self._order, values):
                r = int(round(x / a.torque_per_mille))              # _clamp16, inline
                a.torque_offset = -32768 if r < -32768 else (32767 if r > 32767 else r)
        self._send_rpdos()
        self._compute += time.perf_counter() - t_start

    def send_sync(self) -> None:
        """SYNC: the drives take the set-points sent since the last one and answer (``cycle_in``)."""
        self._send_cycle(send_rpdos=False)

    def cycle_in(self) -> Feedback:
        """The second half of ``cycle``: this cycle's feedback (TPDO), once every drive's is in or its deadline
        passed. Between the two halves the caller may work (the next cycle's command) while the drives do theirs."""
        fb = self._finish_cycle()
        self._watch()
        return fb

    def _exchange(self, send_rpdos: bool = True) -> Feedback:
        self._send_cycle(send_rpdos)
        return self._finish_cycle()

    def _send_rpdos(self) -> None:
        if self.stopping:
            for a in self._order:
                a.controlword = CW_QUICK_STOP if a.state in (State.OPERATION_ENABLED,) else a.controlword
        # what self.send does per frame, in one loop
        stamp = self._last_rx if not self.config.realtime else None
        pack = self._rx_struct.pack
        tx, tap = self._tx.send, self.tap
        torque_mode = self._torque_mode
        for a, cob in self._rpdo_of:
            if torque_mode:
                data = pack(a.controlword, a.target)
            else:
                data = pack(a.controlword, a.target, a.torque_offset)
            msg = tx(cob, data, time.time() if stamp is None else stamp)
            if tap is not None:
                tap(msg, False)

    def _send_cycle(self, send_rpdos: bool = True) -> None:
        if self._pending is not None:
            raise MasterError("SYNC twice without cycle_in(): the last cycle's feedback was not taken")
        cfg = self.config
        T = cfg.cycle
        if send_rpdos:
            self.send_setpoints()                  # the targets as they are
        if cfg.realtime:
            ideal = self._t0_wall + (self.cycles + 1) * T
            _sleep_until(ideal)
        t_start = time.perf_counter()
        for a in self._order:
            a.seen = False
        self.cycles += 1
        if cfg.realtime:
            sent = time.monotonic()
            self.t = sent - self._t0_wall
            self.stats.jitter.append(sent - ideal)
            self.send(SYNC_COB_ID, b"")
            deadline_wall = ideal + cfg.deadline * T
        else:
            self.t = self.cycles * T
            self.send(SYNC_COB_ID, b"", self.t)
            deadline_wall = time.monotonic() + cfg.tpdo_timeout
        self._pending = (time.perf_counter() - t_start + self._compute, deadline_wall)
        self._compute = 0.0

    def _finish_cycle(self) -> Feedback:
        if self._pending is None:
            raise MasterError("cycle_in() without cycle_out()")
        compute, deadline_wall = self._pending
        self._pending = None
        cfg = self.config
        T = cfg.cycle
        late = self._collect(deadline_wall)
        t_collect = time.perf_counter()
        self.stats.cycles += 1
        self.stats.late_frames += late
        order = self._order
        pos = [a.position / a.increments_per_rad for a in order]
        vel = []
        for a, q in zip(order, pos):
            prev = a.q_prev
            a.velocity = v = (q - prev) / T if prev is not None else 0.0
            a.q_prev = q
            vel.append(v)
        torque = [a.torque * a.torque_per_mille for a in order]
        self.stats.cycle_compute.append(compute + (time.perf_counter() - t_collect))
        return Feedback(self.t, np.array(pos), np.array(vel), np.array(torque), [a.statusword for a in order],
                        [a.state for a in order], late)

    def _collect(self, deadline_wall: float) -> int:
        """Receive until every axis's TPDO of this cycle is in (or the deadline); returns how many are late."""
        order = self._order
        cfg = self.config
        if self._wired:
            # the wire decides what arrived by the cycle's end, in simulated time
            horizon = self.t + cfg.cycle if not cfg.realtime else None
            while True:
                if horizon is not None:
                    self.bus.advance(horizon)
                if self.pump is not None:
                    self.pump()
                got = False
                while (msg := self.bus.recv(0.0)) is not None:
                    got = True
                    self._received(msg)
                if all(a.seen for a in order) or not got:
                    if horizon is None and not all(a.seen for a in order) and time.monotonic() < deadline_wall:
                        continue
                    break
            late = 0
            for a in order:
                if not a.seen or (horizon is not None and a.rx_time > horizon):
                    late += 1
            # and the set-points that missed their SYNC on the wire (an overloaded bus starves low priorities)
            missed = self.bus.wire.missed_sync if hasattr(self.bus, "wire") else 0
            late += missed - self._missed_sync
            self._missed_sync = missed
            if cfg.realtime:
                self._missed(late)
            return late
        if self.pump is not None:
            # the plant is in this process: one pump answers the SYNC; then take everything it sent
            self.pump()
            self._drain()
        missing = [a.node for a in order if not a.seen and not a.lost]
        while missing:
            left = deadline_wall - time.monotonic()
            if left <= 0:
                break
            if self._receive(min(left, 0.05)) is not None:
                self._drain()            # what came with it (a plant in another process sends a cycle at once)
            missing = [a.node for a in order if not a.seen and not a.lost]
        if cfg.realtime:
            self._missed(len(missing))
        elif missing:
            names = ", ".join(str(n) for n in missing)
            for a in order:
                if a.node in missing:
                    a.lost = True
            self.request_stop(f"no TPDO from node{'s' if len(missing) > 1 else ''} {names} within "
                              f"{cfg.tpdo_timeout:g} s of SYNC {self.cycles}")
        # anything else already waiting (heartbeats, EMCY) is handled now, not a cycle late
        self._drain()
        return len(missing)

    def _missed(self, missing: int) -> None:
        if missing:
            self.stats.missed_cycles += 1
            self._missed_run += 1
            if self._missed_run >= self.config.missed_limit:
                self.request_stop(f"TPDOs missed their deadline ({self.config.deadline:.0%} of the cycle) "
                                  f"{self._missed_run} cycles in a row")
        else:
            self._missed_run = 0

    def _watch(self) -> None:
        """Heartbeats and drive states, once per cycle."""
        now = self._now()
        timeout = self.config.heartbeat_timeout
        for a in self._order:
            if a.lost:
                continue
            if now - a.last_heartbeat > timeout:
                self.request_stop(f"node {a.node} heartbeat lost (none for {(now - a.last_heartbeat) * 1e3:.0f} ms)")
                a.last_heartbeat = now            # report once per silence
            if a.state in _FAULT_STATES and not self.stopping:
                self.request_stop(f"node {a.node} in {a.state} (statusword 0x{a.statusword:04X})")

    # ---- stopping -----------------------------------------------------------------------------------------
    def request_stop(self, reason: str) -> None:
        """Quick stop every axis from the next cycle; the first reason is the one kept."""
        if self.stop_reason is None:
            self.stop_reason = reason
            self._event(f"stop: {reason}")
        self.stopping = True

    def at_rest(self) -> bool:
        """Every axis out of OPERATION ENABLED and not ramping: quick stop done, disabled or faulted."""
        for a in self._order:
            if a.lost:
                continue                      # nothing to know about a node that does not answer
            if a.state in (State.OPERATION_ENABLED, State.FAULT_REACTION_ACTIVE):
                return False
            if a.state is State.QUICK_STOP_ACTIVE and not a.statusword & 0x0400:
                return False
        return True

    def finish_stop(self) -> None:
        """Cycle until every axis is at rest after a stop (bounded by ``stop_timeout``)."""
        end = self.t + self.config.stop_timeout
        while not self.at_rest() and self.t < end:
            self._exchange()
            self._watch()
        if not self.at_rest():
            states = ", ".join(f"{a.node}: {a.state}" for a in self._order)
            raise MasterError(f"axes not at rest {self.config.stop_timeout:g} s after the stop ({states})")

    def disable(self) -> None:
        """Shutdown (0x06) for every axis, cycling until they are READY TO SWITCH ON or further down."""
        for a in self._order:
            if a.state not in (State.FAULT, State.FAULT_REACTION_ACTIVE):
                a.controlword = 0x06
        end = self.t + self.config.state_timeout
        while self.t < end and any(a.state in (State.OPERATION_ENABLED, State.SWITCHED_ON,
                                               State.QUICK_STOP_ACTIVE) for a in self._order):
            self._exchange()

    @property
    def feedback_positions(self) -> np.ndarray:
        return np.array([a.position / a.increments_per_rad for a in self._order])


class _MasterIO:
    """The SDO client's frame I/O through the master's receive path (FrameIO protocol of gateway.sdo_client)."""

    def __init__(self, master: Master):
        self.master = master

    def send(self, cob_id: int, data: bytes) -> None:
        self.master.send(cob_id, data)

    def recv(self, cob_id: int, timeout: float) -> bytes | None:
        box = self.master._sdo_rx.get(cob_id)
        end = time.monotonic() + timeout
        while True:
            if box:
                return box.pop(0)
            left = end - time.monotonic()
            if left <= 0:
                return None
            self.master._receive(min(left, 0.05))


def _next_controlword(state: State, current: int) -> int:
    """The controlword that moves a drive one step towards OPERATION ENABLED."""
    if state is State.FAULT:
        # fault reset is the rising edge of bit 7: alternate so a reset already seen is repeated
        return 0x00 if current & CW_FAULT_RESET else CW_FAULT_RESET
    if state is State.FAULT_REACTION_ACTIVE or state is State.NOT_READY_TO_SWITCH_ON:
        return 0x00
    if state is State.SWITCH_ON_DISABLED:
        return 0x06
    if state is State.READY_TO_SWITCH_ON:
        return 0x07
    if state is State.SWITCHED_ON:
        return 0x0F
    if state is State.QUICK_STOP_ACTIVE:
        return 0x00
    return 0x0F


def _interpolation_period(us: int) -> tuple[int, int]:
    """0x60C2 value and index (10^index s) for a period in µs."""
    for index in (-3, -4, -5, -6):
        value = us * 10 ** (-6 - index)
        if abs(value - round(value)) < 1e-9 and 1 <= round(value) <= 255:
            return int(round(value)), index
    return int(min(255, round(us / 1000))), -3


def _clamp16(x: float) -> int:
    r = int(round(x))
    return max(-32768, min(32767, r))


def _sleep_until(t_wall: float) -> None:
    """Sleep until a monotonic time: sleep to 0.3 ms before it, then yield in a loop for accuracy (yielding,
    not spinning: a thread that spins holds the GIL and a plant in the same process could not answer)."""
    while True:
        left = t_wall - time.monotonic()
        if left <= 0:
            return
        time.sleep(left - 0.0003 if left > 0.0003 else 0)
