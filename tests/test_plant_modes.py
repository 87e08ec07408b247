"""The drive-side modes on the plant: profile position (the set-point handshake, the profile's velocity and
accelerations, target reached, change set immediately, relative), profile velocity (ramps, speed = 0),
homing on the index pulse (34) and on the home switch (19), cyclic synchronous torque.

Joint 1 (the vertical axis, no gravity load) in a one-node lockstep plant; what is checked is read from
the bus (TPDO1, SDO) and from the plant's truth.
"""
import math

import numpy as np
import pytest

from fmu.variables import OUT_MOTOR_POSITION, OUT_MOTOR_VELOCITY
from plant_helpers import Lockstep, tpdo1

NODE = 1
SETPOINT_ACK, TARGET_REACHED, BIT12, BIT13 = 0x1000, 0x0400, 0x1000, 0x2000
NEW_SET_POINT, CHANGE_IMMEDIATELY, RELATIVE, HALT = 0x10, 0x20, 0x40, 0x100


class Axis:
    """The node, enabled in a mode; ``cw`` sends a controlword by RPDO1 and runs SYNCs, recording the
    statusword and position of each TPDO1 and the position demand value 0x6062."""

    def __init__(self, rig: Lockstep, mode: int, objects: dict | None = None):
        self.rig = rig
        self.axis = rig.plant.axis(NODE)
        self.k = self.axis.model.increments_per_motor_rad
        for index, value in (objects or {}).items():
            rig.write(NODE, index, 0, value)
        rig.start_operational()
        rig.enable(NODE, mode)
        self.start = rig.read(NODE, 0x6064)
        self.status, self.position, self.demand, self.truth = [], [], [], []
        self.link, self.motor = [], []    # the plant's truth each cycle: link and motor shaft angles

    def cw(self, cw: int, cycles: int = 1, target: int = 0) -> int:
        self.rig.rpdo1(NODE, cw, target)
        for _ in range(cycles):
            (tp,) = [f for f in self.rig.sync() if f.cob_id == 0x180 + NODE]
            sw, pos = tpdo1(tp)
            self.status.append(sw)
            self.position.append(pos)
            self.demand.append(self.rig.read(NODE, 0x6062))
            self.truth.append(self.axis.out[OUT_MOTOR_VELOCITY])
            self.link.append(self.axis.link_position)
            self.motor.append(self.axis.out[OUT_MOTOR_POSITION])
        return self.status[-1]

    def demand_velocity(self) -> np.ndarray:
        """Motor rad/s, from the position demand values of successive cycles."""
        return np.diff(np.array(self.demand, dtype=float)) / self.k / self.rig.plant.cycle


def phases(v: np.ndarray, h: float):
    """(peak speed, acceleration while speeding up, deceleration while slowing down) of a demand profile,
    from the middle of each ramp (the steep-jerk corners excluded)."""
    a = np.diff(v) / h
    peak = np.max(np.abs(v))
    rising = (np.abs(v[1:]) > 0.2 * peak) & (np.abs(v[1:]) < 0.8 * peak) & (np.abs(v[1:]) > np.abs(v[:-1]))
    falling = (np.abs(v[1:]) > 0.2 * peak) & (np.abs(v[1:]) < 0.8 * peak) & (np.abs(v[1:]) < np.abs(v[:-1]))
    return peak, np.median(np.abs(a[rising])), np.median(np.abs(a[falling]))


@pytest.fixture
def rig():
    with Lockstep((NODE,)) as r:
        yield r


# ---- profile position ---------------------------------------------------------------------------------------

PROFILE = {0x6081: 150.0, 0x6083: 1500.0, 0x6084: 600.0}          # motor rad/s, rad/s², rad/s²


def pp(rig, extra=None):
    k = rig.plant.axis(NODE).model.increments_per_motor_rad
    objects = {i: round(v * k) for i, v in PROFILE.items()}
    objects.update(extra or {})
    return Axis(rig, 1, objects)


