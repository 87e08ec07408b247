"""The step tests' set-point sequences, sized from the node's own settings so that the axis stays safe.

Velocity step (CSV, motor side): from rest to a bias speed v1 = Δv (not measured: it starts through the
breakaway friction), then the measured steps v1 → 2Δv → v1, rest, and the same mirrored (−v1 → −2Δv → −v1),
rest. The mirrored half brings the axis back, so every excursion is on one side of where it started, and the
four steps see friction and gravity from both sides. Δv is sized so that the proportional kick Kv·Δv is a
``torque_budget`` fraction of rated torque (the current loop stays linear), the dwell from the integral time
(the PI's slow mode settles in about 3 Ti; 6 Ti leaves the last fifth of each dwell settled for the figures).

Position step (CSP, motor side): +Δθ and back, sized so that the torque the loops ask for at the step,
Kv·(ff / cycle + Kp)·Δθ, is within the same budget (with velocity feed-forward ff a step in position reaches
the velocity loop as a one-cycle pulse of Δθ / cycle: the session switches it off for the test), and half
the following-error window at most. ``friction_ratio`` says how far that torque is above the Coulomb
friction: near 1 the axis creeps by stick-slip more than it answers as a loop, and the report says so.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from gateway.commission.analysis import FINAL_FRACTION, StepWindow
from gateway.commission.errors import MeasurementError
from gateway.commission.identify import LoopSettings, Scaling

LEAD = 0.05                  # s at rest before the first set-point change
DWELL_MIN, DWELL_MAX = 0.2, 1.5
MIN_POSITION_STEP = 200      # increments: below this the encoder's resolution shows in the figures


def _cycles(duration: float, cycle: float) -> int:
    return max(1, int(round(duration / cycle)))


@dataclass(frozen=True)
class VelocityStepPlan:
    amplitude: float         # rad/s, motor: Δv
    dwell: float             # s per level
    direction: int           # +1 / -1: the side the axis moves to first
    lead: float = LEAD

    @property
    def rest(self) -> float:
        return 0.5 * self.dwell

    def commands(self, cycle: float) -> tuple[np.ndarray, list[StepWindow]]:
        """Commanded motor velocity per cycle and the measured steps in it."""
        n = _cycles(self.dwell, cycle)
        before = max(3, int(round(FINAL_FRACTION * n)))
        d, dv = self.direction, self.amplitude
        levels = [(0.0, _cycles(self.lead, cycle))]
        for side in (d, -d):
            levels += [(side * dv, n), (side * 2 * dv, n), (side * dv, n), (0.0, _cycles(self.rest, cycle))]
        out, windows, k = [], [], 0
        for i, (v, count) in enumerate(levels):
            if i in (2, 3, 6, 7):            # v1 → v2 and v2 → v1 of each side
                windows.append(StepWindow(k, k + count, before, v - levels[i - 1][0]))
            out += [v] * count
            k += count
        return np.array(out), windows

    def travel(self, cycle: float) -> float:
        """rad (motor): the furthest the axis gets from where it started, with 10 % for the transients."""
        cmd, _ = self.commands(cycle)
        return 1.1 * float(np.max(np.abs(np.cumsum(cmd) * cycle)))

    @property
    def duration(self) -> float:
        return self.lead + 2 * (3 * self.dwell + self.rest)


@dataclass(frozen=True)
class PositionStepPlan:
    amplitude: float         # rad, motor: Δθ
    dwell: float             # s at each position
    direction: int
    lead: float = LEAD
    friction_ratio: float = math.inf    # the loops' torque at the step over the Coulomb friction

    def commands(self, cycle: float) -> tuple[np.ndarray, list[StepWindow]]:
        """Commanded motor position per cycle, as an offset from the start, and the two steps in it."""
        n = _cycles(self.dwell, cycle)
        lead = _cycles(self.lead, cycle)
        before = max(3, min(lead, int(round(FINAL_FRACTION * n))))
        step = self.direction * self.amplitude
        out = np.r_[np.zeros(lead), np.full(n, step), np.zeros(n)]
        return out, [StepWindow(lead, lead + n, before, step), StepWindow(lead + n, lead + 2 * n, before, -step)]

    @property
    def duration(self) -> float:
        return self.lead + 2 * self.dwell


def plan_velocity_step(settings: LoopSettings, scaling: Scaling, *, motor_max_speed: float, cycle: float,
                       direction: int, torque_budget: float, max_travel: float) -> VelocityStepPlan:
    """``max_travel`` rad of the link at most; ``motor_max_speed`` rad/s."""
    if settings.vel_kp <= 0:
        raise MeasurementError("velocity loop gain 0x2001 is 0: there is no velocity loop to measure")
    dwell = min(DWELL_MAX, max(DWELL_MIN, 6.0 * settings.vel_ti)) if settings.vel_ti > 0 else 0.5
    dwell = _cycles(dwell, cycle) * cycle
    dv = torque_budget * scaling.rated_torque / settings.vel_kp
    dv = min(dv, 0.05 * motor_max_speed)                  # the top level 2Δv at a tenth of the motor's speed
    probe = VelocityStepPlan(1.0, dwell, direction)
    dv = min(dv, max_travel * scaling.gear_ratio / probe.travel(cycle))
    return VelocityStepPlan(dv, dwell, direction)


def plan_position_step(settings: LoopSettings, scaling: Scaling, *, fe_window: float, cycle: float,
                       direction: int, torque_budget: float, friction: float = 0.0) -> PositionStepPlan:
    """``fe_window`` rad of the motor (0x6065 / increments per motor rad; 0 = none); ``friction`` N·m (Coulomb,
    motor side, 0x2010:7)."""
    if settings.pos_kp <= 0:
        raise MeasurementError("position loop gain 0x2000 is 0: there is no position loop to measure")
    kick = settings.vel_kp * (settings.vel_ff_gain / cycle + settings.pos_kp)
    step = torque_budget * scaling.rated_torque / kick
    if fe_window > 0:
        step = min(step, 0.5 * fe_window)
    ratio = settings.vel_kp * settings.pos_kp * step / friction if friction > 0 else math.inf
    if step * scaling.increments_per_motor_rad < MIN_POSITION_STEP:
        raise MeasurementError(f"the position step that stays within the torque budget and the following-error "
                               f"window is {step * scaling.increments_per_motor_rad:.0f} increments, too small "
                               f"to measure (at least {MIN_POSITION_STEP})")
    # P position loop around a PI velocity loop: the slowest mode is the position loop's or the PI's zero
    slow = max(1.0 / settings.pos_kp, settings.vel_ti)
    dwell = _cycles(min(2.0 * DWELL_MAX, max(DWELL_MIN, 8.0 * slow)), cycle) * cycle
    return PositionStepPlan(step, dwell, direction, friction_ratio=ratio)
