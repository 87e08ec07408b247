"""The model of one servo axis: which joint it drives, its drive train, its wire scaling, its factory settings.

Constant, built once per node from the robot description (Pinocchio's Model side); the drive's state lives in
``drives.servo.ServoDrive``. The factory settings are what the robot maker commissioned into the drive: encoder
resolution and gear ratio of its joint, rated torque and current, limits from the joint's range and speed,
gains tuned for the inertia the joint sees at home. Restore-defaults (0x1011) returns to these.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from fmu import ServoParams
from fmu.tuning import gains_for, total_inertia

TWO_PI = 2.0 * math.pi

# Factory tuning: velocity-loop crossover per joint class, Hz, but at most a fraction of the reducer's
# anti-resonance sqrt(k_gear / J_link) / 2 pi (the link swinging on the gear against a motor held still).
# A motor-side velocity loop much faster than that holds the motor and lets the link ring at the
# anti-resonance on the gear's own ~5 % damping: 40 Hz on J2 (anti-resonance 16 Hz, load/motor inertia
# 15:1) made the link overshoot a velocity step by 70 % and left the position loop's poles at ζ ≈ 0.08.
# At half the anti-resonance the two-mass poles are damped best (ζ ≈ 0.5-1 for load/motor ratios 2-15);
# the plant tests measure the step responses.
VELOCITY_BANDWIDTH = {"main": 40.0, "wrist": 60.0}
ANTIRESONANCE_FRACTION = 0.5
CURRENT_BANDWIDTH = 1500.0
FOLLOWING_ERROR_LINK = math.radians(1.0)     # 0x6065 default: 1° of the link
FOLLOWING_ERROR_TIMEOUT_MS = 10


@dataclass(frozen=True)
class AxisModel:
    node_id: int
    joint: int                  # index into the robot's joints
    joint_name: str
    drive: object               # robots.DriveTrain
    q_min: float                # rad, link
    q_max: float
    v_max: float                # rad/s, link
    a_max: float                # rad/s², link
    q_start: float              # rad, link angle at power-on
    home_switch: float          # rad, link angle of the home switch edge (on above it)
    params: ServoParams         # the FMU's parameters (factory tuning)

    # -- scaling (the wire is motor-encoder increments; the FMU works in motor rad) ------------------------
    @property
    def increments_per_motor_rad(self) -> float:
        return self.drive.encoder_increments / TWO_PI

    @property
    def increments_per_link_rad(self) -> float:
        return self.drive.increments_per_rad

    @property
    def rated_torque(self) -> float:
        """N·m, motor side: the base of the per-mille torques on the wire (0x6076)."""
        return self.drive.motor.rated_torque

    def factory(self) -> dict[tuple[int, int], object]:
        """Object-dictionary values this node leaves the factory with (on top of the EDS defaults)."""
        d, m, p = self.drive, self.drive.motor, self.params
        inc = self.increments_per_link_rad
        motor_inc = self.increments_per_motor_rad
        lo, hi = int(math.floor(self.q_min * inc)), int(math.ceil(self.q_max * inc))
        v_link = self.v_max * inc
        a_link = self.a_max * inc
        return {
            (0x1018, 4): 0x48494C00 + self.node_id,            # "HIL" + node: distinct serial per node
            (0x2030, 0): self.joint_name,
            (0x608F, 1): d.encoder_increments, (0x608F, 2): 1,
            (0x6091, 1): int(round(d.gear_ratio)), (0x6091, 2): 1,
            (0x6076, 0): int(round(m.rated_torque * 1000)),     # mN·m
            (0x6075, 0): int(round(m.rated_current * 1000)),    # mA
            (0x6072, 0): int(min(5000, round(m.peak_torque / m.rated_torque * 1000))),
            (0x6080, 0): _u32(m.max_speed * motor_inc),
            (0x607D, 1): lo, (0x607D, 2): hi,
            (0x607F, 0): _u32(v_link),
            (0x6081, 0): _u32(0.25 * v_link),
            # accelerations in increments/s² overflow UNSIGNED32 on the fast wrist axes: capped there
            (0x6083, 0): _u32(0.5 * a_link),
            (0x6084, 0): _u32(0.5 * a_link),
            (0x6085, 0): _u32(a_link),
            (0x6065, 0): int(round(FOLLOWING_ERROR_LINK * inc)),
            (0x6066, 0): FOLLOWING_ERROR_TIMEOUT_MS,
            (0x6067, 0): int(round(math.radians(0.01) * inc)),
            (0x606D, 0): int(min(65535, round(0.002 * v_link))),
            (0x6099, 1): int(round(0.05 * v_link)), (0x6099, 2): int(round(0.01 * v_link)),
            (0x609A, 0): _u32(0.5 * a_link),
            (0x2000, 0): p.pos_kp, (0x2001, 0): p.vel_kp, (0x2002, 0): p.vel_ti, (0x2003, 0): p.current_bw,
            (0x2004, 0): p.vel_ff_gain, (0x2005, 0): p.torque_ff_gain, (0x2006, 0): p.vel_filter_tc,
            (0x2007, 0): p.torque_filter_tc,
            (0x2010, 1): d.gear_stiffness, (0x2010, 2): d.gear_damping, (0x2010, 3): m.rotor_inertia,
            (0x2010, 4): m.torque_constant, (0x2010, 5): m.rated_current, (0x2010, 6): m.peak_current,
            (0x2010, 7): d.friction.coulomb, (0x2010, 8): d.friction.viscous,
        }


def axis_models(robot, nodes, q_start=None) -> list[AxisModel]:
    """One AxisModel per node; node n drives joint n (1-based) of the robot."""
    q0 = np.array(robot.q_home if q_start is None else q_start, dtype=float)
    # the factory tunes at home, wherever this plant happens to power on
    m_home = np.diag(robot.dynamics().mass_matrix(robot.q_home))
    out = []
    for node in nodes:
        j = node - 1
        if not 0 <= j < robot.n:
            raise ValueError(f"node {node} has no joint on {robot.name} ({robot.n} joints: nodes 1..{robot.n})")
        d = robot.drives[j]
        out.append(AxisModel(node_id=node, joint=j, joint_name=robot.joint_names[j], drive=d,
                             q_min=float(robot.q_min[j]), q_max=float(robot.q_max[j]), v_max=float(robot.v_max[j]),
                             a_max=float(robot.a_max[j]), q_start=float(q0[j]), home_switch=0.0,
                             params=servo_params(d, float(m_home[j]), float(q0[j]), wrist=j >= 3)))
    return out


def gear_antiresonance(drive, link_inertia: float) -> float:
    """Hz: the link swinging on the reducer's stiffness against a motor held still."""
    return math.sqrt(drive.gear_stiffness / link_inertia) / TWO_PI


