"""gateway.commission.design (two-mass velocity-loop model, tuning rules) and gateway.commission.plans (the
step tests' set-points), against closed forms and the rules as stated."""
from __future__ import annotations

import math

import numpy as np
import pytest

from fmu.tuning import gains_for
from gateway.commission import design as ds
from gateway.commission import plans
from gateway.commission.errors import MeasurementError
from gateway.commission.identify import LoopSettings, Scaling

# a main axis like weld6 J2 at home: 2.6e-4 kg·m² motor, 93 kg·m² link load through 153:1, RV gear
J2 = ds.DriveTrain(inertia=4.25e-3, motor_inertia=2.6e-4, gear_ratio=153.0, stiffness=1.0e6, damping=970.0,
                   viscous=4e-4)


def model(train=J2, cycle=1e-3, current_bw=1500.0):
    return ds.LoopModel(train, current_bw=current_bw, vel_filter_tc=2e-4, torque_filter_tc=0.0, cycle=cycle)


def test_stiff_gear_gives_the_rigid_closed_form():
    rigid = ds.DriveTrain(inertia=3.6e-4, motor_inertia=1.6e-4, gear_ratio=100.0, stiffness=1e14, damping=0.0)
    m = ds.LoopModel(rigid, current_bw=1e9, vel_filter_tc=0.0, torque_filter_tc=0.0, cycle=1e-7, delay=0.0)
    r, f_v = 4.0, 20.0
    g = gains_for(rigid.inertia, f_v, current_bw=1e9, integral_ratio=r)
    # PI on an inertia: |T|² = 1/2 at u = (f/f_v)², u² - (1 + 2/r) u - 1/r² = 0 (see test_fmu_tuning)
    b = 1 + 2 / r
    u = 0.5 * (b + math.sqrt(b * b + 4 / r ** 2))
    assert m.bandwidth(g, f_max=200.0) == pytest.approx(f_v * math.sqrt(u), rel=2e-3)
    # the drive's own dead time adds a little peaking, no more
    delayed = ds.LoopModel(rigid, current_bw=1e9, vel_filter_tc=0.0, torque_filter_tc=0.0, cycle=1e-7)
    assert 1.0 < delayed.bandwidth(g, f_max=200.0) / m.bandwidth(g, f_max=200.0) < 1.02


def test_anti_resonance_is_a_zero_of_the_closed_loop():
    f_ar = math.sqrt(J2.stiffness / J2.load_inertia_link) / (2 * math.pi)
    assert J2.antiresonance == pytest.approx(f_ar)
    assert J2.load_inertia_link == pytest.approx((4.25e-3 - 2.6e-4) * 153.0 ** 2)
    m = model()
    g = gains_for(J2.inertia, 8.0, current_bw=1500.0)
    f = np.linspace(0.5 * f_ar, 1.5 * f_ar, 2001)
    mag = np.abs(m.response(g, f))
    assert f[np.argmin(mag)] == pytest.approx(f_ar, rel=0.01)
    assert mag.min() < 0.1
    # far below it the loop follows
    assert abs(m.response(g, [0.01])[0]) == pytest.approx(1.0, abs=1e-3)


def test_design_meets_the_target_on_the_model():
    m = model()
    d = ds.design(m, 6.0)
    assert d.predicted == pytest.approx(6.0, rel=1e-3)
    assert m.bandwidth(d.gains) == pytest.approx(6.0, rel=1e-3)
    assert d.crossover < d.max_crossover == pytest.approx(0.5 * J2.antiresonance)
    w = 2 * math.pi * d.crossover
    assert (d.gains.vel_kp, d.gains.vel_ti, d.gains.pos_kp) == pytest.approx((w * J2.inertia, 4 / w, w / 4))
    # a correction carried over from a measurement scales the goal
    assert ds.design(m, 6.0, correction=1.1).predicted == pytest.approx(6.6, rel=1e-3)