def test_pp_handshake_profile_and_target_reached(rig):
    ax = pp(rig)
    window = rig.read(NODE, 0x6067)
    target = ax.start + round(30.0 * ax.k)                         # 30 motor rad ahead
    sw = ax.cw(0x0F, cycles=20, target=target)
    assert not sw & SETPOINT_ACK and sw & TARGET_REACHED            # idle: no set-point, standing: "reached"
    ax.status, ax.position, ax.demand = [], [], []
    sw = ax.cw(0x0F | NEW_SET_POINT, target=target)
    assert sw & SETPOINT_ACK and not sw & TARGET_REACHED            # acknowledged, moving
    sw = ax.cw(0x0F, cycles=1500, target=target)
    first_clear = ax.status[-1500]
    assert not first_clear & SETPOINT_ACK                           # bit 4 back to 0: ready for the next one
    peak, accel, decel = phases(ax.demand_velocity(), rig.plant.cycle)
    assert peak == pytest.approx(PROFILE[0x6081], rel=0.005)
    assert accel == pytest.approx(PROFILE[0x6083], rel=0.01)
    assert decel == pytest.approx(PROFILE[0x6084], rel=0.01)
    reached = [bool(s & TARGET_REACHED) for s in ax.status]
    assert reached[-1]
    arrived = len(reached) - reached[::-1].index(False)             # reached for good from here on
    time = rig.read(NODE, 0x6068) * 1e-3
    # only once the profile is done and the position has stayed in the window 0x6067 for 0x6068
    done = max(i for i in range(1, len(ax.demand)) if ax.demand[i] != ax.demand[i - 1])
    assert arrived > done
    inside = [abs(p - target) <= window for p in ax.position]
    settle = round(time / rig.plant.cycle)
    assert all(inside[arrived - settle + 1:]) and not inside[arrived - settle]
    for i, r in enumerate(reached):                                 # never without the window time
        if r:
            assert all(inside[max(0, i - settle + 1):i + 1])
    # the profile's duration: accelerate, cruise, decelerate
    distance = 30.0
    v, a, d = PROFILE[0x6081], PROFILE[0x6083], PROFILE[0x6084]
    duration = distance / v + v / (2 * a) + v / (2 * d)
    moving = [i for i in range(1, len(ax.demand)) if ax.demand[i] != ax.demand[i - 1]]
    assert (moving[-1] - moving[0] + 1) * rig.plant.cycle == pytest.approx(duration, abs=0.005)


def test_pp_change_set_immediately_versus_a_buffered_set_point(rig):
    ax = pp(rig)
    first, second = ax.start + round(40.0 * ax.k), ax.start + round(10.0 * ax.k)
    ax.cw(0x0F | NEW_SET_POINT, target=first)
    ax.cw(0x0F, cycles=100, target=first)
    ax.cw(0x0F | NEW_SET_POINT | CHANGE_IMMEDIATELY, target=second)   # at once: turn back towards 10
    ax.cw(0x0F, cycles=1200, target=second)
    assert max(ax.demand) < first                                   # never went on to 40
    assert ax.position[-1] == pytest.approx(second, abs=rig.read(NODE, 0x6067))

    ax.status, ax.position, ax.demand = [], [], []
    third, fourth = second + round(20.0 * ax.k), second + round(5.0 * ax.k)
    ax.cw(0x0F | NEW_SET_POINT, target=third)
    ax.cw(0x0F, cycles=50, target=third)
    ax.cw(0x0F | NEW_SET_POINT, target=fourth)                      # buffered: after 30 is reached
    ax.cw(0x0F, cycles=1500, target=fourth)
    assert max(ax.demand) == third                                  # went all the way to the first
    assert ax.position[-1] == pytest.approx(fourth, abs=rig.read(NODE, 0x6067))


def test_pp_relative_moves_add_to_the_last_target(rig):
    ax = pp(rig)
    step = round(8.0 * ax.k)
    for _ in range(3):
        ax.cw(0x0F | NEW_SET_POINT | RELATIVE, target=step)
        ax.cw(0x0F | RELATIVE, cycles=1000, target=step)
    assert ax.position[-1] == pytest.approx(ax.start + 3 * step, abs=rig.read(NODE, 0x6067))
    assert ax.status[-1] & TARGET_REACHED


