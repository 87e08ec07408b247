"""Gains of the drive's cascaded loops from target bandwidths, and the bandwidths a set of gains predicts.

The design model is the one in the FMU: a velocity PI ``vel_kp (1 + 1/(vel_ti s))`` on an inertia ``J``
(motor plus reflected load, motor side) behind the current loop, a first-order lag of bandwidth
``current_bw``, with the velocity measured through a first-order filter ``vel_filter_tc``; the position
loop is a P gain ``pos_kp`` around it. Rules used by ``gains_for``:

- ``vel_kp = 2 pi f_v J``: the open velocity loop crosses 0 dB at ``f_v`` (for lags well above it);
- ``vel_ti = integral_ratio / (2 pi f_v)``: the PI's zero a factor ``integral_ratio`` below ``f_v``;
- ``pos_kp = 2 pi f_v / position_ratio``: the position loop a factor ``position_ratio`` slower;
- the current loop's time constant ``1 / (2 pi current_bw)``.

``bandwidths_of`` inverts the rules; ``velocity_bandwidth`` gives the -3 dB frequency of the closed velocity
loop (what a sine sweep on the drive measures), from ``velocity_response``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from .errors import ServoParameterError


@dataclass(frozen=True)
class Gains:
    """Controller gains, SI: vel_kp N·m·s/rad, vel_ti s, pos_kp 1/s, current_bw Hz."""

    vel_kp: float
    vel_ti: float
    pos_kp: float
    current_bw: float

    @property
    def current_tc(self) -> float:
        """Time constant of the current loop's first-order lag, s."""
        return 1.0 / (2.0 * math.pi * self.current_bw)


@dataclass(frozen=True)
class Bandwidths:
    """Loop bandwidths, Hz: velocity crossover, position crossover, current loop."""

    velocity: float
    position: float
    current: float


def total_inertia(motor_inertia: float, load_inertia: float, gear_ratio: float) -> float:
    """Inertia seen by the motor, kg·m²: J_motor + J_load(link side) / N²."""
    return motor_inertia + load_inertia / (gear_ratio * gear_ratio)


def gains_for(inertia: float, velocity_bw: float, *, current_bw: float = 1000.0, integral_ratio: float = 4.0,
              position_ratio: float = 4.0) -> Gains:
    """Gains for a velocity-loop crossover ``velocity_bw`` [Hz] on ``inertia`` [kg·m², motor side]."""
    _positive("inertia", inertia)
    _positive("velocity_bw", velocity_bw)
    _positive("current_bw", current_bw)
    _positive("integral_ratio", integral_ratio)
    _positive("position_ratio", position_ratio)
    w = 2.0 * math.pi * velocity_bw
    return Gains(vel_kp=w * inertia, vel_ti=integral_ratio / w, pos_kp=w / position_ratio, current_bw=current_bw)


def bandwidths_of(gains: Gains, inertia: float) -> Bandwidths:
    """The crossovers the gains were designed for (the inverse of ``gains_for``)."""
    _positive("inertia", inertia)
    return Bandwidths(velocity=gains.vel_kp / (2.0 * math.pi * inertia), position=gains.pos_kp / (2.0 * math.pi),
                      current=gains.current_bw)


def velocity_response(gains: Gains, inertia: float, frequency: float, *, vel_filter_tc: float = 0.0,
                      delay: float = 0.0) -> complex:
    """Closed velocity loop, true motor velocity over velocity reference, at ``frequency`` [Hz].

    ``delay`` [s] is any dead time in the loop beyond the lags (a sampled drive adds about half a sample).
    """
    s = 2j * math.pi * frequency
    pi = gains.vel_kp * (1.0 + (1.0 / (gains.vel_ti * s) if gains.vel_ti > 0 else 0.0))
    plant = 1.0 / (inertia * s) / (gains.current_tc * s + 1.0) * complex(math.cos(-2 * math.pi * frequency * delay),
                                                                          math.sin(-2 * math.pi * frequency * delay))
    sensor = 1.0 / (vel_filter_tc * s + 1.0)
    return pi * plant / (1.0 + pi * plant * sensor)


def velocity_bandwidth(gains: Gains, inertia: float, *, vel_filter_tc: float = 0.0, delay: float = 0.0) -> float:
    """The -3 dB frequency [Hz] of the closed velocity loop: the lowest frequency where |T| falls to 1/sqrt(2)."""
    _positive("inertia", inertia)
    _positive("vel_kp", gains.vel_kp)
    level = 1.0 / math.sqrt(2.0)

    def gap(f: float) -> float:
        return abs(velocity_response(gains, inertia, f, vel_filter_tc=vel_filter_tc, delay=delay)) - level

    f_lo = bandwidths_of(gains, inertia).velocity / 100.0
    f_hi = f_lo
    for _ in range(400):  # walk up in 2 % steps to the first crossing
        f_hi = f_lo * 1.02
        if gap(f_hi) < 0.0:
            break
        f_lo = f_hi
    else:
        raise ServoParameterError("velocity_bandwidth: the closed loop does not fall to -3 dB below 25x its crossover")
    for _ in range(60):
        mid = 0.5 * (f_lo + f_hi)
        if gap(mid) < 0.0:
            f_hi = mid
        else:
            f_lo = mid
    return 0.5 * (f_lo + f_hi)


def _positive(name: str, value: float) -> None:
    if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
        raise ServoParameterError(f"tuning: {name} = {value!r} must be a positive number")