def test_targets_beyond_the_axis_are_refused_with_the_reason():
    m = model()
    with pytest.raises(ds.UnreachableTarget, match="anti-resonance"):
        ds.design(m, 20.0)
    with pytest.raises(ds.UnreachableTarget, match="cannot be verified"):
        ds.design(m, 150.0)
    # a slow current loop limits a light, stiff axis before its gear does
    wrist = ds.DriveTrain(inertia=8e-6, motor_inertia=6e-6, gear_ratio=50.0, stiffness=5e3, damping=0.5)
    slow = model(wrist, current_bw=100.0)
    top, why = ds.limits(slow, ds.Rules())
    assert top == pytest.approx(20.0) and "current loop" in why
    with pytest.raises(ds.UnreachableTarget, match="current loop"):
        ds.design(slow, 50.0)
    with pytest.raises(ds.UnreachableTarget, match="positive"):
        ds.design(m, -1.0)


SETTINGS = LoopSettings(pos_kp=12.9, vel_kp=0.22, vel_ti=0.0774, current_bw=1500.0, vel_ff_gain=1.0,
                        torque_ff_gain=0.0, vel_filter_tc=2e-4, torque_filter_tc=0.0)
SCALING = Scaling(increments_per_motor_turn=2.0 ** 24, gear_ratio=153.0, rated_torque=6.37, rated_current=12.0)


def test_velocity_plan_is_sized_by_the_torque_budget_and_stays_on_one_side():
    cycle = 1e-3
    plan = plans.plan_velocity_step(SETTINGS, SCALING, motor_max_speed=628.0, cycle=cycle, direction=-1,
                                    torque_budget=0.2, max_travel=math.radians(5.0))
    assert SETTINGS.vel_kp * plan.amplitude == pytest.approx(0.2 * 6.37)
    assert plan.dwell == pytest.approx(6 * SETTINGS.vel_ti, abs=cycle)
    cmd, windows = plan.commands(cycle)
    angle = np.cumsum(cmd) * cycle
    assert np.all(angle <= 1e-12) and angle[-1] == pytest.approx(0.0, abs=1e-9)   # out and back, one side
    assert plan.travel(cycle) <= math.radians(5.0) * SCALING.gear_ratio
    assert [w.amplitude for w in windows] == pytest.approx([-plan.amplitude, plan.amplitude,
                                                            plan.amplitude, -plan.amplitude])
    for w in windows:        # each window: the command steps at its start and holds to its end
        assert cmd[w.start] != cmd[w.start - 1]
        assert np.all(cmd[w.start:w.end] == cmd[w.start])
        assert np.all(cmd[w.start - w.before:w.start] == cmd[w.start - 1])
        assert abs(cmd[w.start]) in (pytest.approx(plan.amplitude), pytest.approx(2 * plan.amplitude))


def test_velocity_plan_travel_cap():
    cycle = 1e-3
    plan = plans.plan_velocity_step(SETTINGS, SCALING, motor_max_speed=628.0, cycle=cycle, direction=1,
                                    torque_budget=0.2, max_travel=math.radians(1.0))
    assert plan.travel(cycle) == pytest.approx(math.radians(1.0) * SCALING.gear_ratio, rel=1e-6)
    assert SETTINGS.vel_kp * plan.amplitude < 0.2 * 6.37


def test_position_plan_rules():
    cycle = 1e-3
    no_ff = LoopSettings(**{**SETTINGS.as_dict(), "vel_ff_gain": 0.0})
    plan = plans.plan_position_step(no_ff, SCALING, fe_window=10.0, cycle=cycle, direction=1, torque_budget=0.2,
                                    friction=0.38)
    assert no_ff.vel_kp * no_ff.pos_kp * plan.amplitude == pytest.approx(0.2 * 6.37)
    assert plan.friction_ratio == pytest.approx(0.2 * 6.37 / 0.38)
    offsets, windows = plan.commands(cycle)
    assert offsets.max() == pytest.approx(plan.amplitude) and offsets[-1] == 0.0
    # with feed-forward on, the one-cycle pulse makes the step far smaller
    with_ff = plans.plan_position_step(SETTINGS, SCALING, fe_window=10.0, cycle=cycle, direction=1,
                                       torque_budget=0.2)
    assert with_ff.amplitude == pytest.approx(0.2 * 6.37 / (0.22 * (1 / cycle + 12.9)))
    # half the following-error window at most
    capped = plans.plan_position_step(no_ff, SCALING, fe_window=0.2, cycle=cycle, direction=1, torque_budget=0.2)
    assert capped.amplitude == pytest.approx(0.1)
    with pytest.raises(MeasurementError, match="too small"):
        plans.plan_position_step(no_ff, SCALING, fe_window=1e-5, cycle=cycle, direction=1, torque_budget=0.2)
