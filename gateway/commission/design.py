"""The velocity loop's design model for tuning: a PI on a two-mass drive train, as identified on the node.

The drive's loops are those of ``fmu.tuning`` (velocity PI, first-order current loop, velocity feedback
filter); what that module's rigid-inertia model leaves out and a robot axis has is the reducer's compliance.
Motor side, with the load reflected through the gear (J_L = J_link / N², k' = k / N², c' = c / N²):

    ω_m / τ = 1 / (J_m s + b + Z J_L s / (J_L s + Z)),   Z = k'/s + c'

which is 1 / (J s) well below the anti-resonance sqrt(k / J_link) and 1 / (J_m s) above it. The closed loop
is taken from the commanded velocity as the drive receives it (interpolated linearly across the cycle: a
sinc² in magnitude) to the velocity actual value it reports (behind the feedback filter), with the drive's
own sampling as a small dead time. J comes from the step (``analysis.inertia_from_step``), J_m, k, c, b from
the node's drive-train data (0x2010), N from 0x6091, the loop's lags from 0x2003, 0x2006, 0x2007.

Tuning rules (``Rules``): the gains of ``fmu.tuning.gains_for`` (integral time ``integral_ratio`` below the
crossover, position loop ``position_ratio`` below it), the crossover chosen so that the model's -3 dB
bandwidth is the target. A target is refused when its crossover would be above half the gear's
anti-resonance (above it the motor-side loop holds the motor while the link rings on the gear's own few
percent of damping: the rule the drive's factory tuning follows), above a fifth of the current loop's
bandwidth (phase lost there), or when the bandwidth could not be verified from one TPDO per cycle.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from fmu.tuning import Gains, gains_for

DRIVE_DELAY = 75e-6          # s: the drive's internal sampling (a 50 µs loop: measurement and hold)
TWO_PI = 2.0 * math.pi


class UnreachableTarget(ValueError):
    """A target bandwidth the node cannot reach (or that cannot be verified); one line saying why."""


@dataclass(frozen=True)
class Rules:
    integral_ratio: float = 4.0          # the PI's zero this factor below the crossover
    position_ratio: float = 4.0          # the position loop's crossover this factor below
    antiresonance_fraction: float = 0.5  # crossover at most this fraction of the gear's anti-resonance
    current_ratio: float = 5.0           # crossover at most the current-loop bandwidth over this
    samples_per_period: float = 10.0     # bandwidth at most 1 / (this × cycle): measurable from the TPDOs


@dataclass(frozen=True)
class DriveTrain:
    """Two-mass drive train, motor side except ``stiffness``/``damping``/``load_inertia_link`` (link side)."""

    inertia: float               # kg·m², total seen by the motor (identified)
    motor_inertia: float         # kg·m² (0x2010:3)
    gear_ratio: float            # motor turns per link turn (0x6091)
    stiffness: float             # N·m/rad, link side (0x2010:1)
    damping: float               # N·m·s/rad, link side (0x2010:2)
    viscous: float = 0.0         # N·m·s/rad, motor side (0x2010:8)

    @property
    def reflected_load(self) -> float:
        """kg·m², the load beyond the motor seen by the motor (never below 1 % of the motor's)."""
        return max(self.inertia - self.motor_inertia, 0.01 * self.motor_inertia)

    @property
    def load_inertia_link(self) -> float:
        return self.reflected_load * self.gear_ratio ** 2

    @property
    def antiresonance(self) -> float:
        """Hz: the link swinging on the gear against a motor held still."""
        return math.sqrt(self.stiffness / self.load_inertia_link) / TWO_PI

    def plant(self, s: np.ndarray) -> np.ndarray:
        """ω_m / τ at Laplace points ``s``."""
        n2 = self.gear_ratio ** 2
        jl = self.reflected_load
        z = self.stiffness / n2 / s + self.damping / n2
        return 1.0 / (self.motor_inertia * s + self.viscous + z * jl * s / (jl * s + z))


@dataclass(frozen=True)
class LoopModel:
    train: DriveTrain
    current_bw: float            # Hz (0x2003)
    vel_filter_tc: float         # s (0x2006)
    torque_filter_tc: float      # s (0x2007)
    cycle: float                 # s, the communication cycle the command is interpolated over
    delay: float = DRIVE_DELAY   # s, dead time inside the loop

    def response(self, gains: Gains, f) -> np.ndarray:
        """Velocity actual value over commanded velocity at frequencies ``f`` [Hz]."""
        f = np.asarray(f, dtype=float)
        s = 2j * math.pi * f
        pi = gains.vel_kp * (1.0 + (1.0 / (gains.vel_ti * s) if gains.vel_ti > 0 else 0.0))
        lag = 1.0 / (s / (TWO_PI * gains.current_bw) + 1.0) / (self.torque_filter_tc * s + 1.0) \
            * np.exp(-s * self.delay)
        sensor = 1.0 / (self.vel_filter_tc * s + 1.0)
        forward = pi * lag * self.train.plant(s)
        closed = forward / (1.0 + forward * sensor)
        return closed * sensor * np.sinc(f * self.cycle) ** 2

    def bandwidth(self, gains: Gains, f_max: float | None = None) -> float:
        """The model's -3 dB frequency [Hz] (lowest), as ``analysis.FrequencyResponse.bandwidth`` measures it;
        nan when the response stays above -3 dB up to ``f_max`` (default 0.4 / cycle)."""
        f_hi = f_max if f_max is not None else 0.4 / self.cycle
        f = np.geomspace(0.05, f_hi, 1500)
        m = np.abs(self.response(gains, f))
        below = np.nonzero(m < 1.0 / math.sqrt(2.0))[0]
        if len(below) == 0:
            return math.nan
        k = int(below[0])
        if k == 0:
            return float(f[0])
        level = 1.0 / math.sqrt(2.0)
        return float(f[k - 1] + (f[k] - f[k - 1]) * (m[k - 1] - level) / (m[k - 1] - m[k]))

    def gains_at(self, crossover: float, rules: Rules) -> Gains:
        return gains_for(self.train.inertia, crossover, current_bw=self.current_bw,
                         integral_ratio=rules.integral_ratio, position_ratio=rules.position_ratio)


@dataclass(frozen=True)
class Design:
    target: float                # Hz, -3 dB bandwidth asked for
    crossover: float             # Hz, velocity-loop crossover chosen
    gains: Gains
    predicted: float             # Hz, the model's -3 dB bandwidth with these gains
    max_crossover: float         # Hz, the highest crossover the rules allow
    max_bandwidth: float         # Hz, the model's bandwidth there
    limited_by: str              # what sets max_crossover


def limits(model: LoopModel, rules: Rules) -> tuple[float, str]:
    """The highest crossover [Hz] the rules allow and what sets it."""
    by_gear = rules.antiresonance_fraction * model.train.antiresonance
    by_current = model.current_bw / rules.current_ratio
    if by_gear <= by_current:
        return by_gear, (f"{rules.antiresonance_fraction:g} × the gear's anti-resonance "
                         f"{model.train.antiresonance:.1f} Hz with the identified link load "
                         f"{model.train.load_inertia_link:.3g} kg·m² on {model.train.stiffness:.3g} N·m/rad")
    return by_current, f"the current loop's {model.current_bw:g} Hz / {rules.current_ratio:g}"


def check_measurable(target: float, cycle: float, rules: Rules = Rules()) -> None:
    """UnreachableTarget when ``target`` [Hz] is no bandwidth or one too fast to verify from one TPDO per cycle."""
    if not (math.isfinite(target) and target > 0):
        raise UnreachableTarget(f"target bandwidth {target!r} Hz must be a positive number")
    measurable = 1.0 / (rules.samples_per_period * cycle)
    if target > measurable:
        raise UnreachableTarget(f"target bandwidth {target:g} Hz cannot be verified from one TPDO per "
                                f"{cycle * 1e3:g} ms cycle (at most {measurable:g} Hz, "
                                f"{rules.samples_per_period:g} samples per period)")


def design(model: LoopModel, target: float, rules: Rules = Rules(), *, correction: float = 1.0) -> Design:
    """Gains whose modelled -3 dB bandwidth is ``target`` × ``correction`` (a correction from a measurement
    of a first design: the model's error carried over), within the rules; UnreachableTarget otherwise."""
    check_measurable(target, model.cycle, rules)
    top, why = limits(model, rules)
    top_bw = model.bandwidth(model.gains_at(top, rules))
    goal = target * correction
    if not math.isfinite(top_bw) or goal > top_bw * 1.0001:
        raise UnreachableTarget(f"target bandwidth {target:g} Hz is beyond this axis: it reaches {top_bw:.1f} Hz at "
                                f"most, its velocity-loop crossover being limited to {top:.1f} Hz = {why}")
    lo, hi = goal / 20.0, top
    if model.bandwidth(model.gains_at(lo, rules)) > goal:
        raise UnreachableTarget(f"target bandwidth {target:g} Hz is too low to tune for on this axis")
    for _ in range(60):
        mid = math.sqrt(lo * hi)
        if model.bandwidth(model.gains_at(mid, rules)) < goal:
            lo = mid
        else:
            hi = mid
        if hi / lo < 1.0 + 1e-5:
            break
    crossover = math.sqrt(lo * hi)
    gains = model.gains_at(crossover, rules)
    return Design(target=target, crossover=crossover, gains=gains, predicted=model.bandwidth(gains),
                  max_crossover=top, max_bandwidth=top_bw, limited_by=why)