def factory_velocity_bandwidth(drive, link_inertia: float, *, wrist: bool) -> float:
    """Hz: the velocity-loop crossover the factory tuning aims at (see VELOCITY_BANDWIDTH)."""
    return min(VELOCITY_BANDWIDTH["wrist" if wrist else "main"],
               ANTIRESONANCE_FRACTION * gear_antiresonance(drive, link_inertia))


def servo_params(drive, link_inertia: float, q_start: float, *, wrist: bool) -> ServoParams:
    """The FMU's parameters for a drive train, tuned for the link inertia it sees at home."""
    m, f = drive.motor, drive.friction
    j_total = total_inertia(m.rotor_inertia, link_inertia, drive.gear_ratio)
    gains = gains_for(j_total, factory_velocity_bandwidth(drive, link_inertia, wrist=wrist),
                      current_bw=CURRENT_BANDWIDTH)
    return ServoParams(
        gear_ratio=drive.gear_ratio, motor_inertia=m.rotor_inertia, rated_torque=m.rated_torque,
        peak_torque=m.peak_torque, torque_constant=m.torque_constant, phase_resistance=m.phase_resistance,
        back_emf_constant=m.back_emf_constant, dc_bus_voltage=m.bus_voltage,
        gear_stiffness=drive.gear_stiffness, gear_damping=drive.gear_damping,
        coulomb=f.coulomb, static_friction=f.static, stribeck_velocity=f.stribeck_velocity, viscous=f.viscous,
        lugre_sigma0=f.bristle_stiffness, lugre_sigma1=f.bristle_damping,
        brake_torque=2.0 * m.rated_torque, encoder_increments=drive.encoder_increments,
        fe_window=FOLLOWING_ERROR_LINK * drive.gear_ratio,         # motor rad
        fe_timeout=FOLLOWING_ERROR_TIMEOUT_MS * 1e-3,
        initial_link_position=q_start,
    ).with_gains(gains)


def _u32(x: float) -> int:
    return int(min(2**32 - 1, max(0, round(x))))