def test_pp_honours_the_profile_at_a_2_ms_cycle(rig):
    rig.write(NODE, 0x1006, 0, 2000)                                # the master runs a 2 ms cycle
    ax = pp(rig)
    target = ax.start + round(30.0 * ax.k)
    ax.cw(0x0F | NEW_SET_POINT, target=target)
    ax.cw(0x0F, cycles=800, target=target)
    peak, accel, decel = phases(ax.demand_velocity(), rig.plant.cycle)
    assert rig.plant.cycle == 0.002
    assert peak == pytest.approx(PROFILE[0x6081], rel=0.005)
    assert accel == pytest.approx(PROFILE[0x6083], rel=0.02)
    assert ax.position[-1] == pytest.approx(target, abs=rig.read(NODE, 0x6067))


def test_pp_halt_stops_and_release_carries_on(rig):
    ax = pp(rig, {0x605D: 1})                                     # halt on the profile deceleration
    target = ax.start + round(60.0 * ax.k)
    ax.cw(0x0F | NEW_SET_POINT, target=target)
    ax.cw(0x0F, cycles=200, target=target)
    ax.cw(0x0F | HALT, cycles=400, target=target)
    halted = ax.position[-1]
    assert ax.start < halted < target and abs(ax.truth[-1]) < 0.05
    ax.cw(0x0F, cycles=1000, target=target)
    assert ax.position[-1] == pytest.approx(target, abs=rig.read(NODE, 0x6067))


# ---- profile velocity ---------------------------------------------------------------------------------------

def test_pv_ramps_on_the_profile_and_reports_speed_zero(rig):
    k = rig.plant.axis(NODE).model.increments_per_motor_rad
    ax = Axis(rig, 3, {0x6083: round(800.0 * k), 0x6084: round(400.0 * k)})
    sw = ax.cw(0x0F)
    assert sw & BIT12                                               # standing: speed = 0
    for target in (120.0, -60.0, 0.0):                              # up, reverse through zero, stop
        rig.write(NODE, 0x60FF, 0, round(target * ax.k))
        ax.status, ax.demand, ax.truth = [], [], []
        ax.cw(0x0F, cycles=1200)
        v = ax.demand_velocity()
        a = np.diff(v) / rig.plant.cycle
        steep = np.abs(a) > 1.0
        speeding_up = steep & (np.abs(v[1:]) > np.abs(v[:-1]))
        slowing_down = steep & (np.abs(v[1:]) < np.abs(v[:-1]))
        if speeding_up.any():
            assert np.median(np.abs(a[speeding_up])) == pytest.approx(800.0, rel=0.01)
        if slowing_down.any():
            assert np.median(np.abs(a[slowing_down])) == pytest.approx(400.0, rel=0.01)
        assert ax.truth[-1] == pytest.approx(target, abs=0.005 * 120.0)
        assert ax.status[-1] & TARGET_REACHED
        moving = [abs(x) > 1.0 for x in ax.truth]
        speed_zero = [bool(s & BIT12) for s in ax.status]
        assert [z for z, m in zip(speed_zero, moving) if m] == [False] * sum(moving)
    assert speed_zero[-1]


# ---- homing -------------------------------------------------------------------------------------------------

HOME_OFFSET = 123456


def home(rig, method):
    ax = Axis(rig, 6, {0x6098: method, 0x607C: HOME_OFFSET})
    ax.cw(0x0F)
    ax.cw(0x0F | NEW_SET_POINT)
    for _ in range(40):
        sw = ax.cw(0x0F | NEW_SET_POINT, cycles=100)
        if sw & (BIT12 | BIT13):
            break
    assert sw & BIT12 and sw & TARGET_REACHED and not sw & BIT13, f"homing: statusword 0x{sw:04X}"
    return ax


