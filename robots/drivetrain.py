"""Per-joint drive-train data (motor, reducer, friction, encoder) in SI units, plus the wire scalings.

Motor side vs link side: q_motor = gear_ratio · q_link (same sign). Torques: tau_link = gear_ratio · tau_motor
(losses are in the friction terms, which act on the motor shaft).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

INT32_MAX = 2**31 - 1
SQRT3 = math.sqrt(3.0)


@dataclass(frozen=True)
class Motor:
    """A permanent-magnet synchronous servo motor (sinusoidal back-EMF)."""

    rated_torque: float        # N·m, continuous at rated speed
    peak_torque: float         # N·m, short-time maximum
    rotor_inertia: float       # kg·m²
    torque_constant: float     # N·m per A rms (phase current)
    phase_resistance: float    # Ω, line to neutral
    phase_inductance: float    # H, line to neutral
    back_emf_constant: float   # V·s/rad: V rms line to line per rad/s of the shaft
    rated_speed: float         # rad/s
    max_speed: float           # rad/s
    bus_voltage: float         # V, DC link of the drive

    @property
    def back_emf_phase_peak(self) -> float:
        """V·s/rad, peak phase voltage per rad/s = pole pairs × PM flux linkage (amplitude-invariant dq)."""
        return self.back_emf_constant * math.sqrt(2.0) / SQRT3

    @property
    def torque_constant_dq(self) -> float:
        """N·m per A of q-axis current in the amplitude-invariant dq frame (= peak phase current).

        T = 1.5·p·ψ·i_q, so Kt_dq = 1.5·back_emf_phase_peak = Kt_rms/√2. Mixing the two is the factor-2.1 trap."""
        return 1.5 * self.back_emf_phase_peak

    @property
    def rated_current(self) -> float:
        """A rms."""
        return self.rated_torque / self.torque_constant

    @property
    def peak_current(self) -> float:
        """A rms."""
        return self.peak_torque / self.torque_constant

    @property
    def max_line_voltage(self) -> float:
        """V rms line to line a sine-modulated inverter makes from the bus (space-vector limit Vdc/√2)."""
        return self.bus_voltage / math.sqrt(2.0)


@dataclass(frozen=True)
class Friction:
    """Motor-side friction: Stribeck curve tau(v) = sign(v)·(Tc + (Ts − Tc)·exp(−(v/vs)²)) + b·v; bristle_* for LuGre."""

    coulomb: float             # N·m
    static: float              # N·m (breakaway), ≥ coulomb
    stribeck_velocity: float   # rad/s, motor side
    viscous: float             # N·m·s/rad
    bristle_stiffness: float   # N·m/rad (LuGre σ0)
    bristle_damping: float     # N·m·s/rad (LuGre σ1)

    def steady_state(self, v: float) -> float:
        """Friction torque (N·m) at a constant motor speed v (rad/s); 0 at standstill."""
        if v == 0.0:
            return 0.0
        g = self.coulomb + (self.static - self.coulomb) * math.exp(-((v / self.stribeck_velocity) ** 2))
        return math.copysign(g, v) + self.viscous * v


@dataclass(frozen=True)
class DriveTrain:
    """One joint's drive: motor → reducer (compliant) → link. Wire units derive from gear_ratio and encoder."""

    joint: str
    reducer: str                # what kind of reducer, for people
    gear_ratio: float           # motor turns per link turn (0x6091 motor revolutions per shaft revolution)
    motor: Motor
    gear_stiffness: float       # N·m/rad, link side
    gear_damping: float         # N·m·s/rad, link side
    friction: Friction
    encoder_increments: int     # per motor revolution (0x608F)

    @property
    def increments_per_rad(self) -> float:
        """Encoder increments per rad of the link."""
        return self.gear_ratio * self.encoder_increments / (2.0 * math.pi)

    def to_increments(self, q_link: float) -> int:
        """Link angle (rad) → position on the wire (increments, rounded)."""
        return int(round(q_link * self.increments_per_rad))

    def from_increments(self, inc: int) -> float:
        """Position on the wire (increments) → link angle (rad)."""
        return inc / self.increments_per_rad

    @property
    def rated_link_torque(self) -> float:
        return self.motor.rated_torque * self.gear_ratio

    @property
    def peak_link_torque(self) -> float:
        return self.motor.peak_torque * self.gear_ratio

    @property
    def reflected_rotor_inertia(self) -> float:
        """kg·m², the rotor seen from the link side (J_m·N²)."""
        return self.motor.rotor_inertia * self.gear_ratio**2
