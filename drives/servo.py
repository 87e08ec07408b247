"""One simulated CiA-402 servo drive: a CiA 301 device, the 402 state machine and modes, and the FMU physics.

Glue only: the device (drives.device) speaks CANopen, the state machine (drives.cia402) decides the power
state, the generators (drives.modes) make the demand, the FMU (fmu) moves. Per cycle the plant calls, in
this order, on every axis: ``set_load`` (robot dynamics), ``step`` (physics over the cycle that just ended),
``update`` (the set-points that arrived take effect for the next cycle; actual values into the dictionary);
then the device sends its TPDOs. So a TPDO after SYNC k carries the state at SYNC k and the answer to the
controlword received before it, as a real drive's would.
"""
from __future__ import annotations

import math

from drives.axis import AxisModel
from drives.cia402 import Options, PowerStateMachine, Ramp
from drives.device import Device
from drives.modes import FMU_OFF, FMU_POSITION, FMU_TORQUE, FMU_VELOCITY, Homing, ProfileGenerator
from fmu import ServoFmu
from fmu.variables import (IN_BRAKE, IN_FAULT_RESET, IN_LOAD_INERTIA, IN_LOAD_TORQUE, IN_MODE, IN_TARGET_POSITION,
                           IN_TARGET_TORQUE, IN_TARGET_VELOCITY, IN_TORQUE_LIMIT_NEGATIVE, IN_TORQUE_LIMIT_POSITIVE,
                           IN_TORQUE_OFFSET, IN_VELOCITY_OFFSET, OUT_CURRENT, OUT_FOLLOWING_ERROR_FAULT,
                           OUT_INDEX_COUNT, OUT_INDEX_LATCH_POSITION, OUT_LINK_POSITION, OUT_LINK_VELOCITY,
                           OUT_MOTOR_POSITION, OUT_POSITION_ACTUAL, OUT_POSITION_DEMAND, OUT_SHAFT_TORQUE,
                           OUT_TORQUE_ACTUAL, OUT_TORQUE_DEMAND, OUT_TORQUE_SATURATED, OUT_VELOCITY_ACTUAL,
                           OUT_VELOCITY_DEMAND)
from gateway.protocol import emcy, nmt
from gateway.protocol.abort import SdoAbort
from gateway.protocol.cia402 import (CW_ABS_REL, CW_CHANGE_SET_IMMEDIATELY, CW_HALT, CW_NEW_SET_POINT, SW_INTERNAL_LIMIT,
                                     SW_OMS12, SW_OMS13, SW_REMOTE, SW_TARGET_REACHED, SW_WARNING, Mode, State)

PP, PV, HM, CSP, CSV, CST = (Mode.PROFILE_POSITION, Mode.PROFILE_VELOCITY, Mode.HOMING, Mode.CYCLIC_SYNC_POSITION,
                             Mode.CYCLIC_SYNC_VELOCITY, Mode.CYCLIC_SYNC_TORQUE)
VALID_MODES = frozenset(int(m) for m in Mode if m != Mode.NONE)
NOT_ALLOWED_IN_STATE = 0x08000022
INVALID_VALUE = 0x06090030

# vendor objects → FMU parameters (tunable while running)
TUNING = {0x2000: "pos_kp", 0x2001: "vel_kp", 0x2002: "vel_ti", 0x2003: "current_bw", 0x2004: "vel_ff_gain",
          0x2005: "torque_ff_gain", 0x2006: "vel_filter_tc", 0x2007: "torque_filter_tc"}
# 0x6007 abort connection option code: what a lost master heartbeat does
ABORT_NONE, ABORT_FAULT, ABORT_DISABLE_VOLTAGE, ABORT_QUICK_STOP = 0, 1, 2, 3
STANDSTILL_CYCLES = 5
ACTUAL_VALUES = ((0x6041, 0), (0x6061, 0), (0x6062, 0), (0x6063, 0), (0x6064, 0), (0x606B, 0), (0x606C, 0),
                 (0x6074, 0), (0x6077, 0), (0x6078, 0), (0x60F4, 0), (0x60FD, 0))
# The states as module names for the per-cycle code: ``State.X`` is a metaclass lookup (~90 ns) each time
OPERATION_ENABLED, QUICK_STOP_ACTIVE = State.OPERATION_ENABLED, State.QUICK_STOP_ACTIVE
FAULT_REACTION_ACTIVE, FAULT = State.FAULT_REACTION_ACTIVE, State.FAULT


