"""ServoFmu: one axis stepped through the FMU, its behaviour against expectations computed here from the
physics (first-order lags, P-loop error v/kp, statics of the gear, torque-speed line of the voltage limit,
encoder arithmetic), and instances that do not see each other."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from fmu import FmuError, ServoFmu, ServoParameterError, ServoParams, ServoStepError, build, tuning
from fmu.variables import *  # noqa: F403

TWO_PI = 2.0 * math.pi
NO_FRICTION = dict(coulomb=0.0, static_friction=0.0, viscous=0.0)


@pytest.fixture(scope="module")
def fmu_path() -> Path:
    return build()


def servo(fmu_path, name="axis", **params) -> ServoFmu:
    return ServoFmu(ServoParams(**params), name=name, fmu_path=fmu_path)


def run(ax: ServoFmu, steps: int, h: float, record=None) -> np.ndarray:
    rows = []
    for _ in range(steps):
        ax.step(h)
        rows.append(ax.outputs.copy() if record is None else ax.outputs[record])
    return np.array(rows)


# ---- instances -----------------------------------------------------------------------------------------------

AXES = [
    dict(),
    dict(gear_ratio=121.0, vel_kp=0.25, initial_link_position=0.4),
    dict(gear_ratio=80.0, motor_inertia=2e-5, vel_kp=0.02, vel_ti=0.004, peak_torque=2.2, rated_torque=0.64,
         initial_link_position=-1.1, lugre_sigma1=0.2),
    dict(encoder_increments=2 ** 24, pos_kp=60.0, torque_ff_gain=1.0),
    dict(dt=62.5e-6, initial_link_position=2.0),
    dict(coulomb=0.3, static_friction=0.4, gear_stiffness=5e4, vel_filter_tc=0.0),
]


def drive_cycle(k: int, axis: int, ax: ServoFmu, start: float) -> None:
    """Inputs of cycle k for one axis: a position sweep under a varying gravity load."""
    t = (k + 1) * 1e-3
    ax.inputs[IN_MODE] = MODE_POSITION
    ax.inputs[IN_BRAKE] = 0.0
    ax.inputs[IN_TARGET_POSITION] = start + (1.0 + axis) * math.sin(TWO_PI * (2.0 + axis) * t)
    ax.inputs[IN_LOAD_TORQUE] = 60.0 * math.cos(0.5 * axis + 3.0 * t)
    ax.inputs[IN_LOAD_INERTIA] = 1.5 + 0.2 * axis


def solo(fmu_path, axis: int, cycles: int) -> np.ndarray:
    with ServoFmu(ServoParams(**AXES[axis]), name=f"solo{axis}", fmu_path=fmu_path) as ax:
        start = ax.outputs[OUT_POSITION_ACTUAL]
        rows = []
        for k in range(cycles):
            drive_cycle(k, axis, ax, start)
            ax.step(1e-3)
            rows.append(ax.outputs.copy())
        return np.array(rows)


def test_six_instances_share_one_library_and_each_matches_its_solo_run_bit_for_bit(fmu_path):
    cycles = 150
    axes = [ServoFmu(ServoParams(**p), name=f"j{i + 1}", fmu_path=fmu_path) for i, p in enumerate(AXES)]
    try:
        libraries = {ax.library_path for ax in axes}
        assert len(libraries) == 1  # one binary for all six, mapped into the process once
        assert str(libraries.pop()) in Path("/proc/self/maps").read_text()
        starts = [ax.outputs[OUT_POSITION_ACTUAL] for ax in axes]
        together = [[] for _ in axes]
        for k in range(cycles):  # round robin, as the drive layer steps them on SYNC
            for i, ax in enumerate(axes):
                drive_cycle(k, i, ax, starts[i])
                ax.step(1e-3)
                together[i].append(ax.outputs.copy())
    finally:
        for ax in axes:
            ax.close()
    runs = [np.array(rows) for rows in together]
    for i in range(len(AXES)):
        assert np.array_equal(runs[i], solo(fmu_path, i, cycles)), f"axis {i} differs from its solo run"
    # they did evolve differently, and the same inputs give the same bits twice
    assert len({r[-1, OUT_MOTOR_POSITION] for r in runs}) == len(AXES)
    assert np.array_equal(solo(fmu_path, 2, cycles), solo(fmu_path, 2, cycles))


# ---- current and velocity loops -----------------------------------------------------------------------------------

def test_current_loop_is_exactly_its_first_order_lag(fmu_path):
    p = ServoParams()
    with servo(fmu_path) as ax:
        ax.inputs[IN_MODE] = MODE_TORQUE
        ax.inputs[IN_BRAKE] = 0.0
        ax.inputs[IN_TARGET_TORQUE] = 2.0
        fine = run(ax, 40, p.dt, OUT_TORQUE_ACTUAL)          # one internal step per call
        coarse = run(ax, 3, 1e-3, OUT_TORQUE_ACTUAL)         # then 20 at a time
    a = math.exp(-TWO_PI * p.current_bw * p.dt)
    ticks = np.concatenate([np.arange(1, 41), 40 + 20 * np.arange(1, 4)])
    expected = 2.0 * (1.0 - a ** ticks)
    np.testing.assert_allclose(np.concatenate([fine, coarse]), expected, rtol=1e-12)


def _velocity_gain(ax: ServoFmu, frequency: float, amplitude: float, dt: float) -> tuple[float, complex]:
    period = int(round(1.0 / (frequency * dt)))
    f = 1.0 / (period * dt)
    t, v = [], []
    for k in range(10 * period):
        ax.inputs[IN_TARGET_VELOCITY] = amplitude * math.sin(TWO_PI * f * (k + 1) * dt)
        ax.step(dt)
        if k >= 4 * period:  # after the transient
            t.append(ax.outputs[OUT_TIME])
            v.append(ax.outputs[OUT_MOTOR_VELOCITY])
    t, v = np.array(t), np.array(v)
    phase = TWO_PI * f * (t - dt)  # the reference the loop used in the tick that ended at t
    basis = np.column_stack([np.sin(phase), np.cos(phase), np.ones_like(t)])
    s, c, _ = np.linalg.lstsq(basis, v, rcond=None)[0]
    return f, complex(s, c) / amplitude


def test_velocity_loop_bandwidth_is_what_the_gains_predict(fmu_path):
    """Known inertia (a 2 kg·m² link behind a stiff gear), no friction: the measured -3 dB frequency agrees
    with tuning.velocity_bandwidth within 3 %, the response at 20 Hz with tuning.velocity_response within 1 %."""
    p = ServoParams(gear_stiffness=1e9, encoder_increments=2 ** 24, **NO_FRICTION)
    load = 2.0
    inertia = p.total_inertia(load)
    gains = tuning.Gains(p.vel_kp, p.vel_ti, p.pos_kp, p.current_bw)
    predicted = tuning.velocity_bandwidth(gains, inertia, vel_filter_tc=p.vel_filter_tc)
    assert predicted > tuning.bandwidths_of(gains, inertia).velocity  # the PI's closed loop reaches past crossover

    with ServoFmu(p, name="bw", fmu_path=fmu_path) as ax:
        ax.inputs[IN_MODE] = MODE_VELOCITY
        ax.inputs[IN_BRAKE] = 0.0
        ax.inputs[IN_LOAD_INERTIA] = load
        f_lo, g_lo = _velocity_gain(ax, 0.85 * predicted, 5.0, p.dt)
        f_hi, g_hi = _velocity_gain(ax, 1.15 * predicted, 5.0, p.dt)
        f_20, g_20 = _velocity_gain(ax, 20.0, 5.0, p.dt)
    level = 1.0 / math.sqrt(2.0)
    assert abs(g_lo) > level > abs(g_hi)
    # -3 dB crossing, interpolated in log-log between the two measurements
    x = (math.log(abs(g_lo)) - math.log(level)) / (math.log(abs(g_lo)) - math.log(abs(g_hi)))
    measured = math.exp(math.log(f_lo) + x * (math.log(f_hi) - math.log(f_lo)))
    assert measured == pytest.approx(predicted, rel=0.03)
    expected_20 = tuning.velocity_response(gains, inertia, f_20, vel_filter_tc=p.vel_filter_tc)
    assert abs(g_20) == pytest.approx(abs(expected_20), rel=0.01)


def test_velocity_offset_adds_to_the_velocity_target(fmu_path):
    with servo(fmu_path) as ax:
        ax.inputs[IN_MODE] = MODE_VELOCITY
        ax.inputs[IN_BRAKE] = 0.0
        ax.inputs[IN_TARGET_VELOCITY] = 10.0
        ax.inputs[IN_VELOCITY_OFFSET] = 5.0
        v = run(ax, 300, 1e-3, OUT_MOTOR_VELOCITY)
    assert v[-50:].mean() == pytest.approx(15.0, rel=1e-3)


def test_targets_are_interpolated_linearly_across_the_step(fmu_path):
    p = ServoParams()
    ticks = round(1e-3 / p.dt)
    with servo(fmu_path) as ax:
        ax.inputs[IN_MODE] = MODE_VELOCITY
        ax.inputs[IN_BRAKE] = 0.0
        ax.step(1e-3)
        ax.inputs[IN_TARGET_VELOCITY] = 10.0
        ax.step(1e-3)
        # the last internal step starts one tick before the target is due
        assert ax.outputs[OUT_VELOCITY_DEMAND] == pytest.approx(10.0 * (ticks - 1) / ticks, rel=1e-12)
        ax.step(1e-3)
        assert ax.outputs[OUT_VELOCITY_DEMAND] == pytest.approx(10.0, rel=1e-12)
    with servo(fmu_path, pos_kp=0.0, vel_ff_gain=1.0) as ax:  # the velocity reference is the slope alone
        ax.inputs[IN_MODE] = MODE_POSITION
        ax.inputs[IN_BRAKE] = 0.0
        start = ax.outputs[OUT_POSITION_ACTUAL]  # entering position mode: from the actual position
        ax.inputs[IN_TARGET_POSITION] = start + 0.02
        ax.step(1e-3)
        assert ax.outputs[OUT_VELOCITY_DEMAND] == pytest.approx(0.02 / 1e-3, rel=1e-9)
        assert ax.outputs[OUT_POSITION_DEMAND] == start + 0.02  # reached at the step's end


def test_entering_position_mode_while_moving_does_not_jump(fmu_path):
    with servo(fmu_path) as ax:
        ax.inputs[IN_MODE] = MODE_VELOCITY
        ax.inputs[IN_BRAKE] = 0.0
        ax.inputs[IN_TARGET_VELOCITY] = 20.0
        run(ax, 200, 1e-3)
        ax.inputs[IN_MODE] = MODE_POSITION
        position = ax.outputs[OUT_POSITION_ACTUAL]
        rows = []
        for k in range(100):  # the master continues the motion from the actual position
            ax.inputs[IN_TARGET_POSITION] = position + 20.0 * 1e-3 * (k + 1)
            ax.step(1e-3)
            rows.append(ax.outputs[[OUT_MOTOR_VELOCITY, OUT_TORQUE_ACTUAL, OUT_FOLLOWING_ERROR]])
    velocity, torque, error = np.array(rows).T
    assert np.abs(velocity - 20.0).max() < 0.2
    assert np.abs(torque).max() < 0.5  # friction plus a little: no kick
    assert np.abs(error).max() < 0.01


def test_torque_offset_filter_and_feed_forward(fmu_path):
    p = ServoParams(current_bw=1e6, torque_filter_tc=1e-3)  # a current loop far faster than the filter
    with ServoFmu(p, name="filter", fmu_path=fmu_path) as ax:
        ax.inputs[IN_MODE] = MODE_TORQUE
        ax.inputs[IN_BRAKE] = 0.0
        ax.inputs[IN_TARGET_TORQUE] = 1.0
        ax.inputs[IN_TORQUE_OFFSET] = 0.5
        torque = run(ax, 40, p.dt, OUT_TORQUE_ACTUAL)
    b = math.exp(-p.dt / p.torque_filter_tc)
    np.testing.assert_allclose(torque, 1.5 * (1.0 - b ** np.arange(1, 41)), rtol=1e-9)

    def accelerating_error(ff: float) -> float:
        # no velocity filter: its lag would add a steady -a (tau + dt/2) / pos_kp to both runs
        with servo(fmu_path, torque_ff_gain=ff, vel_filter_tc=0.0) as ax:
            ax.inputs[IN_MODE] = MODE_POSITION
            ax.inputs[IN_BRAKE] = 0.0
            start = ax.outputs[OUT_POSITION_ACTUAL]
            errors = []
            for k in range(100):  # constant acceleration, 2000 rad/s^2
                ax.inputs[IN_TARGET_POSITION] = start + 0.5 * 2000.0 * ((k + 1) * 1e-3) ** 2
                ax.step(1e-3)
                errors.append(ax.outputs[OUT_FOLLOWING_ERROR])
            return float(np.abs(errors).max())

    # without it the integral has to build J a first; with it the peak error is a fraction of that
    assert accelerating_error(1.0) < 0.4 * accelerating_error(0.0)


def test_anti_windup_keeps_a_saturated_velocity_step_from_overshooting(fmu_path):
    with servo(fmu_path) as ax:
        ax.inputs[IN_MODE] = MODE_VELOCITY
        ax.inputs[IN_BRAKE] = 0.0
        ax.step(1e-3)
        ax.inputs[IN_TARGET_VELOCITY] = 300.0
        out = run(ax, 100, 1e-3)
    assert out[:10, OUT_TORQUE_SATURATED].all()  # 10 ms at the peak torque
    # a wound-up integral would carry tens of N·m past the target; clamped, the overshoot is the P part's
    assert out[:, OUT_MOTOR_VELOCITY].max() < 1.06 * 300.0
    assert out[-1, OUT_MOTOR_VELOCITY] == pytest.approx(300.0, rel=1e-3)


# ---- position loop and the following-error monitor -------------------------------------------------------------

def _ramp_following_error(fmu_path, **params) -> np.ndarray:
    with servo(fmu_path, **params) as ax:
        ax.inputs[IN_MODE] = MODE_POSITION
        ax.inputs[IN_BRAKE] = 0.0
        start = ax.outputs[OUT_POSITION_ACTUAL]
        errors = []
        for k in range(600):
            ax.inputs[IN_TARGET_POSITION] = start + 20.0 * 1e-3 * (k + 1)  # 20 rad/s at the motor
            ax.step(1e-3)
            errors.append(ax.outputs[OUT_FOLLOWING_ERROR])
    return np.array(errors[300:])


def test_following_error_at_constant_velocity_is_v_over_kp_without_feed_forward(fmu_path):
    p = ServoParams()
    plain = _ramp_following_error(fmu_path, vel_ff_gain=0.0)
    assert plain.mean() == pytest.approx(20.0 / p.pos_kp, rel=1e-3)
    fed = _ramp_following_error(fmu_path, vel_ff_gain=1.0)
    assert abs(fed.mean()) < 1e-3 * 20.0 / p.pos_kp
    assert np.abs(fed).max() < 2e-5  # a few encoder increments


def test_pos_kp_changed_live_changes_the_following_error(fmu_path):
    with servo(fmu_path, vel_ff_gain=0.0) as ax:
        ax.inputs[IN_MODE] = MODE_POSITION
        ax.inputs[IN_BRAKE] = 0.0
        start = ax.outputs[OUT_POSITION_ACTUAL]
        errors = []
        for k in range(800):
            if k == 400:
                ax.set_parameter("pos_kp", 50.0)
            ax.inputs[IN_TARGET_POSITION] = start + 10.0 * 1e-3 * (k + 1)
            ax.step(1e-3)
            errors.append(ax.outputs[OUT_FOLLOWING_ERROR])
        assert ax.params.pos_kp == 50.0 and ax.get("pos_kp") == 50.0
    errors = np.array(errors)
    assert errors[300:400].mean() == pytest.approx(10.0 / 125.0, rel=1e-3)
    assert errors[700:].mean() == pytest.approx(10.0 / 50.0, rel=1e-3)


def test_following_error_fault_latches_after_the_timeout_in_ticks_and_clears_on_reset_edge(fmu_path):
    p = ServoParams(fe_window=0.05, fe_timeout=2e-3)
    timeout_ticks = round(p.fe_timeout / p.dt)
    with ServoFmu(p, name="fe", fmu_path=fmu_path) as ax:
        ax.inputs[IN_MODE] = MODE_POSITION
        ax.inputs[IN_BRAKE] = 0.0
        ax.inputs[IN_TORQUE_LIMIT_POSITIVE] = 0.3  # a slow axis: the error stays large for a while
        start = ax.outputs[OUT_POSITION_ACTUAL]
        ax.inputs[IN_TARGET_POSITION] = start
        run(ax, 10, 1e-3)
        ax.inputs[IN_TARGET_POSITION] = start + 1.0
        trace = run(ax, 200, p.dt)  # one internal step per call
        error, fault = np.abs(trace[:, OUT_FOLLOWING_ERROR]), trace[:, OUT_FOLLOWING_ERROR_FAULT]
        first_out = int(np.argmax(error > p.fe_window))
        assert np.all(error[first_out:first_out + timeout_ticks + 1] > p.fe_window)
        # "longer than fe_timeout": clear for timeout_ticks ticks beyond the window, set on the next
        assert np.all(fault[:first_out + timeout_ticks] == 0)
        assert fault[first_out + timeout_ticks] == 1

        # the fault stays latched after the error has gone, until fault_reset rises
        ax.inputs[IN_TARGET_POSITION] = ax.outputs[OUT_POSITION_ACTUAL]
        ax.inputs[IN_TORQUE_LIMIT_POSITIVE] = 1e6
        run(ax, 200, 1e-3)
        assert abs(ax.outputs[OUT_FOLLOWING_ERROR]) < p.fe_window and ax.outputs[OUT_FOLLOWING_ERROR_FAULT] == 1
        ax.inputs[IN_FAULT_RESET] = 1.0
        ax.step(1e-3)
        assert ax.outputs[OUT_FOLLOWING_ERROR_FAULT] == 0
        run(ax, 5, 1e-3)  # holding the reset high is no new edge; nothing to clear either
        assert ax.outputs[OUT_FOLLOWING_ERROR_FAULT] == 0


def test_monitor_is_off_outside_position_mode_and_with_a_zero_window(fmu_path):
    with servo(fmu_path, fe_window=0.0, fe_timeout=0.0) as ax:
        ax.inputs[IN_MODE] = MODE_POSITION
        ax.inputs[IN_BRAKE] = 0.0
        ax.inputs[IN_TARGET_POSITION] = ax.outputs[OUT_POSITION_ACTUAL] + 50.0
        faults = run(ax, 50, 1e-3, OUT_FOLLOWING_ERROR_FAULT)
    assert not faults.any()
    with servo(fmu_path, fe_window=1e-6, fe_timeout=0.0) as ax:
        ax.inputs[IN_MODE] = MODE_VELOCITY
        ax.inputs[IN_BRAKE] = 0.0
        ax.inputs[IN_TARGET_VELOCITY] = 30.0
        out = run(ax, 50, 1e-3)
    assert not out[:, OUT_FOLLOWING_ERROR_FAULT].any() and not out[:, OUT_FOLLOWING_ERROR].any()


# ---- gravity, limits, brake ----------------------------------------------------------------------------------------

def _hold_against_load(fmu_path, load: float, **params) -> tuple[ServoParams, np.ndarray, float]:
    p = ServoParams(**params)
    with ServoFmu(p, name="hold", fmu_path=fmu_path) as ax:
        ax.inputs[IN_LOAD_TORQUE] = load
        ax.step(1e-3)  # disabled, brake on: the start is in equilibrium with the load
        target = ax.outputs[OUT_POSITION_ACTUAL]
        ax.inputs[IN_MODE] = MODE_POSITION
        ax.inputs[IN_TARGET_POSITION] = target
        run(ax, 50, 1e-3)
        ax.inputs[IN_BRAKE] = 0.0
        run(ax, 1500, 1e-3)
        return p, run(ax, 200, 1e-3), target


def test_gravity_in_position_mode_gives_load_over_n_and_a_deflection_of_load_over_k(fmu_path):
    load = 150.0
    p, out, target = _hold_against_load(fmu_path, load, **NO_FRICTION)
    torque = out[:, OUT_TORQUE_ACTUAL].mean()
    assert torque == pytest.approx(load / p.gear_ratio, rel=1e-4)
    twist = out[:, OUT_MOTOR_POSITION] / p.gear_ratio - out[:, OUT_LINK_POSITION]
    assert twist.mean() == pytest.approx(load / p.gear_stiffness, rel=1e-4)
    assert out[:, OUT_SHAFT_TORQUE].mean() == pytest.approx(load, rel=1e-4)
    increment = TWO_PI / p.encoder_increments
    assert np.abs(out[:, OUT_POSITION_ACTUAL] - target).max() <= 2 * increment  # the motor holds its target

    # with friction the motor carries the rest: |torque - load/N| is at most the breakaway friction
    p, out, _ = _hold_against_load(fmu_path, load)
    residual = out[:, OUT_TORQUE_ACTUAL].mean() - load / p.gear_ratio
    assert abs(residual) <= p.static_friction
    # friction F enters as J_m a = torque - shaft/N - F: here it carries the missing part
    assert out[:, OUT_FRICTION_TORQUE].mean() == pytest.approx(residual, abs=1e-3)


def test_torque_limit_is_respected_and_the_axis_sags(fmu_path):
    p = ServoParams()
    with ServoFmu(p, name="limit", fmu_path=fmu_path) as ax:
        ax.inputs[IN_LOAD_TORQUE] = 150.0  # needs 1.5 N·m at the motor
        ax.step(1e-3)
        target = ax.outputs[OUT_POSITION_ACTUAL]
        ax.inputs[IN_MODE] = MODE_POSITION
        ax.inputs[IN_TARGET_POSITION] = target
        ax.inputs[IN_BRAKE] = 0.0
        ax.inputs[IN_TORQUE_LIMIT_POSITIVE] = 1.0
        out = run(ax, 200, 1e-3)
        assert out[:, OUT_TORQUE_ACTUAL].max() <= 1.0 + 1e-12
        assert out[-1, OUT_TORQUE_SATURATED] == 1
        assert out[-1, OUT_LINK_VELOCITY] < -0.01 and out[-1, OUT_FOLLOWING_ERROR] > 0.5

        ax.inputs[IN_LOAD_TORQUE] = 0.0  # now a big move down: the negative limit binds
        ax.inputs[IN_TORQUE_LIMIT_NEGATIVE] = 0.7
        ax.inputs[IN_TARGET_POSITION] = ax.outputs[OUT_POSITION_ACTUAL] - 30.0
        out = run(ax, 100, 1e-3)
        assert out[:, OUT_TORQUE_ACTUAL].min() >= -0.7 - 1e-12
        assert out[:, OUT_TORQUE_SATURATED].any()
        ax.inputs[IN_TORQUE_LIMIT_NEGATIVE] = 1e6  # the peak torque is the last word
        ax.inputs[IN_TARGET_POSITION] = ax.outputs[OUT_POSITION_ACTUAL] - 300.0
        out = run(ax, 50, 1e-3)
        assert out[:, OUT_TORQUE_ACTUAL].min() >= -p.peak_torque - 1e-12
        assert out[:, OUT_TORQUE_ACTUAL].min() < -0.99 * p.peak_torque


def test_brake_holds_the_disabled_axis_and_slips_beyond_its_torque(fmu_path):
    p = ServoParams()
    for load in (150.0, -250.0):  # 1.5 and 2.5 N·m at the motor, below the 4 N·m brake
        with ServoFmu(p, name="brake", fmu_path=fmu_path) as ax:
            ax.inputs[IN_LOAD_TORQUE] = load
            ax.step(1e-3)
            motor = ax.outputs[OUT_MOTOR_POSITION]
            out = run(ax, 300, 1e-3)
            assert np.all(out[:, OUT_MOTOR_POSITION] == motor) and np.all(out[:, OUT_MOTOR_VELOCITY] == 0)
            # the load pulls the motor towards -load: the brake's torque is counted against that motion
            assert out[-1, OUT_BRAKE_TORQUE_ACTUAL] == pytest.approx(-load / p.gear_ratio, rel=1e-6)
            assert out[-1, OUT_LINK_POSITION] == pytest.approx(motor / p.gear_ratio - load / p.gear_stiffness,
                                                               rel=1e-9)
            ax.inputs[IN_LOAD_TORQUE] = load * 1.2  # the link rings on the gear, the motor stays
            out = run(ax, 100, 1e-3)
            assert np.all(out[:, OUT_MOTOR_POSITION] == motor)
            assert np.ptp(out[:, OUT_LINK_POSITION]) > 0.1 * load / p.gear_stiffness
    with ServoFmu(p, name="slip", fmu_path=fmu_path) as ax:
        ax.inputs[IN_LOAD_TORQUE] = 500.0  # 5 N·m at the motor: more than the brake
        out = run(ax, 200, 1e-3)
        assert out[-1, OUT_MOTOR_VELOCITY] < -1.0
        assert out[-1, OUT_BRAKE_TORQUE_ACTUAL] == -p.brake_torque  # slipping, against the falling motor
    with ServoFmu(p, name="released", fmu_path=fmu_path) as ax:
        ax.inputs[IN_LOAD_TORQUE] = 150.0
        ax.inputs[IN_BRAKE] = 0.0  # disabled and released: the axis falls
        out = run(ax, 100, 1e-3)
        assert out[-1, OUT_LINK_VELOCITY] < out[50, OUT_LINK_VELOCITY] < -0.01


def test_voltage_limit_caps_the_speed_where_the_torque_speed_line_meets_friction(fmu_path):
    p = ServoParams()
    with ServoFmu(p, name="volts", fmu_path=fmu_path) as ax:
        ax.inputs[IN_MODE] = MODE_TORQUE
        ax.inputs[IN_BRAKE] = 0.0
        ax.inputs[IN_LOAD_INERTIA] = 0.5
        ax.inputs[IN_TARGET_TORQUE] = p.peak_torque
        out = run(ax, 6000, p.dt)
    # v_q = R i_q + flux w with i_q = sqrt(2) T / k_T (peak) and flux = sqrt(2/3) k_E, |v_q| <= V_dc / sqrt(3)
    flux = math.sqrt(2.0 / 3.0) * p.back_emf_constant
    v_max = p.dc_bus_voltage / math.sqrt(3.0)
    torque_at = lambda w: p.torque_constant * (v_max - flux * w) / (math.sqrt(2.0) * p.phase_resistance)
    w_end = (torque_at(0.0) - p.coulomb) / (p.torque_constant * flux / (math.sqrt(2.0) * p.phase_resistance)
                                             + p.viscous)
    assert w_end < p.dc_bus_voltage / (math.sqrt(2.0) * p.back_emf_constant)  # below the no-load speed
    assert out[-1, OUT_MOTOR_VELOCITY] == pytest.approx(w_end, rel=1e-5)
    assert out[-1, OUT_VOLTAGE_LIMITED] == 1
    # every tick, the torque stays under the line at the speed the tick started with
    speeds = out[:-1, OUT_MOTOR_VELOCITY]
    assert np.all(out[1:, OUT_TORQUE_ACTUAL] <= np.minimum(p.peak_torque, [torque_at(w) for w in speeds]) + 1e-9)


# ---- friction at the FMU level -------------------------------------------------------------------------------

def test_breakaway_at_the_static_friction_then_slip_at_coulomb(fmu_path):
    p = ServoParams()
    with ServoFmu(p, name="stick", fmu_path=fmu_path) as ax:
        ax.inputs[IN_MODE] = MODE_TORQUE
        ax.inputs[IN_BRAKE] = 0.0
        ax.inputs[IN_LOAD_INERTIA] = 0.5
        start = ax.outputs[OUT_MOTOR_POSITION]
        rows = []
        for k in range(460):  # a slow torque ramp, 0.5 N·m/s
            torque = 0.5e-3 * (k + 1)
            ax.inputs[IN_TARGET_TORQUE] = torque
            ax.step(1e-3)
            rows.append((torque, ax.outputs[OUT_MOTOR_POSITION] - start, ax.outputs[OUT_MOTOR_VELOCITY],
                         ax.outputs[OUT_FRICTION_TORQUE]))
    torque, moved, speed, friction = np.array(rows).T
    stuck = torque <= 0.8 * p.static_friction
    # sticking: only the bristles' pre-sliding (a few times torque / sigma0), friction balancing the torque
    assert np.all(np.abs(moved[stuck]) < 3.0 * torque[stuck] / p.lugre_sigma0 + 1e-6)
    np.testing.assert_allclose(friction[stuck][50:], torque[stuck][50:], rtol=0.02)
    # breakaway close to F_s, then the friction falls towards Coulomb (the Stribeck drop) while it slides
    away = int(np.argmax(speed > 1.0))
    assert 0.95 * p.static_friction < torque[away] < 1.15 * p.static_friction
    assert friction[-1] == pytest.approx(p.coulomb + p.viscous * speed[-1], rel=0.02)


# ---- encoder and index ----------------------------------------------------------------------------------------

def test_encoder_quantises_the_position_and_the_velocity_comes_from_it(fmu_path):
    p = ServoParams(encoder_increments=4096, vel_filter_tc=0.0)
    increment = TWO_PI / p.encoder_increments
    with ServoFmu(p, name="enc", fmu_path=fmu_path) as ax:
        ax.inputs[IN_MODE] = MODE_VELOCITY
        ax.inputs[IN_BRAKE] = 0.0
        ax.inputs[IN_TARGET_VELOCITY] = 0.5  # 0.5 mrad per ms against 1.5 mrad increments
        slow = run(ax, 400, 1e-3)
        fine = run(ax, 200, p.dt)
    position, true = slow[:, OUT_POSITION_ACTUAL], slow[:, OUT_MOTOR_POSITION]
    counts = position / increment
    np.testing.assert_allclose(counts, np.round(counts), rtol=0, atol=1e-6)
    assert np.all(true - position >= -1e-12) and np.all(true - position < increment * (1 + 1e-9))
    assert len(np.unique(position[200:])) < 0.6 * len(position[200:])  # a staircase: values repeat
    steps = np.diff(fine[:, OUT_POSITION_ACTUAL]) / p.dt
    np.testing.assert_allclose(fine[1:, OUT_VELOCITY_ACTUAL], steps, rtol=1e-9, atol=1e-9)
    assert set(np.round(np.unique(steps) * p.dt / increment)) <= {0.0, 1.0}


def test_index_pulse_counts_every_mark_and_latches_it_exactly(fmu_path):
    p = ServoParams(index_angle=1.0)
    increment = TWO_PI / p.encoder_increments
    with ServoFmu(p, name="index", fmu_path=fmu_path) as ax:
        ax.inputs[IN_MODE] = MODE_VELOCITY
        ax.inputs[IN_BRAKE] = 0.0
        angles, times, latches = [ax.outputs[OUT_MOTOR_POSITION]], [ax.outputs[OUT_TIME]], []
        for target, steps in ((40.0, 10000), (-40.0, 6000)):
            ax.inputs[IN_TARGET_VELOCITY] = target
            for _ in range(steps):
                ax.step(p.dt)
                angles.append(ax.outputs[OUT_MOTOR_POSITION])
                times.append(ax.outputs[OUT_TIME])
                latches.append(tuple(ax.outputs[[OUT_INDEX_COUNT, OUT_INDEX_LATCH_POSITION, OUT_INDEX_LATCH_TIME]]))
    angles, times = np.array(angles), np.array(times)
    marks = np.floor((angles - p.index_angle) / TWO_PI)
    crossings = np.abs(np.diff(marks))
    assert crossings.max() == 1
    count, latch, when = latches[-1]
    assert count == crossings.sum() >= 5
    last = int(np.flatnonzero(crossings)[-1])  # the tick in which the last mark was passed
    k = max(marks[last], marks[last + 1])
    mark = p.index_angle + TWO_PI * k
    expected = (math.floor(p.index_angle / increment) + k * p.encoder_increments) * increment
    assert latch == pytest.approx(expected, rel=0, abs=1e-9) and abs(latch - mark) < increment
    fraction = (mark - angles[last]) / (angles[last + 1] - angles[last])
    assert 0.0 <= fraction <= 1.0
    assert when == pytest.approx(times[last] + fraction * p.dt, rel=0, abs=1e-12)
    # the count moves only at crossings
    counts = np.array([c for c, _, _ in latches])
    np.testing.assert_array_equal(np.diff(counts), crossings[1:])


# ---- start, reset, errors --------------------------------------------------------------------------------------

def test_initial_link_position_sets_the_posture_and_the_first_load_twists_the_gear(fmu_path):
    p = ServoParams(initial_link_position=0.7)
    with ServoFmu(p, name="start", fmu_path=fmu_path) as ax:
        assert ax.outputs[OUT_LINK_POSITION] == 0.7
        assert ax.outputs[OUT_MOTOR_POSITION] == pytest.approx(p.gear_ratio * 0.7, rel=1e-15)
        ax.inputs[IN_LOAD_TORQUE] = 100.0
        ax.step(1e-3)
        assert ax.outputs[OUT_LINK_POSITION] == pytest.approx(0.7, abs=1e-12)  # at rest, in equilibrium
        assert ax.outputs[OUT_MOTOR_POSITION] == pytest.approx(p.gear_ratio * (0.7 + 100.0 / p.gear_stiffness),
                                                               rel=1e-12)
        assert ax.outputs[OUT_LINK_VELOCITY] == pytest.approx(0.0, abs=1e-9)


def test_reset_returns_to_the_initial_state_and_keeps_the_parameters(fmu_path):
    with servo(fmu_path, initial_link_position=0.2) as ax:
        initial_out, initial_in = ax.outputs.copy(), ax.inputs.copy()
        ax.set_parameter("vel_kp", 0.3)
        ax.inputs[IN_MODE] = MODE_VELOCITY
        ax.inputs[IN_BRAKE] = 0.0
        ax.inputs[IN_TARGET_VELOCITY] = 20.0
        run(ax, 100, 1e-3)
        ax.reset()
        assert np.array_equal(ax.outputs, initial_out) and np.array_equal(ax.inputs, initial_in)
        assert ax.get("vel_kp") == 0.3 and ax.time == 0.0
        ax.inputs[IN_MODE] = MODE_VELOCITY
        ax.inputs[IN_BRAKE] = 0.0
        ax.inputs[IN_TARGET_VELOCITY] = 20.0
        after_reset = run(ax, 100, 1e-3)
    with servo(fmu_path, initial_link_position=0.2, vel_kp=0.3) as fresh:
        fresh.inputs[IN_MODE] = MODE_VELOCITY
        fresh.inputs[IN_BRAKE] = 0.0
        fresh.inputs[IN_TARGET_VELOCITY] = 20.0
        assert np.array_equal(after_reset, run(fresh, 100, 1e-3))


def test_bad_steps_and_inputs_raise_one_line_errors_and_leave_the_axis_usable(fmu_path):
    with servo(fmu_path, name="j3") as ax:
        with pytest.raises(ServoStepError, match=r"servo 'j3'.*whole number of internal steps"):
            ax.step(1.01e-3)
        ax.inputs[IN_MODE] = 5
        with pytest.raises(ServoStepError, match="input mode = 5"):
            ax.step(1e-3)
        ax.inputs[IN_MODE] = MODE_POSITION
        ax.inputs[IN_LOAD_INERTIA] = 0.0
        with pytest.raises(ServoStepError, match="load_inertia"):
            ax.step(1e-3)
        ax.inputs[IN_LOAD_INERTIA] = 2.0
        ax.inputs[IN_TARGET_POSITION] = ax.outputs[OUT_POSITION_ACTUAL]
        ax.step(1e-3)
        assert ax.time == pytest.approx(1e-3)
        ax.step(2e-3)
        assert ax.time == pytest.approx(3e-3)
    with pytest.raises(FmuError, match="after close"):
        ax.step(1e-3)


def test_bad_parameters_raise_one_line_errors(fmu_path):
    with pytest.raises(ServoParameterError, match=r"parameter dt = 0.0001: must lie in"):
        servo(fmu_path, dt=1e-4)
    with pytest.raises(ServoParameterError, match="static_friction"):
        servo(fmu_path, coulomb=0.3, static_friction=0.2)
    with pytest.raises(ServoParameterError, match="encoder_increments"):
        servo(fmu_path, encoder_increments=1000.5)
    with pytest.raises(ServoParameterError, match="unknown servo parameter"):
        ServoParams().replace(gain=1.0)
    with servo(fmu_path) as ax:
        with pytest.raises(ServoParameterError, match="fixed"):
            ax.set_parameter("gear_ratio", 50.0)
        with pytest.raises(ServoParameterError, match="not a servo parameter"):
            ax.set_parameter("mode", 1.0)
        with pytest.raises(ServoParameterError, match="vel_ti = -1"):
            ax.set_parameter("vel_ti", -1.0)
        assert ax.get("vel_ti") == ServoParams().vel_ti  # refused values are not kept
        with pytest.raises(ServoParameterError, match="not a number"):
            ax.set_parameter("vel_ti", "fast")