def go_to(rig, ax, position):
    """After homing, a profile move to ``position``; the true motor angle when it is reached."""
    rig.write(NODE, 0x6060, 0, 1)
    ax.cw(0x0F, target=position)
    ax.cw(0x0F | NEW_SET_POINT, target=position)
    ax.cw(0x0F, cycles=1500, target=position)
    assert ax.status[-1] & TARGET_REACHED
    return ax.axis.out[OUT_MOTOR_POSITION]


def test_homing_on_the_index_pulse_puts_the_home_offset_on_the_mark():
    with Lockstep((NODE,), q_start=[0.002, 0, 0, 0, -math.pi / 2, 0]) as rig:
        start = rig.plant.axis(NODE).out[OUT_MOTOR_POSITION]
        ax = home(rig, 34)                                          # index pulse, positive direction
        mark = 2 * math.pi * math.ceil(start / (2 * math.pi))       # the next mark ahead (index angle 0)
        assert ax.axis.out[OUT_MOTOR_POSITION] > mark               # it went there, and stopped past it
        at = go_to(rig, ax, HOME_OFFSET)
        residual = (ax.position[-1] - HOME_OFFSET) / ax.k             # PP's own position window
        assert at == pytest.approx(mark + residual, abs=2.0 / ax.k)  # the home offset is on the mark


@pytest.mark.parametrize("q1", [-0.01, 0.01], ids=["switch-off", "switch-on"])
def test_homing_on_the_home_switch_puts_the_home_offset_on_its_edge(q1):
    with Lockstep((NODE,), q_start=[q1, 0, 0, 0, -math.pi / 2, 0]) as rig:
        model = rig.plant.axis(NODE).model
        edge = model.home_switch
        ax = home(rig, 19)
        link = np.array(ax.link)
        # off below the edge: searched upwards; on above it: searched downwards; either way it crossed
        (i,) = np.flatnonzero(np.diff(np.sign(link - edge)) != 0)
        assert (link[-1] - edge) * q1 < 0
        # the switch sees the link, the encoder the motor (through the gear's twist): the home offset is
        # where the motor was when the link crossed the edge
        f = (edge - link[i]) / (link[i + 1] - link[i])
        motor_at_edge = ax.motor[i] + f * (ax.motor[i + 1] - ax.motor[i])
        go_to(rig, ax, HOME_OFFSET)
        residual = (ax.position[-1] - HOME_OFFSET) / model.increments_per_motor_rad    # PP's own window
        # to 1 µrad of the motor (3 increments; it turns 0.02 rad a cycle at the search speed)
        assert ax.motor[-1] == pytest.approx(motor_at_edge + residual, abs=1e-6)
        assert abs(ax.link[-1] - edge) < 2e-4                             # and the link near the edge


# ---- cyclic synchronous torque ------------------------------------------------------------------------------

def test_cst_torque_step_gives_the_acceleration_the_inertia_predicts(rig):
    ax = Axis(rig, 10)
    model = ax.axis.model
    p = ax.axis.fmu.params
    inertia = p.motor_inertia + rig.plant.dyn.mass_matrix(rig.plant.q)[0, 0] / p.gear_ratio ** 2
    per_mille = 400
    torque = per_mille * 1e-3 * rig.read(NODE, 0x6076) * 1e-3
    rig.write(NODE, 0x6071, 0, per_mille)
    ax.cw(0x0F, cycles=120)
    t = np.arange(len(ax.truth)) * rig.plant.cycle
    window = slice(20, 120)                                          # after the gear's first swing
    measured = np.polyfit(t[window], np.array(ax.truth)[window], 1)[0]
    friction = model.drive.friction.coulomb + model.drive.friction.viscous * np.mean(ax.truth[window.start:])
    assert measured == pytest.approx((torque - friction) / inertia, rel=0.02)
    assert rig.read(NODE, 0x6077) == pytest.approx(per_mille, abs=2)               # torque actual on the bus
    assert not ax.status[-1] & 0x0800                                               # within the limits
