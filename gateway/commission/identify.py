"""What the node says it is: identity, wire scaling, drive-train data and loop settings, read by SDO.

Each reader takes ``read(index, sub) -> value`` (typed by the EDS) so the same code serves any SDO client.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Callable

from fmu.tuning import Gains

Read = Callable[[int, int], object]

CIA402_PROFILE = 402
TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class Scaling:
    """The factor group: encoder increments per motor turn, motor turns per link turn, rated torque."""

    increments_per_motor_turn: float     # 0x608F:1 / 0x608F:2
    gear_ratio: float                    # 0x6091:1 / 0x6091:2
    rated_torque: float                  # N·m (0x6076, mN·m on the wire)
    rated_current: float                 # A (0x6075, mA)

    @property
    def increments_per_motor_rad(self) -> float:
        return self.increments_per_motor_turn / TWO_PI

    @property
    def increments_per_link_rad(self) -> float:
        return self.increments_per_motor_turn * self.gear_ratio / TWO_PI

    def torque(self, per_mille: float) -> float:
        """‰ of rated torque → N·m (motor)."""
        return per_mille * 1e-3 * self.rated_torque


@dataclass(frozen=True)
class DriveTrainData:
    """0x2010: the drive train as the drive knows it (SI; gear data link side, friction motor side)."""

    gear_stiffness: float        # N·m/rad
    gear_damping: float          # N·m·s/rad
    motor_inertia: float         # kg·m²
    torque_constant: float       # N·m/A
    rated_current: float         # A
    peak_current: float          # A
    coulomb_friction: float      # N·m
    viscous_friction: float      # N·m·s/rad


@dataclass(frozen=True)
class Identity:
    node: int
    device_type: int
    vendor_id: int
    product_code: int
    revision: int
    serial: int
    device_name: str
    hardware_version: str
    software_version: str
    axis_name: str
    scaling: Scaling
    drive_train: DriveTrainData

    @property
    def profile(self) -> int:
        return self.device_type & 0xFFFF

    def as_dict(self) -> dict:
        d = asdict(self)
        for k in ("device_type", "vendor_id", "product_code", "revision", "serial"):
            d[k] = f"0x{d[k]:08X}"
        return d


def read_identity(node: int, read: Read) -> Identity:
    scaling = Scaling(
        increments_per_motor_turn=read(0x608F, 1) / read(0x608F, 2),
        gear_ratio=read(0x6091, 1) / read(0x6091, 2),
        rated_torque=read(0x6076, 0) * 1e-3,
        rated_current=read(0x6075, 0) * 1e-3)
    train = DriveTrainData(*(float(read(0x2010, sub)) for sub in range(1, 9)))
    return Identity(
        node=node, device_type=read(0x1000, 0), vendor_id=read(0x1018, 1), product_code=read(0x1018, 2),
        revision=read(0x1018, 3), serial=read(0x1018, 4), device_name=read(0x1008, 0),
        hardware_version=read(0x1009, 0), software_version=read(0x100A, 0), axis_name=read(0x2030, 0),
        scaling=scaling, drive_train=train)


# the vendor objects of the loops, in the order of LoopSettings' fields
LOOP_OBJECTS = {"pos_kp": 0x2000, "vel_kp": 0x2001, "vel_ti": 0x2002, "current_bw": 0x2003, "vel_ff_gain": 0x2004,
                "torque_ff_gain": 0x2005, "vel_filter_tc": 0x2006, "torque_filter_tc": 0x2007}


@dataclass(frozen=True)
class LoopSettings:
    """The drive's loop settings (0x2000..0x2007), SI."""

    pos_kp: float            # 1/s
    vel_kp: float            # N·m·s/rad
    vel_ti: float            # s (0: no integral)
    current_bw: float        # Hz
    vel_ff_gain: float
    torque_ff_gain: float
    vel_filter_tc: float     # s
    torque_filter_tc: float  # s

    @property
    def gains(self) -> Gains:
        return Gains(vel_kp=self.vel_kp, vel_ti=self.vel_ti, pos_kp=self.pos_kp, current_bw=self.current_bw)

    def as_dict(self) -> dict:
        return asdict(self)


def read_loop_settings(read: Read) -> LoopSettings:
    return LoopSettings(**{name: float(read(index, 0)) for name, index in LOOP_OBJECTS.items()})
