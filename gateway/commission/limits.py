"""The limits a commissioning sets from the robot description, as wire values of the node's objects.

Node n drives joint n of the robot (as the plant and ``drives.axis`` number them). From the joint: its range
→ software position limits 0x607D (increments, rounded outwards), its speed → max profile velocity 0x607F,
the motor's maximum speed → 0x6080, the joint's peak torque (URDF effort, at most the motor's peak through
the gear) → max torque 0x6072 (‰ of rated motor torque); the following-error window 0x6065 and timeout
0x6066 are the session's choice (a link angle and a time), there being nothing in a robot description for them.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from gateway.dcf import INT_RANGES
from gateway.commission.errors import CommissionError, WrongNode
from gateway.commission.identify import Scaling


@dataclass(frozen=True)
class LimitSetting:
    index: int
    sub: int
    value: int               # on the wire
    si: float                # what it means, in ``unit``
    unit: str
    name: str                # the EDS name

    @property
    def key(self) -> str:
        return f"0x{self.index:04X}:{self.sub:02X}"

    def as_dict(self) -> dict:
        return {"object": self.key, "name": self.name, "value": self.value, "si": self.si, "unit": self.unit}


def check_drive_train(robot, node: int, scaling: Scaling) -> int:
    """The joint index node ``node`` drives; WrongNode when the node's factor group is not that joint's."""
    j = node - 1
    if not 0 <= j < robot.n:
        raise WrongNode(f"node {node} has no joint on {robot.name} ({robot.n} joints: nodes 1..{robot.n})")
    d = robot.drives[j]
    if abs(scaling.gear_ratio - d.gear_ratio) > 1e-9 * d.gear_ratio or \
            abs(scaling.increments_per_motor_turn - d.encoder_increments) > 1e-9 * d.encoder_increments:
        raise WrongNode(f"node {node} says {scaling.increments_per_motor_turn:g} increments/turn and gear "
                        f"{scaling.gear_ratio:g}:1; {robot.name} {robot.joint_names[j]} has {d.encoder_increments} "
                        f"and {d.gear_ratio:g}:1 (is this the right node, or the right --robot?)")
    return j


def plan_limits(robot, joint: int, scaling: Scaling, od, *, fe_window: float, fe_timeout: float) \
        -> list[LimitSetting]:
    """The limit objects to write for ``joint`` of ``robot`` (fe_window rad of the link, fe_timeout s)."""
    d = robot.drives[joint]
    inc_link, inc_motor = scaling.increments_per_link_rad, scaling.increments_per_motor_rad
    q_min, q_max = float(robot.q_min[joint]), float(robot.q_max[joint])
    v_max = float(robot.v_max[joint])
    peak_motor = min(float(robot.tau_max[joint]) / scaling.gear_ratio, d.motor.peak_torque)
    plan = [
        (0x607D, 1, math.floor(q_min * inc_link), q_min, "rad"),
        (0x607D, 2, math.ceil(q_max * inc_link), q_max, "rad"),
        (0x607F, 0, round(v_max * inc_link), v_max, "rad/s"),
        (0x6080, 0, round(d.motor.max_speed * inc_motor), d.motor.max_speed, "rad/s (motor)"),
        (0x6072, 0, round(peak_motor / scaling.rated_torque * 1000.0), peak_motor, "N·m (motor)"),
        (0x6065, 0, round(fe_window * inc_link), fe_window, "rad"),
        (0x6066, 0, round(fe_timeout * 1e3), fe_timeout, "s"),
    ]
    out = []
    for index, sub, value, si, unit in plan:
        e = od.entry(index, sub)
        lo, hi = INT_RANGES[e.data_type]
        if e.low is not None:
            lo = max(lo, e.low)
        if e.high is not None:
            hi = min(hi, e.high)
        if not lo <= value <= hi:
            raise CommissionError(f"node limits: {e.qualname} 0x{index:04X}:{sub:02X} would be {value} for "
                                  f"{si:.6g} {unit} of {robot.joint_names[joint]}, outside {lo}..{hi}")
        out.append(LimitSetting(index, sub, int(value), si, unit, e.qualname))
    if out[0].value >= out[1].value:
        raise CommissionError(f"{robot.name} {robot.joint_names[joint]}: range {q_min:g}..{q_max:g} rad is empty")
    return out