class ServoDrive:
    """One axis. ``model`` is constant; everything else here is the drive's state."""

    def __init__(self, model: AxisModel, device: Device, fmu_path=None, *, cycle: float = 1e-3):
        self.model = model
        self.dev = device
        self.fmu = ServoFmu(model.params, name=f"node{model.node_id}", fmu_path=fmu_path)
        self.out = self.fmu.outputs.tolist()
        self.psm = PowerStateMachine()
        self.cycle = cycle
        self.profile = ProfileGenerator(cycle)
        self.homing = Homing()
        self._k_motor = model.increments_per_motor_rad          # increments per motor rad
        self._torque_base = model.rated_torque                  # N·m per 1000 ‰
        self._per_mille = 1000.0 / model.rated_torque
        self._current_per_mille = 1e6 / (model.drive.motor.rated_current * 1000.0)
        self._shift = 0                                         # increments: position value − encoder count
        self._last_cw = 0
        self._mode = Mode.NONE
        self._csp_prev = None                                   # motor rad: the last CSP target applied
        self._cmd_position = None                               # motor rad: position demand handed to the FMU
        self._ramp_pending = False                              # a stop asked for, its ramp not started yet
        self._cmd_velocity = None                               # motor rad/s: its slope (or the velocity demand)
        self._hold = 0.0                                        # motor rad: position held when not moving
        self._still = 0
        self._pp_target = None                                  # motor rad: the set-point being moved to
        self._pp_pending = None                                 # a buffered PP set-point (motor rad)
        self._ack = False                                       # PP set-point acknowledge (bit 12)
        self._reached_for = 0
        self._at_speed_for = 0                                  # PV: cycles at the target speed
        self._halted = False                                    # PP: bit 8 stopped the profile
        self._probe = None                                      # HM: (switch, link, encoder) of the last cycle
        self.fault_code = 0
        self.faults: list[tuple[float, int, str]] = []          # (plant time, EMCY code, why) for the record
        self._fault_reset_pulse = False
        self.external_torque = 0.0                              # N·m, link side: a push from outside (tests)
        self._install_hooks()

    # ---- the device's hooks -------------------------------------------------------------------------------
    def _install_hooks(self) -> None:
        dev = self.dev
        dev.on_write[(0x6060, 0)] = self._write_mode
        # a real drive's application sees every controlword: handle each as it arrives, not once per cycle
        dev.on_write[(0x6040, 0)] = self._controlword
        dev.on_rpdo = self._rpdo
        for index, name in TUNING.items():
            dev.on_write[(index, 0)] = lambda v, name=name: self.fmu.set_parameter(name, float(v))
        dev.on_write[(0x6065, 0)] = lambda v: self.fmu.set_parameter("fe_window", v / self._k_motor)
        dev.on_write[(0x6066, 0)] = lambda v: self.fmu.set_parameter("fe_timeout", v * 1e-3)
        for key in ((0x608F, 1), (0x608F, 2), (0x6091, 1), (0x6091, 2), (0x6076, 0)):
            dev.on_write[key] = self._write_scaling(key)
        dev.on_nmt = self._nmt
        self._install_actual_reads()
        dev.on_heartbeat_lost = self._master_lost

    def _write_mode(self, value) -> None:
        if value not in VALID_MODES and value != 0:
            raise SdoAbort(INVALID_VALUE, f"mode {value} is not supported (0x6502)")
        # the drive switches as it is told, and 0x6061 says so at once (a master polls it by SDO)
        self.dev.values[(0x6060, 0)] = value
        if value != self._mode:
            self._change_mode(value)
        self.dev.values[(0x6061, 0)] = int(self._mode)
        self.dev.values[(0x6041, 0)] = self._statusword()

    def _rpdo(self, number: int) -> None:
        cw = self.dev.values[(0x6040, 0)]
        if cw != self._last_cw:
            self._controlword(cw)

    def _write_scaling(self, key):
        def check(value) -> None:
            # the physics is built for the drive train it has: scaling follows it, not the other way round
            if self.psm.drive_function_enabled:
                raise SdoAbort(NOT_ALLOWED_IN_STATE, "factor group is fixed while the drive is enabled")
            if value != self.dev.factory.get(key, value):
                raise SdoAbort(INVALID_VALUE, f"0x{key[0]:04X}:{key[1]} is fixed by this axis's drive train")
        return check

    def _nmt(self, old, new, command) -> None:
        if command == nmt.RESET_NODE:
            self._restart()
        elif old == nmt.INITIALISING or command is None:
            # power-on: the device values came back; the drive's own state goes with them
            self._reset_scaling()
        if self.fault_code and self.dev.values.get((0x1001, 0), 0) == 0:
            # reset communication cleared the error register: a fault still active is raised again
            self.dev.emcy(self.fault_code)

    def _master_lost(self, producer: int) -> None:
        option = self.dev.values.get((0x6007, 0), ABORT_FAULT)
        if option == ABORT_FAULT:
            self.fault(emcy.HEARTBEAT, f"heartbeat of node {producer} lost", announce=False)   # EMCY sent
        elif option == ABORT_QUICK_STOP and self.psm.state is State.OPERATION_ENABLED:
            self._own_command(0x02)
        elif option == ABORT_DISABLE_VOLTAGE:
            self._own_command(0x00)

    def _own_command(self, cw: int) -> None:
        """A device-control command the drive gives itself (0x6007): the same glue as the master's."""
        before = self.psm.state
        self.psm.controlword(cw, self.options())
        if self.psm.stop is not None and before is State.OPERATION_ENABLED:
            self._begin_stop()
        self.dev.values[(0x6041, 0)] = self._statusword()

    def power_on(self) -> None:
        self.psm.power_on()
        self.dev.power_on()
        self._reset_scaling()
        self._hold = self.out[OUT_POSITION_ACTUAL]
        self._publish(0.0)

    def _restart(self) -> None:
        """NMT reset node: the drive's application starts again as after power-on (the device has already
        put its values back): power state, mode, homing, tuning and a latched fault start afresh; the
        axis itself stays where it is."""
        self.psm.power_on()
        if self.fault_code or self.out[OUT_FOLLOWING_ERROR_FAULT] > 0.5:
            self.fmu.inputs[IN_FAULT_RESET] = 1.0               # a rising edge, held for one step
            self._fault_reset_pulse = True
        self.fault_code = 0
        self._last_cw = 0
        self._change_mode(self.dev.values[(0x6060, 0)])
        self._reset_scaling()
        self._take_over()
        self._hold = self.out[OUT_POSITION_ACTUAL]
        self._publish(self.dev.clock())

    def _reset_scaling(self) -> None:
        self._shift = 0
        self._apply_tuning()

    def _apply_tuning(self) -> None:
        v = self.dev.values
        for index, name in TUNING.items():
            self.fmu.set_parameter(name, float(v[(index, 0)]))
        self.fmu.set_parameter("fe_window", v[(0x6065, 0)] / self._k_motor)
        self.fmu.set_parameter("fe_timeout", v[(0x6066, 0)] * 1e-3)

    def options(self) -> Options:
        v = self.dev.values
        return Options(quick_stop=v[(0x605A, 0)], shutdown=v[(0x605B, 0)], disable_operation=v[(0x605C, 0)],
                       fault_reaction=v[(0x605E, 0)])

    # ---- faults -----------------------------------------------------------------------------------------
    def fault(self, code: int, why: str, now: float | None = None, *, announce: bool = True) -> None:
        """A fault inside the drive: transition 13, EMCY (unless the device has sent it already: ``announce``
        False), error code 0x603F; the fault reaction follows."""
        first = self.psm.fault(self.options())
        if first or code != self.fault_code:
            self.fault_code = code
            self.dev.values[(0x603F, 0)] = code
            if announce:
                self.dev.emcy(code)
            self.faults.append((self.dev.clock() if now is None else now, code, why))
        if first:
            self._begin_stop()

    # ---- per cycle: the plant calls these ---------------------------------------------------------------
    def set_load(self, torque: float, inertia: float) -> None:
        inp = self.fmu.inputs
        inp[IN_LOAD_TORQUE] = torque - self.external_torque
        inp[IN_LOAD_INERTIA] = inertia

    def step(self, h: float) -> None:
        if h != self.cycle:                     # the master changed 0x1006: the generators follow the plant
            self.cycle = h
            self.profile.set_cycle(h)
        self.fmu.step(h)
        self.out = self.fmu.outputs.tolist()    # Python floats: numpy scalars cost ~10x per operation here
        if self._fault_reset_pulse:
            self.fmu.inputs[IN_FAULT_RESET] = 0.0
            self._fault_reset_pulse = False

    def step_loaded(self, h: float, torque: float, inertia: float) -> tuple[float, float, float]:
        """``set_load`` then ``step`` in one call (the plant's cycle): returns the link position and velocity
        and the shaft torque after the step."""
        inp = self.fmu.inputs
        inp[IN_LOAD_TORQUE] = torque - self.external_torque
        inp[IN_LOAD_INERTIA] = inertia
        self.step(h)
        out = self.out
        return out[OUT_LINK_POSITION], out[OUT_LINK_VELOCITY], out[OUT_SHAFT_TORQUE]

    def update(self, now: float) -> None:
        """After the physics step: watch for faults, take the new commands, set the next demand, publish."""
        out = self.out
        if out[OUT_FOLLOWING_ERROR_FAULT] > 0.5 and self.psm.state not in (FAULT_REACTION_ACTIVE, FAULT):
            self.fault(emcy.FOLLOWING_ERROR,
                       f"following error {abs(out[OUT_POSITION_DEMAND] - out[OUT_POSITION_ACTUAL]):.4g} rad "
                       f"beyond the window for {self.dev.values[(0x6066, 0)]} ms", now)
        v = self.dev.values
        cw = v[(0x6040, 0)]
        if cw != self._last_cw:
            self._controlword(cw)
        mode = v[(0x6060, 0)]
        if mode != self._mode:
            self._change_mode(mode)
        psm = self.psm
        if self._mode is CSP and psm.state is OPERATION_ENABLED and psm.stop is None:
            self._follow_csp(v, out)
            return
        self._command(cw)
        self._note_command()
        self._publish(now)

    def _follow_csp(self, v: dict, out: list) -> None:
        """The cycle of an axis following CSP (OPERATION ENABLED, no stop): what _command, _note_command and
        _publish do in that state, in one call (it is almost every cycle of a run)."""
        inp = self.fmu.inputs
        k, base = self._k_motor, self._torque_base
        limit = v[(0x6072, 0)] * 1e-3 * base
        inp[IN_TORQUE_LIMIT_POSITIVE] = limit
        inp[IN_TORQUE_LIMIT_NEGATIVE] = limit
        inp[IN_BRAKE] = 0.0
        # _clamp_limits, inline
        shift = self._shift
        motor = (v[(0x607A, 0)] - shift) / k
        lo, hi = v[(0x607D, 1)], v[(0x607D, 2)]
        if lo >= hi:
            self._limited = False
            target = motor
        else:
            lo_m, hi_m = (lo - shift) / k, (hi - shift) / k
            self._limited = not lo_m <= motor <= hi_m
            target = lo_m if lo_m > motor else motor
            target = hi_m if hi_m < target else target
        self._csp_prev = target
        inp[IN_MODE] = FMU_POSITION
        inp[IN_TARGET_POSITION] = target
        inp[IN_VELOCITY_OFFSET] = v[(0x60B1, 0)] / k
        inp[IN_TORQUE_OFFSET] = v[(0x60B2, 0)] * 1e-3 * base
        # _note_command: a position demand
        start = self._cmd_position
        self._cmd_velocity = (target - (out[OUT_POSITION_ACTUAL] if start is None else start)) / self.cycle
        self._cmd_position = target
        # _publish and _statusword
        live = self._live if self.dev.pdo_generation == self._live_stamp else self._live_keys()
        for key in live:
            index = key[0]
            if index == 0x6064:
                v[key] = round(out[OUT_POSITION_ACTUAL] * k) + shift
            elif index == 0x6077:
                r = round(out[OUT_TORQUE_ACTUAL] * self._per_mille)
                v[key] = r if -32768 <= r <= 32767 else (32767 if r > 0 else -32768)
            else:
                v[key] = self._actual(key)
        if self._bits_state is not OPERATION_ENABLED:
            self._bits_state = OPERATION_ENABLED
            self._bits = self.psm.statusword_bits() | SW_REMOTE
        sw = self._bits | SW_OMS12                                # drive follows the command value
        if out[OUT_TORQUE_SATURATED] > 0.5 or self._limited:
            sw |= SW_INTERNAL_LIMIT
        if self.fault_code:
            sw |= SW_WARNING
        if out[OUT_FOLLOWING_ERROR_FAULT] > 0.5:
            sw |= SW_OMS13
        v[(0x6041, 0)] = sw

    # ---- commands ---------------------------------------------------------------------------------------
    def _controlword(self, cw: int) -> None:
        mode = self.dev.values[(0x6060, 0)]
        if mode != self._mode:
            self._change_mode(mode)         # a mode written just before the controlword applies first
        before = self.psm.state
        rising_reset = cw & 0x80 and not self._last_cw & 0x80
        if rising_reset and before is State.FAULT:
            self.psm.clear_fault_cause()
        self.psm.controlword(cw, self.options())
        after = self.psm.state
        if before is State.FAULT and after is not State.FAULT:
            self._fault_cleared()
        if after is State.OPERATION_ENABLED and before is not State.OPERATION_ENABLED:
            self._take_over()
        elif self.psm.stop is not None and before is State.OPERATION_ENABLED:
            self._begin_stop()
        if self._mode == PP and after is State.OPERATION_ENABLED and self.psm.stop is None:
            self._pp_controlword(cw)
        if self._mode == HM and after is State.OPERATION_ENABLED and cw & CW_NEW_SET_POINT \
                and not self._last_cw & CW_NEW_SET_POINT:
            out = self.out
            self.homing.start(self.dev.values[(0x6098, 0)], self._home_switch(), int(out[OUT_INDEX_COUNT]))
            self._probe = None
        self._last_cw = cw
        # the state machine answers at once, not at the next SYNC: a master polling 0x6041 by SDO between
        # SYNCs (or before the first) sees the new state, as on a drive whose firmware runs on its own clock
        self.dev.values[(0x6041, 0)] = self._statusword()

    def _fault_cleared(self) -> None:
        self.fmu.inputs[IN_FAULT_RESET] = 1.0                   # a rising edge, held for one step
        self._fault_reset_pulse = True
        self.fault_code = 0
        self.dev.values[(0x603F, 0)] = 0
        self.dev.emcy_clear()

    def _change_mode(self, mode: int) -> None:
        self._mode = Mode(mode) if mode in VALID_MODES else Mode.NONE
        self._csp_prev = None
        self._pp_target = self._pp_pending = None
        self._halted = False
        self.homing = Homing()
        if self.psm.follows_command:
            self._take_over()

    def _take_over(self) -> None:
        """Entering OPERATION ENABLED or a new mode: the demand starts where the axis is."""
        out = self.out
        self._hold = out[OUT_POSITION_ACTUAL]
        self.profile.reset(self._hold, 0.0)
        self._csp_prev = None
        self._still = 0
        self._ramp_pending = False

    def _pp_controlword(self, cw: int) -> None:
        v = self.dev.values
        if cw & CW_NEW_SET_POINT and not self._last_cw & CW_NEW_SET_POINT:
            target = self._to_motor(v[(0x607A, 0)])
            if cw & CW_ABS_REL:
                base = self._pp_target if self._pp_target is not None else self.profile.position
                target = base + v[(0x607A, 0)] / self._k_motor
            target = self._clamp_limits(target)
            if self._pp_target is None or cw & CW_CHANGE_SET_IMMEDIATELY or self.profile.finished:
                self._pp_start(target)
            else:
                self._pp_pending = target                       # single set-point buffered until reached
            self._ack = True
        elif not cw & CW_NEW_SET_POINT:
            self._ack = False

    def _pp_start(self, target: float) -> None:
        v = self.dev.values
        k = self._k_motor
        vmax = min(v[(0x6081, 0)], v[(0x607F, 0)]) / k
        jerk = math.inf if v[(0x6086, 0)] != 3 else 50.0 * v[(0x6083, 0)] / k
        self.profile.move_to(target, vmax, v[(0x6083, 0)] / k, v[(0x6084, 0)] / k, jerk)
        self._pp_target = target
        self._reached_for = 0

    # ---- the demand for the next cycle ------------------------------------------------------------------
    def _note_command(self) -> None:
        """Remember the command just handed to the FMU: a stop that begins before the next step starts from
        it (the motion already committed), not from the step before."""
        inp = self.fmu.inputs
        mode = inp[IN_MODE]
        if mode == FMU_POSITION:
            target = inp[IN_TARGET_POSITION]
            start = self._cmd_position if self._cmd_position is not None else self.out[OUT_POSITION_ACTUAL]
            self._cmd_velocity = (target - start) / self.cycle
            self._cmd_position = target
        elif mode == FMU_VELOCITY:
            self._cmd_position = None
            self._cmd_velocity = inp[IN_TARGET_VELOCITY] + inp[IN_VELOCITY_OFFSET]
        else:
            self._cmd_position = self._cmd_velocity = None

    def _command(self, cw: int) -> None:
        inp = self.fmu.inputs
        psm = self.psm
        v = self.dev.values
        limit = v[(0x6072, 0)] * 1e-3 * self._torque_base
        inp[IN_TORQUE_LIMIT_POSITIVE] = limit
        inp[IN_TORQUE_LIMIT_NEGATIVE] = limit
        if psm.state is not OPERATION_ENABLED or psm.stop is not None:
            # stopping, holding, disabled or in a fault (the usual cycle, following the mode, skips this)
            if psm.drive_function_enabled:
                inp[IN_BRAKE] = 0.0
                self._stopping()                                # may complete the stop: then torque off now
            if not psm.drive_function_enabled:
                inp[IN_MODE] = FMU_OFF
                inp[IN_BRAKE] = 1.0
                self._hold = self.out[OUT_POSITION_ACTUAL]
                return
            inp[IN_BRAKE] = 0.0
            if psm.stop is not None or psm.state is not OPERATION_ENABLED:
                return
        else:
            inp[IN_BRAKE] = 0.0
        mode = self._mode
        if mode == CSP:
            target = self._clamp_limits((v[(0x607A, 0)] - self._shift) / self._k_motor)
            self._csp_prev = target
            inp[IN_MODE] = FMU_POSITION
            inp[IN_TARGET_POSITION] = target
            inp[IN_VELOCITY_OFFSET] = v[(0x60B1, 0)] / self._k_motor
            inp[IN_TORQUE_OFFSET] = v[(0x60B2, 0)] * 1e-3 * self._torque_base
        elif mode == CSV:
            inp[IN_MODE] = FMU_VELOCITY
            inp[IN_TARGET_VELOCITY] = v[(0x60FF, 0)] / self._k_motor
            inp[IN_VELOCITY_OFFSET] = v[(0x60B1, 0)] / self._k_motor
            inp[IN_TORQUE_OFFSET] = v[(0x60B2, 0)] * 1e-3 * self._torque_base
        elif mode == CST:
            inp[IN_MODE] = FMU_TORQUE
            inp[IN_TARGET_TORQUE] = v[(0x6071, 0)] * 1e-3 * self._torque_base
            inp[IN_TORQUE_OFFSET] = v[(0x60B2, 0)] * 1e-3 * self._torque_base
        elif mode == PP:
            self._profile_position(cw)
        elif mode == PV:
            self._profile_velocity(cw)
        elif mode == HM:
            self._homing_step(cw)
        else:
            self._position(self._hold)                          # no mode: hold where enabled
        if mode in (PP, PV, HM):
            inp[IN_VELOCITY_OFFSET] = 0.0
            inp[IN_TORQUE_OFFSET] = 0.0

    def _position(self, target: float) -> None:
        inp = self.fmu.inputs
        inp[IN_MODE] = FMU_POSITION
        inp[IN_TARGET_POSITION] = target

    def _profile_position(self, cw: int) -> None:
        v = self.dev.values
        g = self.profile
        if cw & CW_HALT:
            if not self._halted and not g.finished:
                self._ramp_down(self._halt_ramp())             # once: the ramp runs on from here
            self._halted = True
        elif self._halted:
            self._halted = False
            if self._pp_target is not None and g.position != self._pp_target:
                self._pp_start(self._pp_target)                # halt released: carry on to the target
        g.step()
        self._position(g.position)
        if g.finished and self._pp_pending is not None and not cw & CW_HALT:
            target, self._pp_pending = self._pp_pending, None
            self._pp_start(target)
        window = v[(0x6067, 0)] / self._k_motor
        goal = self._pp_target if self._pp_target is not None else g.position   # no set-point yet: standing
        if g.finished and abs(self.out[OUT_POSITION_ACTUAL] - goal) <= window:
            self._reached_for += 1
        else:
            self._reached_for = 0

    def _profile_velocity(self, cw: int) -> None:
        v = self.dev.values
        g = self.profile
        k = self._k_motor
        target = 0.0 if cw & CW_HALT else v[(0x60FF, 0)] / k
        if not g.active or g.target_velocity != target:
            g.ramp_to_velocity(target, v[(0x6083, 0)] / k, v[(0x6084, 0)] / k)
        g.step()
        self._position(g.position)
        # target reached: the actual speed inside the velocity window 0x606D for 0x606E
        window = v[(0x606D, 0)] / k
        if abs(self.out[OUT_VELOCITY_ACTUAL] - target) <= window:
            self._at_speed_for += 1
        else:
            self._at_speed_for = 0

    def _homing_step(self, cw: int) -> None:
        h = self.homing
        v = self.dev.values
        g = self.profile
        k = self._k_motor
        out = self.out
        if cw & CW_HALT and h.running:
            h.abort("halted")
        switch = self._home_switch()
        if h.phase == "switch" or h.phase == "index":
            h.update(switch, int(out[OUT_INDEX_COUNT]), out[OUT_INDEX_LATCH_POSITION], self._switch_latch(switch))
            speed = (v[(0x6099, 1)] if h.phase == "switch" else v[(0x6099, 2)]) / k
            target = h.direction * speed if h.running and h.phase != "stopping" else 0.0
            if not g.active or g.target_velocity != target:
                g.ramp_to_velocity(target, v[(0x609A, 0)] / k, v[(0x609A, 0)] / k)
        elif h.phase == "stopping":
            if not g.active or g.target_velocity != 0.0:
                g.ramp_to_velocity(0.0, v[(0x609A, 0)] / k, v[(0x609A, 0)] / k)
            if g.finished:
                h.stopped()
        if h.phase == "done" and h.home_motor_position is None and h.method in (35, 37):
            h.home_motor_position = out[OUT_POSITION_ACTUAL]
        if h.phase == "done" and h.home_motor_position is not None:
            # the home position takes the value of 0x607C (home offset)
            self._shift = v[(0x607C, 0)] - int(round(h.home_motor_position * k))
            h.home_motor_position = None
        self._probe = (switch, out[OUT_LINK_POSITION], out[OUT_POSITION_ACTUAL])
        g.step()
        self._position(g.position)

    def _switch_latch(self, switch: bool) -> float:
        """Motor rad: the encoder position when the home switch changed state, latched as a drive's
        touch-probe input does (not at the cycle that first sees it), interpolated on the link's path."""
        out = self.out
        if self._probe is None or self._probe[0] == switch:
            return out[OUT_POSITION_ACTUAL]
        _, link0, actual0 = self._probe
        link1 = out[OUT_LINK_POSITION]
        f = (self.model.home_switch - link0) / (link1 - link0) if link1 != link0 else 1.0
        return actual0 + min(max(f, 0.0), 1.0) * (out[OUT_POSITION_ACTUAL] - actual0)

    def _home_switch(self) -> bool:
        return self.out[OUT_LINK_POSITION] >= self.model.home_switch

    # ---- stopping ---------------------------------------------------------------------------------------
    def _halt_ramp(self) -> Ramp:
        return {1: Ramp.SLOW_DOWN, 2: Ramp.QUICK_STOP, 3: Ramp.CURRENT_LIMIT, 4: Ramp.VOLTAGE_LIMIT}.get(
            self.dev.values[(0x605D, 0)], Ramp.SLOW_DOWN)

    def _begin_stop(self) -> None:
        """A stop began (quick stop, fault reaction, slow-down before disable). The command for the step
        under way is already with the FMU, so the ramp starts at the next update, from the motion that
        step made: wherever the stop was asked (SDO or PDO between SYNCs, a fault found in a step, a lost
        heartbeat), the demand goes on without a jump."""
        self._ramp_pending = True
        self._still = 0

    def _start_ramp(self) -> None:
        out = self.out
        if self.psm.state is State.FAULT_REACTION_ACTIVE:
            # the demand may be what went wrong (a following error): ramp the speed the axis really has,
            # on the velocity loop, so that no position error pulls it anywhere
            self.profile.reset(out[OUT_POSITION_ACTUAL], out[OUT_VELOCITY_ACTUAL])
        elif self._cmd_position is not None:                   # position loop: on from the last demand
            self.profile.reset(self._cmd_position, self._cmd_velocity)
        else:                                                   # velocity / torque loop: from the axis
            v = self._cmd_velocity if self._cmd_velocity is not None else out[OUT_VELOCITY_ACTUAL]
            self.profile.reset(out[OUT_POSITION_ACTUAL], v)
        if self.psm.stop is not None:
            self._ramp_down(self.psm.stop.ramp)

    def _ramp_down(self, ramp: Ramp) -> None:
        v = self.dev.values
        k = self._k_motor
        if ramp is Ramp.SLOW_DOWN:
            decel = v[(0x6084, 0)] / k
        elif ramp is Ramp.QUICK_STOP:
            decel = v[(0x6085, 0)] / k
        else:                                                   # current / voltage limit: as hard as torque allows
            decel = 1e9
        self.profile.ramp_to_velocity(0.0, decel, decel)

    def _stopping(self) -> None:
        psm = self.psm
        out = self.out
        stop = psm.stop
        if stop is None:                                        # QUICK STOP ACTIVE, holding (codes 5–8)
            self._position(self.profile.position)
            return
        if self._ramp_pending:
            self._ramp_pending = False
            self._start_ramp()
        g = self.profile
        inp = self.fmu.inputs
        if stop.ramp in (Ramp.CURRENT_LIMIT, Ramp.VOLTAGE_LIMIT):
            inp[IN_MODE] = FMU_VELOCITY
            inp[IN_TARGET_VELOCITY] = 0.0
            inp[IN_VELOCITY_OFFSET] = inp[IN_TORQUE_OFFSET] = 0.0
            g.reset(out[OUT_POSITION_ACTUAL], 0.0)
        elif psm.state is State.FAULT_REACTION_ACTIVE:
            g.step()
            inp[IN_MODE] = FMU_VELOCITY
            inp[IN_TARGET_VELOCITY] = g.velocity
            inp[IN_VELOCITY_OFFSET] = inp[IN_TORQUE_OFFSET] = 0.0
        else:
            g.step()
            self._position(g.position)
            self.fmu.inputs[IN_VELOCITY_OFFSET] = self.fmu.inputs[IN_TORQUE_OFFSET] = 0.0
        window = max(self.dev.values[(0x606D, 0)], 1) / self._k_motor
        if g.finished and abs(out[OUT_VELOCITY_ACTUAL]) <= window:
            self._still += 1
        else:
            self._still = 0
        if self._still >= STANDSTILL_CYCLES:
            self._hold = g.position
            psm.standstill()
            if psm.state is State.OPERATION_ENABLED:
                self._take_over()

    # ---- conversions and limits ---------------------------------------------------------------------------
    def _to_motor(self, position: int) -> float:
        return (position - self._shift) / self._k_motor

    def _clamp_limits(self, motor: float) -> float:
        v = self.dev.values
        lo, hi = v[(0x607D, 1)], v[(0x607D, 2)]
        if lo >= hi:                                            # CiA 402: min ≥ max switches the limits off
            self._limited = False
            return motor
        shift, k = self._shift, self._k_motor
        lo_m, hi_m = (lo - shift) / k, (hi - shift) / k
        self._limited = not lo_m <= motor <= hi_m
        # min(max(motor, lo_m), hi_m), spelt out (the builtins cost more than the comparisons)
        motor = lo_m if lo_m > motor else motor
        return hi_m if hi_m < motor else motor

    _limited = False

    # ---- actual values into the dictionary --------------------------------------------------------------
    # Each actual value is computed from the FMU's outputs. Every cycle only the ones a valid TPDO maps (and the
    # statusword) are written into the dictionary; an SDO read computes its value fresh (on_read). Writing all
    # twelve every cycle was a third of the plant's cycle.
    def _actual(self, key) -> int:
        out = self.out
        k = self._k_motor
        index = key[0]
        if index == 0x6064:
            return int(round(out[OUT_POSITION_ACTUAL] * k)) + self._shift
        if index == 0x6063:
            return int(round(out[OUT_POSITION_ACTUAL] * k))
        if index == 0x6062:
            return int(round(out[OUT_POSITION_DEMAND] * k)) + self._shift
        if index == 0x606C:
            return int(round(out[OUT_VELOCITY_ACTUAL] * k))
        if index == 0x606B:
            return int(round(out[OUT_VELOCITY_DEMAND] * k))
        if index == 0x6077:
            return _i16(out[OUT_TORQUE_ACTUAL] * self._per_mille)
        if index == 0x6074:
            return _i16(out[OUT_TORQUE_DEMAND] * self._per_mille)
        if index == 0x6078:
            return _i16(out[OUT_CURRENT] * self._current_per_mille)
        if index == 0x60F4:
            if not self.psm.drive_function_enabled:
                return 0
            return int(round(out[OUT_POSITION_DEMAND] * k)) - int(round(out[OUT_POSITION_ACTUAL] * k))
        if index == 0x60FD:
            return 0x4 if out[OUT_LINK_POSITION] >= self.model.home_switch else 0
        if index == 0x6061:
            return int(self._mode)
        return self._statusword()

    def _install_actual_reads(self) -> None:
        for key in ACTUAL_VALUES:
            self.dev.on_read[key] = lambda key=key: self._actual(key)

    def _live_keys(self) -> tuple:
        """The actual values valid TPDOs map (rebuilt when the device recompiles its PDOs)."""
        dev = self.dev
        stamp = dev.pdo_generation
        if stamp != self._live_stamp:
            keys = {key for p in dev._sync_tpdos + dev._event_tpdos for key in p.layout.keys}
            self._live = tuple(key for key in ACTUAL_VALUES if key in keys and key != (0x6041, 0))
            self._live_stamp = stamp
        return self._live

    _live_stamp = None
    _live: tuple = ()
    _bits_state = None              # the state whose statusword bits _bits holds
    _bits = 0

    def _publish(self, now: float) -> None:
        v = self.dev.values
        live = self._live if self.dev.pdo_generation == self._live_stamp else self._live_keys()
        if live:
            out = self.out
            for key in live:
                # the two a CSP drive's TPDO carries, inline (as _actual computes them); the rest through it
                index = key[0]
                if index == 0x6064:
                    v[key] = round(out[OUT_POSITION_ACTUAL] * self._k_motor) + self._shift
                elif index == 0x6077:
                    r = round(out[OUT_TORQUE_ACTUAL] * self._per_mille)
                    v[key] = r if -32768 <= r <= 32767 else (32767 if r > 0 else -32768)
                else:
                    v[key] = self._actual(key)
        v[(0x6041, 0)] = self._statusword()

    def _statusword(self) -> int:
        psm = self.psm
        state = psm.state
        if state is not self._bits_state:            # the state's bits change only with the state
            self._bits_state = state
            self._bits = psm.statusword_bits() | SW_REMOTE
        sw = self._bits
        out = self.out
        if out[OUT_TORQUE_SATURATED] > 0.5 or self._limited:
            sw |= SW_INTERNAL_LIMIT
        if self.fault_code and state is not FAULT and state is not FAULT_REACTION_ACTIVE:
            sw |= SW_WARNING
        mode = self._mode
        if state is QUICK_STOP_ACTIVE or (psm.stop is not None and state is OPERATION_ENABLED):
            if self._still >= STANDSTILL_CYCLES or psm.stop is None:
                sw |= SW_TARGET_REACHED
            return sw
        if state is not OPERATION_ENABLED:
            return sw
        if mode in (CSP, CSV, CST):
            sw |= SW_OMS12                                       # drive follows the command value
            if mode == CSP and out[OUT_FOLLOWING_ERROR_FAULT] > 0.5:
                sw |= SW_OMS13
        elif mode == PP:
            if self._ack:
                sw |= SW_OMS12
            if self._reached_for >= self._window_cycles(0x6068):
                sw |= SW_TARGET_REACHED
        elif mode == PV:
            if self._at_speed_for >= self._window_cycles(0x606E):
                sw |= SW_TARGET_REACHED
            if abs(out[OUT_VELOCITY_ACTUAL]) * self._k_motor <= self.dev.values[(0x606D, 0)]:
                sw |= SW_OMS12                                   # speed = 0
        elif mode == HM:
            h = self.homing
            if h.attained:
                sw |= SW_OMS12 | SW_TARGET_REACHED
            elif h.phase == "error":
                sw |= SW_OMS13
            elif h.phase == "idle":
                sw |= SW_TARGET_REACHED
        return sw

    def _window_cycles(self, index: int) -> int:
        """A window time object (ms) in whole cycles, at least one."""
        return max(1, math.ceil(self.dev.values[(index, 0)] * 1e-3 / self.cycle - 1e-9))

    # ---- for tests and the plant's record -----------------------------------------------------------------
    @property
    def link_position(self) -> float:
        """rad, the true link angle (the plant's truth, not what the encoder says)."""
        return self.out[OUT_LINK_POSITION]

    @property
    def link_velocity(self) -> float:
        return self.out[OUT_LINK_VELOCITY]

    @property
    def motor_torque(self) -> float:
        """N·m, motor air-gap torque."""
        return self.out[OUT_TORQUE_ACTUAL]

    @property
    def shaft_torque(self) -> float:
        """N·m, link side: what the gear transmits."""
        return self.out[OUT_SHAFT_TORQUE]

    @property
    def motor_position(self) -> float:
        return self.out[OUT_MOTOR_POSITION]

    @property
    def following_error(self) -> float:
        """rad, motor side: demand − actual."""
        return self.out[OUT_POSITION_DEMAND] - self.out[OUT_POSITION_ACTUAL]

    @property
    def state(self) -> State:
        return self.psm.state

    def close(self) -> None:
        self.fmu.close()


def _i16(x: float) -> int:
    r = int(round(x))
    return r if -32768 <= r <= 32767 else (32767 if r > 0 else -32768)
