"""The servo FMU's parameters as one SI dataclass (names, order and defaults as in modelDescription.xml).

Motor side unless a name says link. The defaults describe a ~1 kW, 3000 min^-1 servo motor (3.2 N·m rated,
9.6 N·m peak, 230 V class: 320 V DC bus) on a 100:1 gear of a robot main axis, its loops tuned with
``tuning.gains_for(3.6e-4 kg·m², 80 Hz)`` (motor plus a 2 kg·m² link load seen through the gear), rounded.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import ClassVar

from .errors import ServoParameterError
from .tuning import Gains


@dataclass(frozen=True)
class ServoParams:
    gear_ratio: float = 100.0              # motor revolutions per link revolution (0x6091)
    motor_inertia: float = 1.6e-4          # kg·m², rotor + brake + gear input
    rated_torque: float = 3.2              # N·m (0x6076), the wire's per-mille base
    peak_torque: float = 9.6               # N·m
    torque_constant: float = 0.62          # N·m per A rms
    phase_resistance: float = 1.2          # Ω per phase (line to neutral)
    back_emf_constant: float = 0.358       # V rms line-to-line per rad/s (k_T = sqrt(3) k_E when ideal)
    dc_bus_voltage: float = 320.0          # V
    current_bw: float = 1000.0             # Hz, closed current loop
    vel_kp: float = 0.18                   # N·m·s/rad
    vel_ti: float = 0.008                  # s, 0 = no integral
    pos_kp: float = 125.0                  # 1/s
    vel_ff_gain: float = 1.0               # -
    torque_ff_gain: float = 0.0            # -
    vel_filter_tc: float = 2.0e-4          # s, 0 = none
    torque_filter_tc: float = 0.0          # s, 0 = none
    gear_stiffness: float = 2.0e5          # N·m/rad, link side
    gear_damping: float = 50.0             # N·m·s/rad, link side
    coulomb: float = 0.12                  # N·m
    static_friction: float = 0.18          # N·m
    stribeck_velocity: float = 2.0         # rad/s
    viscous: float = 4.0e-4                # N·m·s/rad
    lugre_sigma0: float = 5000.0           # N·m/rad
    lugre_sigma1: float = 1.0              # N·m·s/rad
    brake_torque: float = 4.0              # N·m
    encoder_increments: int = 1048576      # per motor revolution (0x608F), 2^20
    index_angle: float = 0.0               # rad
    fe_window: float = 1.0                 # rad (0x6065), 0 = off
    fe_timeout: float = 0.02               # s (0x6066)
    dt: float = 5.0e-5                     # s, internal step, 50e-6 .. 62.5e-6
    initial_link_position: float = 0.0     # rad, link side

    # what a commissioning engineer may change while the drive runs (variability "tunable")
    TUNABLE: ClassVar[frozenset[str]] = frozenset({
        "dc_bus_voltage", "current_bw", "vel_kp", "vel_ti", "pos_kp", "vel_ff_gain", "torque_ff_gain",
        "vel_filter_tc", "torque_filter_tc", "fe_window", "fe_timeout"})

    @classmethod
    def names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in dataclasses.fields(cls))

    def replace(self, **changes: float) -> "ServoParams":
        unknown = sorted(set(changes) - set(self.names()))
        if unknown:
            raise ServoParameterError(f"unknown servo parameter(s): {', '.join(unknown)}")
        return dataclasses.replace(self, **changes)

    def with_gains(self, gains: Gains) -> "ServoParams":
        return self.replace(vel_kp=gains.vel_kp, vel_ti=gains.vel_ti, pos_kp=gains.pos_kp, current_bw=gains.current_bw)

    def total_inertia(self, load_inertia: float) -> float:
        """Motor-side inertia with a link-side load ``load_inertia`` [kg·m²]: J_m + J_l / N²."""
        return self.motor_inertia + load_inertia / (self.gear_ratio * self.gear_ratio)
