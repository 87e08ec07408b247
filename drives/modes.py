"""The drive-side set-point generators of the CiA 402 modes, in SI on the motor side (rad, rad/s, rad/s²).

A real drive runs its profile generator in firmware and hands the demand to its position or velocity loop; so
do these: once per cycle they turn the mode's objects into an ``FmuCommand`` that the servo FMU's loops follow.
Cyclic modes (CSP/CSV/CST) pass the master's set-points through; profile position/velocity plan with Ruckig
(acceleration-limited, i.e. trapezoidal, unless a jerk-limited profile is asked for); homing searches for the
home switch or the encoder's index pulse by moving the axis, exactly as the physical drive would.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from ruckig import ControlInterface, InputParameter, OutputParameter, Result, Ruckig, RuckigError

# FMU control modes (the FMU's IN_MODE): which loop the demand closes.
FMU_OFF, FMU_POSITION, FMU_VELOCITY, FMU_TORQUE = 0, 1, 2, 3


@dataclass
class FmuCommand:
    """What the drive's loops get for the next cycle (motor side, SI)."""
    mode: int = FMU_OFF
    position: float = 0.0
    velocity: float = 0.0
    torque: float = 0.0
    brake: bool = True


class ProfileGenerator:
    """1-DoF Ruckig on the motor position: PP moves, PV ramps, stop ramps. State: the demand (p, v, a)."""

    def __init__(self, cycle: float) -> None:
        self.cycle = cycle
        self._otg = Ruckig(1, cycle)
        self._inp = InputParameter(1)
        self._out = OutputParameter(1)
        self.position = 0.0
        self.velocity = 0.0
        self.acceleration = 0.0
        self.active = False
        self.finished = True
        self._then = None          # a velocity ramp's second leg after a reversal through zero

    def set_cycle(self, cycle: float) -> None:
        self.cycle = cycle
        self._otg.delta_time = cycle

    def reset(self, position: float, velocity: float = 0.0) -> None:
        self.position, self.velocity, self.acceleration = position, velocity, 0.0
        self.active, self.finished = False, True
        self._then = None

    def move_to(self, target: float, v_max: float, a_max: float, d_max: float, j_max: float = math.inf) -> None:
        self._then = None
        inp = self._inp
        inp.control_interface = ControlInterface.Position
        inp.target_position = [target]
        inp.target_velocity = [0.0]
        self._limits(v_max, a_max, d_max, j_max)
        self.active, self.finished = True, False

    @property
    def target_velocity(self) -> float | None:
        """The speed a velocity ramp is heading for (after a stop through zero, if it crosses)."""
        if self._inp.control_interface is not ControlInterface.Velocity:
            return None
        return self._then[0] if self._then is not None else self._inp.target_velocity[0]

    def ramp_to_velocity(self, target: float, a_max: float, d_max: float, j_max: float = math.inf) -> None:
        """Ramp the speed to ``target``: ``a_max`` while |v| grows, ``d_max`` while it shrinks, in either
        direction (CiA 402's profile acceleration and deceleration). A reversal stops first, then speeds up."""
        self._then = None
        if self.velocity * target < 0.0:
            self._then = (target, a_max, d_max, j_max)
            target = 0.0
        inp = self._inp
        inp.control_interface = ControlInterface.Velocity
        inp.target_velocity = [target]
        inp.target_acceleration = [0.0]
        negative = target < 0.0 or (target == 0.0 and self.velocity < 0.0)
        # Ruckig's limits are signed: on the negative side "max_acceleration" is what slows the axis down
        up, down = (d_max, a_max) if negative else (a_max, d_max)
        self._limits(max(abs(target), abs(self.velocity), 1e-9), up, down, j_max)
        self.active, self.finished = True, False

    def _limits(self, v_max: float, a_max: float, d_max: float, j_max: float) -> None:
        inp = self._inp
        a_max, d_max = max(a_max, 1e-9), max(d_max, 1e-9)
        inp.max_velocity = [max(v_max, 1e-9)]
        # Ruckig's min_acceleration carries the deceleration limit; both must be non-zero
        inp.max_acceleration = [a_max]
        inp.min_acceleration = [-d_max]
        # A "linear ramp" (trapezoidal) profile: the acceleration steps within two cycles. Ruckig's infinite-jerk
        # mode fails on some exact-fit stops, so a steep finite jerk stands in for the step.
        steep = max(a_max, d_max) / (2.0 * self.cycle)
        inp.max_jerk = [min(j_max, steep) if j_max > 0 else steep]

    def step(self) -> None:
        if not self.active:
            self.velocity = self.acceleration = 0.0
            return
        inp, out = self._inp, self._out
        inp.current_position = [self.position]
        inp.current_velocity = [self.velocity]
        inp.current_acceleration = [self.acceleration]
        try:
            result = self._otg.update(inp, out)
        except RuckigError:
            result = Result.Error
        if result not in (Result.Working, Result.Finished):
            # a plan Ruckig refuses (limits of zero, NaN): stop where we are rather than jump
            self.velocity = self.acceleration = 0.0
            self.active, self.finished = False, True
            return
        self.position, self.velocity, self.acceleration = (out.new_position[0], out.new_velocity[0],
                                                           out.new_acceleration[0])
        if result is Result.Finished:
            if self._then is not None:                  # stopped on the way through zero: now the other way
                target, a_max, d_max, j_max = self._then
                self.velocity = self.acceleration = 0.0     # at rest, exactly (not a few 1e-15 on)
                self.ramp_to_velocity(target, a_max, d_max, j_max)
                return
            self.finished = True
            if inp.control_interface is ControlInterface.Position:
                self.position, self.velocity, self.acceleration = inp.target_position[0], 0.0, 0.0
                self.active = False


