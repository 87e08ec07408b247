"""Gravity loading joint 2 (the lower arm) through the plant's rigid-body dynamics.

Held still in CSP, the drive's torque (0x6077 in ‰ of 0x6076, from the bus) is the robot's gravity torque
g(q) over the gear ratio, give or take what static friction holds; the shaft torque (the plant's truth)
is g(q) itself. Both change with the posture as robots' dynamics.gravity says: stretched out vs folded,
and continuously while the arm is swung slowly, where the difference is the Coulomb friction of the motion.
"""
import math
import struct

import numpy as np
import pytest
from ruckig import InputParameter, OutputParameter, Result, Ruckig

import robots
from plant_helpers import Lockstep

STRETCHED = [0.0, 0.6, 0.0, 0.0, -math.pi / 2, 0.0]     # lower arm forward, forearm horizontal
FOLDED = [0.0, 0.6, 1.5, 0.0, -math.pi / 2, 0.0]        # forearm folded up over the shoulder
NODES = (2, 3)


def enabled(rig):
    rig.start_operational()
    holds = {}
    for n in NODES:
        rig.enable(n, 8)
        holds[n] = rig.read(n, 0x6064)
        rig.rpdo1(n, 0x0F, holds[n])
    return holds


def drive_torque(rig, node) -> float:
    """N·m, motor side, as the bus reports it: 0x6077 (‰ of rated) × 0x6076 (mN·m)."""
    per_mille = rig.read(node, 0x6077)
    return per_mille * 1e-3 * rig.read(node, 0x6076) * 1e-3


def hold(posture):
    with Lockstep(NODES, q_start=posture) as rig:
        enabled(rig)
        rig.sync(1500)
        q = rig.plant.q
        return drive_torque(rig, 2), rig.plant.axis(2).shaft_torque, q


def test_holding_torque_is_gravity_over_the_gear_and_changes_with_posture():
    robot = robots.load("weld6")
    dyn = robot.dynamics()
    drive = robot.drives[1]
    n, static = drive.gear_ratio, drive.friction.static
    results = {}
    for name, posture in (("stretched", STRETCHED), ("folded", FOLDED)):
        torque, shaft, q = hold(posture)
        g = dyn.gravity(q)[1]
        assert np.allclose(q, posture, atol=0.005)                  # held where it powered on
        assert shaft == pytest.approx(g, rel=0.003)                 # at rest the gear carries the load
        # the drive, within what static friction holds (it last moved the arm up after the brake let go,
        # so the bristles stay loaded that way) and one step of 0x6077 (1 ‰ of the rated torque)
        assert abs(torque - g / n) <= static + 2e-3 * drive.motor.rated_torque
        results[name] = torque, g
    (t_s, g_s), (t_f, g_f) = results["stretched"], results["folded"]
    assert abs(g_s) > abs(g_f) + 2.0 * static * n                   # the posture matters more than friction
    assert abs(t_s) > abs(t_f)
    assert (t_s - t_f) == pytest.approx((g_s - g_f) / n, abs=2.0 * static)


def test_torque_follows_gravity_while_the_arm_swings_slowly():
    with Lockstep(NODES, q_start=FOLDED) as rig:
        rig.write(2, 0x1801, 1, 0x40000282)                         # TPDO2 (velocity, torque) on
        holds = enabled(rig)
        rig.sync(300)
        axis = rig.plant.axis(2)
        model = axis.model
        k = model.increments_per_link_rad
        robot = rig.plant.robot
        otg, inp, out = Ruckig(1, rig.plant.cycle), InputParameter(1), OutputParameter(1)
        q0 = holds[2] / k
        v = 0.15
        inp.current_position, inp.current_velocity, inp.current_acceleration = [q0], [0.0], [0.0]
        inp.target_position = [q0 - 0.3]                           # lower arm back: gravity load falls
        inp.max_velocity, inp.max_acceleration, inp.max_jerk = [v], [robot.a_max[1]], [robot.j_max[1]]
        rated = rig.read(2, 0x6076) * 1e-3
        rows = []
        result = Result.Working
        while result == Result.Working:
            result = otg.update(inp, out)
            out.pass_to_input(inp)
            rig.send(0x202, struct.pack("<Hi", 0x0F, round(inp.current_position[0] * k)))
            (tpdo2,) = [f for f in rig.sync() if f.cob_id == 0x282]       # 0x606C, 0x6077
            if abs(inp.current_velocity[0] + v) < 1e-9:
                per_mille = struct.unpack("<ih", tpdo2.data)[1]
                rows.append((per_mille * 1e-3 * rated, rig.plant.dyn.gravity(rig.plant.q)[1], axis.shaft_torque))
        rows = np.array(rows[len(rows) // 4:])                       # steady cruise
        n = model.drive.gear_ratio
        f = model.drive.friction
        coulomb = f.coulomb + f.viscous * v * n                       # sliding at v n rad/s on the motor
        assert np.ptp(rows[:, 1]) > 3 * coulomb * n                  # the load really changes on the way
        # moving the negative way the drive also works against the sliding friction: g/N - friction
        assert rows[:, 0] == pytest.approx(rows[:, 1] / n - coulomb, abs=0.03)
        assert rows[:, 2] == pytest.approx(rows[:, 1], rel=0.01)
