"""A commissioning session on one drive, over SDO and PDO only, as it is done on a real one.

    result = Session("virtual:rig0", CommissionOptions(node=2, target_bandwidth=6.0, store=True)).run()

1. Boot the node through the master (NMT reset, device checks, its PDO configuration), then identify it:
   device type, identity, name, versions, factor group, drive-train data (0x2010). The factor group must be
   that of the robot's joint n: limits in increments would be wrong otherwise.
2. Limits from the robot description (``limits``), each written and read back.
3. TPDO2 mapped to velocity actual, torque actual and statusword, synchronous: the step tests read the
   drive's answer from TPDO1 + TPDO2 at every SYNC (``trace``), never from anything else.
4. Start, enable in CSP, check the axis holds where it is (a joint under gravity keeps its load: the brake
   opens only once the drive is enabled, and the first cycles show whether the loops hold it).
5. Velocity step in CSV, entered on the fly from CSP by remapping RPDO1 (target velocity instead of target
   position) and writing 0x6060: figures, frequency response, bandwidth, inertia (``analysis``).
   Position step in CSP. Both sized by ``plans`` and kept to one side of the start, away from the ends.
6. With a target bandwidth: a design on the identified two-mass model (``design``), gains written to
   0x2000..0x2002, the velocity step again; while the measurement misses the target by more than half the
   tolerance, the design corrected by the measured ratio (three attempts at most). Missed in the end (beyond
   the tolerance): the old gains go back, nothing is stored.
7. The axis returned to where it started, disabled; TPDO2 as the master left it; parameters stored
   (0x1010:01 "save") and a DCF written when asked.

Any failure stops the axis (quick stop through the master, then shutdown) before the error goes up; gains
changed by the session go back to what they were unless the session ended with them verified.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import can
import numpy as np

import robots as robots_pkg
from gateway.bus import BusSpec, BusSpecError
from gateway.commission import analysis as an
from gateway.commission import design as ds
from gateway.commission.errors import (CommissionError, DriveFault, MeasurementError, NodeRefused, NodeSilent,
                                       TuningFailed, UnsafeToTest, WrongNode)
from gateway.commission.identify import (CIA402_PROFILE, LOOP_OBJECTS, Identity, LoopSettings, read_identity,
                                         read_loop_settings)
from gateway.commission.limits import LimitSetting, check_drive_train, plan_limits
from gateway.commission.plans import (PositionStepPlan, VelocityStepPlan, plan_position_step, plan_velocity_step)
from gateway.commission.trace import TPDO2_ENTRIES, TpdoRecorder, Trace
from gateway.master import TPDO_BASE, Master, MasterConfig, MasterError
from gateway.protocol import abort as ab
from gateway.protocol import emcy
from gateway.protocol.cia402 import SW_INTERNAL_LIMIT, Mode
from gateway.protocol.pdo import pack_entry
from gateway.sdo_client import SdoAbortedError, SdoError, SdoTimeoutError

SAVE = 0x65766173                    # "save" for 0x1010
CSP, CSV = int(Mode.CYCLIC_SYNC_POSITION), int(Mode.CYCLIC_SYNC_VELOCITY)
TRAVEL_MAX = math.radians(5.0)       # rad of the link a velocity step may travel at most
HOLD_TIME = 0.05                     # s the axis must stay in its position window after enabling
HOLD_TIMEOUT = 2.0                   # s it may take to get there
HOLD_SAG_MAX = math.radians(0.5)     # rad of the link it may sag meanwhile
TPDO2 = 2


@dataclass(frozen=True)
class CommissionOptions:
    node: int
    robot: str = "weld6"
    target_bandwidth: float | None = None    # Hz, -3 dB of the velocity loop; None: measure only
    tolerance: float = 0.10                  # of the target, for the bandwidth after tuning
    store: bool = False                      # 0x1010:01 "save" at the end
    dcf: Path | None = None                  # a DCF of the commissioned node
    cycle: float = 1e-3                      # s, SYNC period of the tests
    fe_window: float = math.radians(1.0)     # rad of the link (0x6065)
    fe_timeout: float = 0.010                # s (0x6066)
    margin: float = math.radians(5.0)        # rad of the link kept from each end of the range
    torque_budget: float = 0.2               # of rated torque, for the step's kick
    sdo_timeout: float = 0.5                 # s per SDO answer

    def __post_init__(self):
        if not 1 <= self.node <= 127:
            raise CommissionError(f"node id {self.node} is outside 1..127")
        if self.target_bandwidth is not None and not (math.isfinite(self.target_bandwidth)
                                                      and self.target_bandwidth > 0):
            raise CommissionError(f"target bandwidth {self.target_bandwidth!r} Hz must be a positive number")
        for name in ("tolerance", "cycle", "fe_window", "fe_timeout", "margin", "torque_budget", "sdo_timeout"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise CommissionError(f"{name.replace('_', ' ')} {v!r} must be a positive number")
        if self.torque_budget > 1.0:
            raise CommissionError(f"torque budget {self.torque_budget:g} is more than the rated torque")


@dataclass(frozen=True)
class VelocityTest:
    plan: VelocityStepPlan
    settings: LoopSettings
    trace: Trace
    windows: list
    figures: an.StepFigures
    response: an.FrequencyResponse
    bandwidth: float                 # Hz, -3 dB
    peak: tuple[float, float]        # (Hz, magnitude) below the bandwidth
    notch: float                     # Hz, anti-resonance seen in the response (nan: none)
    inertia: float                   # kg·m², motor side, mean of the steps
    inertias: tuple[float, ...]


@dataclass(frozen=True)
class PositionTest:
    plan: PositionStepPlan
    settings: LoopSettings
    trace: Trace
    windows: list
    figures: an.StepFigures          # in rad of the motor
    response: an.FrequencyResponse
    bandwidth: float                 # Hz, -3 dB of the position loop
    increments_per_rad: float        # motor

    @property
    def step_increments(self) -> int:
        return int(round(self.plan.amplitude * self.increments_per_rad))

    @property
    def steady_state_error_increments(self) -> float:
        return self.figures.steady_state_error * self.increments_per_rad


@dataclass(frozen=True)
class TuningAttempt:
    crossover: float                 # Hz
    settings: LoopSettings           # as written
    predicted: float                 # Hz, the model's -3 dB
    measured: float                  # Hz


@dataclass
class Tuning:
    target: float
    tolerance: float
    model: ds.LoopModel
    max_crossover: float
    max_bandwidth: float
    limited_by: str
    attempts: list[TuningAttempt] = field(default_factory=list)
    met: bool = False

    @property
    def measured(self) -> float:
        return self.attempts[-1].measured if self.attempts else math.nan


@dataclass
class CommissionResult:
    node: int
    robot: str
    joint: str
    identity: Identity | None = None
    limits: list[LimitSetting] = field(default_factory=list)
    start_position: float = math.nan         # rad, link
    sag: float = math.nan                    # rad, link: the most the axis left its position after enabling
    sag_recovery: float = math.nan           # s until it was back in the position window (0x6067)
    settings_before: LoopSettings | None = None
    settings_after: LoopSettings | None = None
    velocity_before: VelocityTest | None = None
    position_before: PositionTest | None = None
    tuning: Tuning | None = None
    velocity_after: VelocityTest | None = None
    position_after: PositionTest | None = None
    stored: bool = False
    dcf: Path | None = None
    sim_time: float = 0.0
    wall_time: float = 0.0


class Session:
    """One commissioning session on ``bus`` (a bus spec or an open python-can bus). ``pump``: a cooperative
    plant's pump in this process (None when the plant runs on its own); ``log(text)``: progress lines."""

    def __init__(self, bus, options: CommissionOptions, *, pump=None, log=None):
        self.options = options
        self.node = options.node
        self.log = log or (lambda text: None)
        self._bus_arg = bus
        self.bus_name = str(bus) if isinstance(bus, (str, BusSpec)) else type(bus).__name__
        try:
            self.robot = robots_pkg.load(options.robot)
        except robots_pkg.RobotError as exc:
            raise CommissionError(str(exc)) from None
        self._pump = pump
        self.master: Master | None = None
        self.recorder: TpdoRecorder | None = None
        self.result = CommissionResult(options.node, self.robot.name, "")
        self._gains_changed = False
        self._tpdo2_on = False
        self._rpdo1 = None                 # RPDO1's COB-ID as the master configured it
        self._mode = CSP
        self._target = 0                   # increments: the last CSP target sent
        self._ff_saved = None              # 0x2004 while a position step has it off

    # ---- the session ---------------------------------------------------------------------------------------
    def run(self) -> CommissionResult:
        wall0 = time.perf_counter()
        opt = self.options
        try:
            if opt.target_bandwidth is not None:       # before anything moves
                try:
                    ds.check_measurable(opt.target_bandwidth, opt.cycle)
                except ds.UnreachableTarget as exc:
                    raise TuningFailed(f"node {self.node}: {exc}") from None
            self._open()
            self._identify()
            self._set_limits()
            self.result.settings_before = self._loop_settings()
            self._start()
            self.result.velocity_before = self._velocity_test("velocity step")
            self.result.position_before = self._position_test("position step")
            if opt.target_bandwidth is not None:
                self._tune(opt.target_bandwidth)
                self.result.position_after = self._position_test("position step, tuned")
            self.result.settings_after = self._loop_settings()
            self._return_to_start()
            self._finish()
            if opt.store:
                self._store()
            if opt.dcf is not None:
                self._save_dcf(opt.dcf)
            self._gains_changed = False
        except TuningFailed:
            self._wind_down()
            raise
        except can.CanError as exc:
            self._abort()
            raise CommissionError(f"bus {self.bus_name}: {str(exc).strip() or type(exc).__name__}") from None
        except BaseException:
            self._abort()
            raise
        finally:
            self.result.sim_time = self.master.t if self.master is not None else 0.0
            self.result.wall_time = time.perf_counter() - wall0
            if self.master is not None:
                self.master.close()
        return self.result

    # ---- bus, SDO --------------------------------------------------------------------------------------------
    def _open(self) -> None:
        opt = self.options
        try:
            cfg = MasterConfig(nodes=(self.node,), mode=Mode.CYCLIC_SYNC_POSITION, cycle=opt.cycle,
                               sdo_timeout=opt.sdo_timeout)
            self.master = Master(self._bus_arg, cfg, pump=self._pump, log=lambda text: self.log(f"  master: {text}"))
        except (MasterError, BusSpecError) as exc:
            raise CommissionError(str(exc)) from None
        self.sdo = self.master.sdo(self.node)
        self.od = self.master.od
        # one SDO read first: a node that is not there says so in one SDO timeout, not a boot timeout
        self._read(0x1000, 0)
        self.log(f"node {self.node}: booting (NMT reset: values not stored before are lost)")
        try:
            self.master.boot()
        except MasterError as exc:
            raise CommissionError(str(exc)) from None

    def _name(self, index: int, sub: int) -> str:
        try:
            return f"0x{index:04X}:{sub:02X} {self.od.entry(index, sub).qualname}"
        except Exception:
            return f"0x{index:04X}:{sub:02X}"

    def _sdo_call(self, what: str, index: int, sub: int, fn):
        try:
            return fn()
        except SdoAbortedError as exc:
            raise NodeRefused(f"node {self.node}: {what} {self._name(index, sub)}: refused with abort code "
                              f"0x{exc.code:08X} ({ab.describe(exc.code)})", exc.code) from None
        except SdoTimeoutError:
            raise NodeSilent(f"node {self.node}: {what} {self._name(index, sub)}: no SDO answer within "
                             f"{self.options.sdo_timeout:g} s on {self.bus_name} (is node {self.node} on this bus "
                             f"and powered?)") from None
        except SdoError as exc:
            raise CommissionError(f"node {self.node}: {what} {self._name(index, sub)}: {exc}") from None

    def _read(self, index: int, sub: int):
        return self._sdo_call("reading", index, sub, lambda: self.sdo.read(index, sub))

    def _write(self, index: int, sub: int, value, *, verify: bool = True) -> None:
        self._sdo_call("writing", index, sub, lambda: self.sdo.write(index, sub, value))
        if verify:
            back = self._read(index, sub)
            same = math.isclose(back, value, rel_tol=1e-6, abs_tol=1e-12) if isinstance(value, float) \
                else back == value
            if not same:
                raise CommissionError(f"node {self.node}: {self._name(index, sub)} reads back {back!r} after "
                                      f"writing {value!r}")

    # ---- 1, 2: identity and limits ---------------------------------------------------------------------------
    def _identify(self) -> None:
        ident = read_identity(self.node, self._read)
        if ident.profile != CIA402_PROFILE:
            raise WrongNode(f"node {self.node}: device type 0x{ident.device_type:08X} is not a CiA 402 drive")
        self.joint = check_drive_train(self.robot, self.node, ident.scaling)
        self.result.identity = ident
        self.result.joint = self.robot.joint_names[self.joint]
        self.scaling = ident.scaling
        self.log(f"node {self.node}: {ident.device_name} ({ident.software_version}), serial 0x{ident.serial:08X}, "
                 f"axis {ident.axis_name!r} = {self.robot.name} {self.result.joint}")

    def _set_limits(self) -> None:
        opt = self.options
        try:
            plan = plan_limits(self.robot, self.joint, self.scaling, self.od, fe_window=opt.fe_window,
                               fe_timeout=opt.fe_timeout)
        except CommissionError as exc:
            raise CommissionError(f"node {self.node}: {exc}") from None
        for s in plan:
            self._write(s.index, s.sub, s.value)
        self.result.limits = plan
        self.log(f"node {self.node}: {len(plan)} limits set from {self.robot.name} and read back")

    def _loop_settings(self) -> LoopSettings:
        return read_loop_settings(self._read)

    # ---- 3, 4: PDOs, start, enable ---------------------------------------------------------------------------
    def _start(self) -> None:
        n = self.node
        cob = self._read(0x1400, 1)
        count, target = self._read(0x1600, 0), self._read(0x1600, 2)
        if cob & 0x80000000 or count != 3 or target != pack_entry(0x607A, 0, 32):
            raise CommissionError(f"node {n}: RPDO1 is not the master's CSP map (COB-ID 0x{cob:08X}, {count} "
                                  f"entries, entry 2 = 0x{target:08X})")
        self._rpdo1 = cob
        self._map_tpdo2()
        self.recorder = TpdoRecorder(self.master, n)
        self.master.listen(TPDO_BASE[TPDO2 - 1] + n, self.recorder)
        self._room(self._read(0x6064, 0))      # before the brake opens
        self._cyclic(self.master.start, during="start")
        if self._cyclic(self.master.enable, during="enabling") is None:
            self._cyclic(self.master.cycle)      # already enabled: one cycle for fresh feedback
        self._target = self._position_increments()
        self._hold()
        self.result.start_position = self._target / self.scaling.increments_per_link_rad
        self.log(f"node {n}: enabled in CSP at {math.degrees(self.result.start_position):.3f}°: "
                 f"{math.degrees(self.result.sag):.4f}° off when the brake opened, back within "
                 f"{self.result.sag_recovery * 1e3:.0f} ms")

    def _hold(self) -> None:
        """Hold where the axis was enabled until it is back there: the brake opened with the enable and the
        loops have to take over the load (a joint under gravity sags until the velocity integral holds it)."""
        n = self.node
        k_link = self.scaling.increments_per_link_rad
        sag, t, off = self._settle("hold after enabling")
        if sag / k_link > HOLD_SAG_MAX:
            raise UnsafeToTest(f"node {n}: the axis moved {math.degrees(sag / k_link):.3f}° when the brake "
                               f"opened: it does not hold its load")
        if off is not None:
            raise UnsafeToTest(f"node {n}: the axis is {math.degrees(off / k_link):.4f}° from where it was "
                               f"enabled after {HOLD_TIMEOUT:g} s: it does not hold its position")
        self.result.sag = sag / k_link
        self.result.sag_recovery = t

    def _settle(self, during: str) -> tuple[int, float, int | None]:
        """Hold the CSP target until the axis has stayed in the drive's position window (0x6067) for
        HOLD_TIME: (largest offset seen, increments; s until it was in for good; the offset left if it never
        got there within HOLD_TIMEOUT, else None). Stops early once the offset passes HOLD_SAG_MAX."""
        band = max(self._read(0x6067, 0), 1)
        cycle = self.options.cycle
        worst_allowed = HOLD_SAG_MAX * self.scaling.increments_per_link_rad
        worst, inside, t = 0, 0, 0.0
        while True:
            self._cycle(self._target, during)
            t += cycle
            off = self._position_increments() - self._target
            worst = max(worst, abs(off))
            inside = inside + 1 if abs(off) <= band else 0
            if inside * cycle >= HOLD_TIME:
                return worst, t - inside * cycle, None
            if t > HOLD_TIMEOUT or worst > worst_allowed:
                return worst, t, off

    def _map_tpdo2(self) -> None:
        n = self.node
        comm, mapping = 0x1800 + TPDO2 - 1, 0x1A00 + TPDO2 - 1
        cob = TPDO_BASE[TPDO2 - 1] + n
        self._write(comm, 1, cob | 0xC0000000)
        self._write(mapping, 0, 0)
        for k, (index, sub, bits) in enumerate(TPDO2_ENTRIES, start=1):
            self._write(mapping, k, pack_entry(index, sub, bits))
        self._write(mapping, 0, len(TPDO2_ENTRIES))
        self._write(comm, 2, 1)                  # synchronous, every SYNC
        self._write(comm, 1, cob | 0x40000000)
        self._tpdo2_on = True

    def _unmap_tpdo2(self) -> None:
        cob = TPDO_BASE[TPDO2 - 1] + self.node
        self._write(0x1800 + TPDO2 - 1, 1, cob | 0xC0000000)     # disabled, as the master's boot leaves it
        self._tpdo2_on = False

    def _cyclic(self, fn, *args, during: str = ""):
        try:
            out = fn(*args)
        except MasterError as exc:
            raise DriveFault(f"node {self.node}: {exc}", self._emcy_code()) from None
        if self.master.stopping:
            self._fault(during)
        return out

    def _cycle(self, raw: int, during: str = ""):
        if self._mode == CSP:
            self._target = int(raw)
        return self._cyclic(lambda: self.master.cycle(raw=[int(raw)]), during=during)

    def _position_increments(self) -> int:
        return self.master.axes[self.node].position

    def _emcy_code(self) -> int | None:
        codes = [code for _, code in self.master.axes[self.node].emcy if code != emcy.NO_ERROR]
        return codes[-1] if codes else None

    def _fault(self, during: str) -> None:
        """The master stopped the axis: let the stop finish, then say why (with the EMCY code if there was one)."""
        reason = self.master.stop_reason or "stopped"
        try:
            self.master.finish_stop()
        except MasterError:
            pass
        code = self._emcy_code()
        what = f" during the {during}" if during else ""
        detail = f"EMCY 0x{code:04X} {emcy.name(code)}" if code is not None and f"0x{code:04X}" not in reason else ""
        raise DriveFault(f"node {self.node}: drive stopped{what} at {self.master.t:.3f} s: {reason}"
                         + (f" ({detail})" if detail else ""), code)

    # ---- mode changes on the fly ---------------------------------------------------------------------------
    def _remap_rpdo1_target(self, index: int) -> None:
        cob = self._rpdo1
        self._write(0x1400, 1, cob | 0x80000000)
        self._write(0x1600, 0, 0)
        self._write(0x1600, 2, pack_entry(index, 0, 32))
        self._write(0x1600, 0, 3)
        self._write(0x1400, 1, cob)

    def _to_velocity_mode(self) -> None:
        # CSP keeps the last target position while RPDO1 carries the velocity; the mode changes at 0 velocity
        self._write(0x60FF, 0, 0)
        self._remap_rpdo1_target(0x60FF)
        self._cycle(0)
        self._write(0x6060, 0, CSV)
        self._mode = CSV
        self._cycle(0)

    def _restore_rpdo1(self) -> None:
        self._write(0x6060, 0, CSP)
        self._mode = CSP
        self._remap_rpdo1_target(0x607A)

    def _to_position_mode(self) -> None:
        p = self._position_increments()
        self._write(0x607A, 0, p)
        self._write(0x6060, 0, CSP)
        self._mode = CSP
        self._cycle(p)                           # RPDO1 still carries 0x60FF: the master's target becomes p
        self._remap_rpdo1_target(0x607A)
        self._cycle(p)

    # ---- 5: the tests ----------------------------------------------------------------------------------------
    def _room(self, position: int | None = None) -> tuple[int, float]:
        """(direction with more room, rad of the link there beyond the margin); UnsafeToTest near an end.
        ``position`` in increments; default the last TPDO's."""
        p = self._position_increments() if position is None else position
        q = p / self.scaling.increments_per_link_rad
        lo, hi = float(self.robot.q_min[self.joint]), float(self.robot.q_max[self.joint])
        margin = self.options.margin
        up, down = hi - q, q - lo
        if min(up, down) < margin:
            end = hi if up < down else lo
            raise UnsafeToTest(f"node {self.node} ({self.result.joint}) at {math.degrees(q):.2f}° is "
                               f"{math.degrees(min(up, down)):.2f}° from its limit {math.degrees(end):.1f}°: "
                               f"too near it to test safely (keep {math.degrees(margin):g}° away)")
        return (1, up - margin) if up >= down else (-1, down - margin)

    def _run(self, raw_commands, during: str) -> int:
        """Send one set-point per cycle; returns the SYNC number of the first. Stops with DriveFault."""
        first = self.master.cycles + 1
        for raw in raw_commands:
            self._cycle(raw, during)
        # the last TPDO2 may still be on its way: hold until every sample is in
        last = first + len(raw_commands) - 1
        for _ in range(5):
            if len(self.recorder.samples) >= last:
                break
            self._cycle(raw_commands[-1], during)
        if len(self.recorder.samples) < last:
            raise MeasurementError(f"node {self.node}: {last - len(self.recorder.samples)} TPDO2 frame(s) of the "
                                   f"{during} never arrived")
        return first

    def _samples(self, first: int, count: int):
        return self.recorder.samples[first - 1:first - 1 + count]

    def _velocity_test(self, label: str, plan: VelocityStepPlan | None = None, retry: bool = True) -> VelocityTest:
        opt = self.options
        settings = self._loop_settings()
        if plan is None:
            direction, room = self._room()
            plan = plan_velocity_step(settings, self.scaling, motor_max_speed=self.robot.drives[self.joint]
                                      .motor.max_speed, cycle=opt.cycle, direction=direction,
                                      torque_budget=opt.torque_budget, max_travel=min(TRAVEL_MAX, room))
        cmds, windows = plan.commands(opt.cycle)
        self.log(f"node {self.node}: {label}: steps of {plan.amplitude:.3g} rad/s (motor) between "
                 f"{plan.amplitude:.3g} and {2 * plan.amplitude:.3g} rad/s both ways, {plan.dwell:.2f} s per level, "
                 f"{plan.duration:.2f} s in all")
        self._to_velocity_mode()
        raw = np.round(cmds * self.scaling.increments_per_motor_rad).astype(np.int64)
        first = self._run(raw, label)
        self._to_position_mode()
        trace = Trace.from_samples(self._samples(first, len(cmds)), raw / self.scaling.increments_per_motor_rad,
                                   self.scaling, opt.cycle)
        saturated = bool(np.any(trace.statusword & SW_INTERNAL_LIMIT))
        try:
            figures = an.step_figures(trace.velocity, windows, opt.cycle)
        except an.AnalysisError as exc:
            raise MeasurementError(f"node {self.node}: {label}: {exc}") from None
        if retry and saturated:
            self.log(f"node {self.node}: {label}: torque limited (statusword bit 11): again at half the amplitude")
            return self._velocity_test(label, replace(plan, amplitude=0.5 * plan.amplitude), retry=False)
        if retry and not figures.settled:
            self.log(f"node {self.node}: {label}: not settled within {plan.dwell:.2f} s: again with twice the dwell")
            return self._velocity_test(label, replace(plan, dwell=2 * plan.dwell, amplitude=0.5 * plan.amplitude),
                                       retry=False)
        if saturated:
            raise MeasurementError(f"node {self.node}: {label}: the torque was limited (statusword bit 11) even at "
                                   f"{plan.amplitude:.3g} rad/s: the figures would not be the loop's")
        if not figures.settled:
            raise MeasurementError(f"node {self.node}: {label}: the velocity did not settle within "
                                   f"{plan.dwell:.2f} s per level")
        try:
            response = an.frequency_response(trace.command, trace.velocity, windows, opt.cycle)
            inertias = tuple(an.inertia_from_step(trace.velocity, trace.torque, trace.position, w, opt.cycle)
                             for w in windows)
        except an.AnalysisError as exc:
            raise MeasurementError(f"node {self.node}: {label}: {exc}") from None
        test = VelocityTest(plan=plan, settings=settings, trace=trace, windows=windows, figures=figures,
                            response=response, bandwidth=response.bandwidth(), peak=response.peak(),
                            notch=response.notch(), inertia=float(np.mean(inertias)), inertias=inertias)
        if not test.inertia > 0:
            raise MeasurementError(f"node {self.node}: {label}: the torque record gives an inertia of "
                                   f"{test.inertia:.3g} kg·m²: the steps did not accelerate the axis as a loop would")
        if not math.isfinite(test.bandwidth):
            raise MeasurementError(f"node {self.node}: {label}: the response stays above -3 dB up to "
                                   f"{response.frequency[-1]:.0f} Hz: too fast to measure at this cycle")
        self.log(f"node {self.node}: {label}: bandwidth {test.bandwidth:.2f} Hz, rise {figures.rise_time * 1e3:.1f} ms, "
                 f"overshoot {figures.overshoot:.1%}, settling {figures.settling_time * 1e3:.0f} ms, "
                 f"inertia {test.inertia:.4g} kg·m²")
        return test

    def _position_test(self, label: str) -> PositionTest:
        """A position step with the velocity feed-forward off for its duration (0x2004 = 0, put back after):
        a step has no velocity to feed forward, and with it on the step would reach the velocity loop as a
        one-cycle pulse of Δθ / cycle, saturating the torque for any step large enough to get past friction."""
        settings = self._loop_settings()
        if settings.vel_ff_gain != 0.0:
            self._ff_saved = settings.vel_ff_gain
            self._write(0x2004, 0, 0.0)
        try:
            test = self._position_step(label, replace(settings, vel_ff_gain=0.0))
            if not test.figures.settled:
                self.log(f"node {self.node}: {label}: not settled within {test.plan.dwell:.2f} s: again with "
                         f"twice the dwell")
                test = self._position_step(label, replace(settings, vel_ff_gain=0.0), dwell=2 * test.plan.dwell)
        finally:
            if self._ff_saved is not None and self.master.bus is not None:
                self._write(0x2004, 0, self._ff_saved)
                self._ff_saved = None
        return test

    def _position_step(self, label: str, settings: LoopSettings, dwell: float | None = None) -> PositionTest:
        opt = self.options
        direction, _ = self._room()
        fe = self._read(0x6065, 0) / self.scaling.increments_per_motor_rad
        plan = plan_position_step(settings, self.scaling, fe_window=fe, cycle=opt.cycle, direction=direction,
                                  torque_budget=opt.torque_budget,
                                  friction=self.result.identity.drive_train.coulomb_friction)
        if dwell is not None:
            plan = replace(plan, dwell=dwell)
        offsets, windows = plan.commands(opt.cycle)
        k = self.scaling.increments_per_motor_rad
        self.log(f"node {self.node}: {label}: {plan.amplitude * k:.0f} increments ({plan.amplitude:.3g} rad motor, "
                 f"{math.degrees(plan.amplitude / self.scaling.gear_ratio):.3f}° link), {plan.dwell:.2f} s each way, "
                 f"velocity feed-forward off")
        p0 = self._target
        raw = p0 + np.round(offsets * k).astype(np.int64)
        first = self._run(raw, label)
        samples = self._samples(first, len(raw))
        trace = Trace.from_samples(samples, (raw - p0) / k, self.scaling, opt.cycle)
        moved = trace.position - p0 / k
        trace = replace(trace, position=moved)
        try:
            figures = an.step_figures(moved, windows, opt.cycle)
            response = an.frequency_response(trace.command, moved, windows, opt.cycle)
        except an.AnalysisError as exc:
            raise MeasurementError(f"node {self.node}: {label}: {exc}") from None
        test = PositionTest(plan=plan, settings=settings, trace=trace, windows=windows, figures=figures,
                            response=response, bandwidth=response.bandwidth(), increments_per_rad=k)
        self.log(f"node {self.node}: {label}: bandwidth {test.bandwidth:.2f} Hz, rise {figures.rise_time * 1e3:.1f} ms, "
                 f"overshoot {figures.overshoot:.1%}, settling {_ms(figures.settling_time)}, steady-state error "
                 f"{test.steady_state_error_increments:.1f} increments")
        return test

    # ---- 6: tuning -----------------------------------------------------------------------------------------
    def _model(self, test: VelocityTest) -> ds.LoopModel:
        t = self.result.identity.drive_train
        train = ds.DriveTrain(inertia=test.inertia, motor_inertia=t.motor_inertia, gear_ratio=self.scaling.gear_ratio,
                              stiffness=t.gear_stiffness, damping=t.gear_damping, viscous=t.viscous_friction)
        s = test.settings
        return ds.LoopModel(train, current_bw=s.current_bw, vel_filter_tc=s.vel_filter_tc,
                            torque_filter_tc=s.torque_filter_tc, cycle=self.options.cycle)

    def _tune(self, target: float) -> None:
        opt = self.options
        before = self.result.velocity_before
        model = self._model(before)
        try:
            first = ds.design(model, target)
        except ds.UnreachableTarget as exc:
            raise TuningFailed(f"node {self.node}: {exc}") from None
        tuning = Tuning(target=target, tolerance=opt.tolerance, model=model, max_crossover=first.max_crossover,
                        max_bandwidth=first.max_bandwidth, limited_by=first.limited_by)
        self.result.tuning = tuning
        self.log(f"node {self.node}: tuning for {target:g} Hz on J = {before.inertia:.4g} kg·m² (gear anti-resonance "
                 f"{model.train.antiresonance:.1f} Hz, at most {first.max_bandwidth:.1f} Hz reachable)")
        correction, d = 1.0, first
        for attempt in range(3):
            settings = self._write_gains(d.gains)
            test = self._velocity_test(f"velocity step, tuned ({attempt + 1})")
            tuning.attempts.append(TuningAttempt(d.crossover, settings, d.predicted, test.bandwidth))
            self.result.velocity_after = test
            miss = test.bandwidth / target - 1.0
            if abs(miss) <= 0.5 * opt.tolerance:
                break
            correction *= target / test.bandwidth
            try:
                d = ds.design(model, target, correction=correction)
            except ds.UnreachableTarget:
                break
        miss = tuning.measured / target - 1.0
        tuning.met = abs(miss) <= opt.tolerance
        if not tuning.met:
            raise TuningFailed(f"node {self.node}: measured {tuning.measured:.2f} Hz after {len(tuning.attempts)} "
                               f"attempt(s), target {target:g} Hz ± {opt.tolerance:.0%}: gains restored")
        self.log(f"node {self.node}: tuned: {tuning.measured:.2f} Hz measured for {target:g} Hz "
                 f"({miss:+.1%}, tolerance ±{opt.tolerance:.0%})")

    def _write_gains(self, gains) -> LoopSettings:
        values = {0x2000: gains.pos_kp, 0x2001: gains.vel_kp, 0x2002: gains.vel_ti}
        for index, value in values.items():
            e = self.od.entry(index, 0)
            if (e.low is not None and value < e.low) or (e.high is not None and value > e.high):
                raise TuningFailed(f"node {self.node}: {self._name(index, 0)} would be {value:.6g}, outside "
                                   f"{e.low}..{e.high}")
        self._gains_changed = True
        for index, value in values.items():
            self._write(index, 0, float(np.float32(value)))
        return self._loop_settings()

    def _restore_gains(self) -> None:
        s = self.result.settings_before
        for name in ("pos_kp", "vel_kp", "vel_ti"):
            self._write(LOOP_OBJECTS[name], 0, getattr(s, name))
        self._gains_changed = False

    # ---- 7: the end ----------------------------------------------------------------------------------------
    def _return_to_start(self) -> None:
        target = int(round(self.result.start_position * self.scaling.increments_per_link_rad))
        p = self._target
        span = target - p
        v = 0.05 * float(self.robot.v_max[self.joint]) * self.scaling.increments_per_link_rad
        duration = max(0.2, 2.0 * abs(span) / v)
        n = int(round(duration / self.options.cycle))
        s = 0.5 - 0.5 * np.cos(np.pi * np.arange(1, n + 1) / n)
        self._run(np.round(p + span * s).astype(np.int64), "return to the start")
        _, _, off = self._settle("return to the start")
        if off is not None:
            self.log(f"node {self.node}: {math.degrees(off / self.scaling.increments_per_link_rad):.4f}° short of "
                     f"the start after {HOLD_TIMEOUT:g} s")

    def _finish(self) -> None:
        self._cyclic(self.master.disable)
        self._unmap_tpdo2()
        self.log(f"node {self.node}: back at {math.degrees(self.result.start_position):.3f}°, disabled")

    def _store(self) -> None:
        self._sdo_call("writing", 0x1010, 1, lambda: self.sdo.write(0x1010, 1, SAVE))
        self.result.stored = True
        self.log(f'node {self.node}: parameters stored (0x1010:01 = "save")')

    def _save_dcf(self, path: Path) -> None:
        from gateway.dcf import DcfError, write_dcf
        values = {e.key: self._read(e.index, e.sub) for e in self.od if e.readable and e.storable}
        bitrate = None
        if isinstance(self._bus_arg, (str, BusSpec)):
            try:
                bitrate = BusSpec.parse(self._bus_arg).bitrate
            except BusSpecError:
                bitrate = None
        try:
            write_dcf(path, self.od, values, self.node, bitrate, self.result.identity.axis_name or None)
        except (DcfError, OSError) as exc:
            raise CommissionError(f"node {self.node}: DCF {path}: {exc}") from None
        self.result.dcf = Path(path)
        self.log(f"node {self.node}: {len(values)} values saved to {path}")

    def _wind_down(self) -> None:
        """After a tuning that did not work out: old gains back, the axis back at the start and disabled."""
        if self.master is None or self.master.bus is None or not self.master.cyclic:
            self._abort()
            return
        try:
            if self._gains_changed:
                self._restore_gains()
                self.result.settings_after = self._loop_settings()
            self._return_to_start()
            self._finish()
        except BaseException:
            self._abort()
            raise

    def _abort(self) -> None:
        """After a failure: the axis stopped and disabled, changed gains back, TPDO2 off; never raises."""
        m = self.master
        if m is None or m.bus is None:
            return
        try:
            if m.cyclic:
                if not m.at_rest():
                    m.request_stop("commissioning aborted")
                    m.finish_stop()
                m.disable()
        except Exception:
            pass
        steps = []
        if self._ff_saved is not None:
            steps.append(lambda: self._write(0x2004, 0, self._ff_saved))
        if self._gains_changed:
            steps.append(self._restore_gains)
        if self._mode == CSV:
            steps.append(self._restore_rpdo1)
        if self._tpdo2_on:
            steps.append(self._unmap_tpdo2)
        for step in steps:
            try:
                step()
            except Exception:
                pass


def _ms(t: float) -> str:
    return f"{t * 1e3:.0f} ms" if math.isfinite(t) else "not settled"


def commission(bus, options: CommissionOptions, *, pump=None, log=None) -> CommissionResult:
    """Run a commissioning session (see ``Session``)."""
    return Session(bus, options, pump=pump, log=log).run()