class Homing:
    """Homing methods on the physical home switch and index pulse (CiA 402 methods 3, 4, 19, 20, 33, 34, 35, 37).

    The search runs the axis in velocity mode; the home position comes from the switch edge or from the motor
    position the FMU latched at the index pulse, so it is exact to the encoder's resolution.
    """

    METHODS = (3, 4, 19, 20, 33, 34, 35, 37)

    def __init__(self) -> None:
        self.method = 0
        self.phase = "idle"       # idle | switch | index | stopping | done | error
        self.error = ""
        self.home_motor_position = None   # motor rad where the home position lies
        self._index_count0 = 0
        self._switch0 = False
        self.direction = 1.0

    @property
    def attained(self) -> bool:
        return self.phase == "done"

    @property
    def running(self) -> bool:
        return self.phase in ("switch", "index", "stopping")

    def start(self, method: int, home_switch: bool, index_count: int) -> None:
        self.method, self.error, self.home_motor_position = method, "", None
        if method not in self.METHODS:
            self.phase, self.error = "error", f"homing method {method} not supported"
            return
        self._index_count0 = index_count
        if method in (35, 37):
            self.phase = "done"
            return
        if method in (33, 34):
            self.direction = 1.0 if method == 34 else -1.0
            self.phase = "index"
            return
        # 3/19: positive home switch: move positive while the switch is off, negative while it is on;
        # 4/20: the same, edge approached the other way.
        self._switch0 = home_switch
        self.direction = (-1.0 if home_switch else 1.0) if method in (3, 19) else (1.0 if home_switch else -1.0)
        self.phase = "switch"

    def update(self, home_switch: bool, index_count: int, index_latch: float, motor_position: float) -> None:
        """Advance the search with this cycle's inputs."""
        if self.phase == "switch":
            if home_switch != self._switch0:
                if self.method in (19, 20):
                    self.home_motor_position = motor_position
                    self.phase = "stopping"
                else:
                    # 3/4: from the switch edge, on to the next index pulse in the same direction
                    self._index_count0 = index_count
                    self.phase = "index"
        elif self.phase == "index":
            if index_count != self._index_count0:
                self.home_motor_position = index_latch
                self.phase = "stopping"

    def stopped(self) -> None:
        if self.phase == "stopping":
            self.phase = "done"

    def abort(self, reason: str) -> None:
        self.phase, self.error = "error", reason
