"""Cyclic synchronous position on the plant: a Ruckig-planned joint move streamed by RPDO each SYNC.

The following error (0x60F4 on the bus, and the plant's truth) is compared with what the drive's gains
predict, from fmu/tuning.py's design model of the velocity loop and the gains read back from 0x2000-0x2002:
without velocity feed-forward the position loop alone makes the speed, so in steady motion the error is
v / pos_kp; with it the error is what the velocity loop's lag leaves, e = (1 - T) / (s + pos_kp T) · v_d
with T the closed velocity loop, evaluated on the streamed demand. Then the following-error fault (EMCY
0x8611 within 0x6066 of the window 0x6065 being exceeded) and the software position limits 0x607D.
"""
import struct

import numpy as np
import pytest
from ruckig import InputParameter, OutputParameter, Result, Ruckig

from fmu.tuning import Gains, velocity_response
from gateway.protocol.cia402 import State
from plant_helpers import Lockstep, state_of, tpdo1


class Csp:
    """One node in CSP, enabled and holding where it stood; streams targets and records the answers."""

    def __init__(self, rig: Lockstep, node: int, *, vel_ff: float | None = None):
        self.rig, self.node = rig, node
        self.axis = rig.plant.axis(node)
        self.model = self.axis.model
        self.k_link = self.model.increments_per_link_rad
        self.k_motor = self.model.increments_per_motor_rad
        if vel_ff is not None:
            rig.write(node, 0x2004, 0, vel_ff)
        rig.start_operational()
        rig.enable(node, 8)
        self.hold = rig.read(node, 0x6064)
        rig.rpdo1(node, 0x0F, self.hold)
        rig.sync(200)
        self.targets: list[int] = []      # increments, sent before SYNC i
        self.status: list[int] = []       # statusword of the TPDO1 after SYNC i
        self.position: list[int] = []     # 0x6064 of that TPDO1
        self.error: list[int] = []        # 0x60F4 after SYNC i
        self.truth_motor: list[float] = []
        self.truth_link: list[float] = []
        self.shaft: list[float] = []

    def gains(self) -> Gains:
        r, n = self.rig, self.node
        return Gains(vel_kp=r.read(n, 0x2001), vel_ti=r.read(n, 0x2002), pos_kp=r.read(n, 0x2000),
                     current_bw=r.read(n, 0x2003))

    def inertia(self) -> float:
        """kg·m², motor side: the motor and the link inertia the robot's dynamics give this joint."""
        p = self.axis.fmu.params
        j = self.node - 1
        return p.motor_inertia + self.rig.plant.dyn.mass_matrix(self.rig.plant.q)[j, j] / p.gear_ratio ** 2

    def step(self, target: int, cw: int = 0x0F) -> None:
        r, n = self.rig, self.node
        self.targets.append(target)
        r.send(0x200 + n, struct.pack("<Hi", cw, target))
        (tp,) = [f for f in r.sync() if f.cob_id == 0x180 + n]
        sw, pos = tpdo1(tp)
        self.status.append(sw)
        self.position.append(pos)
        self.error.append(r.read(n, 0x60F4))
        self.truth_motor.append(self.axis.motor_position)
        self.truth_link.append(self.axis.link_position)
        self.shaft.append(self.axis.shaft_torque)

    def move(self, distance: float, v_max: float, *, settle: int = 300, stop_on_fault: bool = False,
             start: int | None = None) -> np.ndarray:
        """A jerk-limited move of the joint by ``distance`` rad (link) from ``start`` (increments; default
        where it was enabled) planned by Ruckig on the test side at the robot's acceleration and jerk
        limits; returns the demanded link velocity per cycle."""
        robot, j = self.rig.plant.robot, self.node - 1
        otg, inp, out = Ruckig(1, self.rig.plant.cycle), InputParameter(1), OutputParameter(1)
        q0 = (self.hold if start is None else start) / self.k_link
        inp.current_position, inp.current_velocity, inp.current_acceleration = [q0], [0.0], [0.0]
        inp.target_position = [q0 + distance]
        inp.max_velocity, inp.max_acceleration, inp.max_jerk = [v_max], [robot.a_max[j]], [robot.j_max[j]]
        velocity = []
        result = Result.Working
        while result == Result.Working:
            result = otg.update(inp, out)
            out.pass_to_input(inp)
            velocity.append(inp.current_velocity[0])
            self.step(round(inp.current_position[0] * self.k_link))
            if stop_on_fault and self.axis.psm.state is not State.OPERATION_ENABLED:
                return np.array(velocity)
        for _ in range(settle):
            velocity.append(0.0)
            self.step(self.targets[-1])
        return np.array(velocity)

    def demand(self) -> np.ndarray:
        """Motor rad: the position demand the drive followed at each TPDO (the target before the last)."""
        t = np.array(self.targets, dtype=float) / self.k_motor
        return np.concatenate([[self.hold / self.k_motor], t[:-1]])


def predicted_error(csp: Csp, vel_ff: float) -> np.ndarray:
    """Motor rad: e = (1 - ff T) / (s + pos_kp T) applied to the demand's velocity (FFT, zero-padded)."""
    g = csp.gains()
    inertia = csp.inertia()
    tc = csp.rig.read(csp.node, 0x2006)
    d = csp.demand()
    h = csp.rig.plant.cycle
    v = np.diff(np.concatenate([[d[0]], d])) / h
    n = 8 * len(v)
    f = np.fft.rfftfreq(n, h)
    s = 2j * np.pi * f
    t = np.array([velocity_response(g, inertia, x, vel_filter_tc=tc) if x > 0 else 1.0 for x in f])
    with np.errstate(divide="ignore", invalid="ignore"):
        response = (1.0 - vel_ff * t) / (s + g.pos_kp * t)
    response[0] = (1.0 - vel_ff) / g.pos_kp
    return np.fft.irfft(response * np.fft.rfft(v, n), n)[:len(v)]


def test_without_feed_forward_the_error_is_speed_over_position_gain():
    with Lockstep((1,)) as rig:
        csp = Csp(rig, 1, vel_ff=0.0)
        v_link = 0.2
        velocity = csp.move(0.3, v_link, settle=600)
        error = np.array(csp.error) / csp.k_motor
        cruise = np.flatnonzero(np.isclose(velocity, v_link, rtol=0, atol=1e-12))
        steady = cruise[len(cruise) // 2:]              # the position loop settled (5 of its time constants)
        assert len(steady) > 200
        expected = v_link * csp.model.drive.gear_ratio / csp.gains().pos_kp
        assert error[steady] == pytest.approx(np.full(len(steady), expected), rel=0.005)
        assert abs(error[-1]) < 0.01 * expected                            # at rest on the target
        # the plant's truth: the same error on the real motor shaft (to the encoder's resolution)
        truth = csp.demand() - np.array(csp.truth_motor)
        assert np.max(np.abs(truth - error)) < 2.0 / csp.k_motor
        assert not any(sw & 0x2000 for sw in csp.status)                  # no following-error bit


def test_with_feed_forward_the_error_is_what_the_velocity_loop_lag_leaves():
    with Lockstep((1,)) as rig:
        csp = Csp(rig, 1)                               # factory: velocity feed-forward 1.0
        assert rig.read(1, 0x2004) == 1.0
        v_link = 1.5
        csp.move(1.0, v_link)
        error = np.array(csp.error) / csp.k_motor
        expected = predicted_error(csp, 1.0)
        peak = np.max(np.abs(expected))
        assert np.max(np.abs(error)) == pytest.approx(peak, rel=0.25)
        assert np.sqrt(np.mean((error - expected) ** 2)) < 0.1 * peak
        # far below what the position loop alone would need at that speed
        assert np.max(np.abs(error)) < 0.05 * v_link * csp.model.drive.gear_ratio / csp.gains().pos_kp
        truth = csp.demand() - np.array(csp.truth_motor)
        assert np.max(np.abs(truth - error)) < 2.0 / csp.k_motor
        # the link lags the motor by the gear's twist only: shaft torque over stiffness
        n = csp.model.drive.gear_ratio
        link_error = csp.demand() / n - np.array(csp.truth_link)
        twist = np.array(csp.shaft) / csp.model.drive.gear_stiffness
        assert np.max(np.abs(link_error - error / n - twist)) < 0.05 * np.max(np.abs(twist)) + 1e-6


def test_following_error_fault_within_the_timeout_then_reset_and_enable_again():
    with Lockstep((2,)) as rig:
        csp = Csp(rig, 2, vel_ff=0.0)                   # written by SDO: no velocity feed-forward
        window = rig.read(2, 0x6065)
        timeout = rig.read(2, 0x6066) * 1e-3
        rig.take()
        csp.move(0.6, 0.5, settle=0, stop_on_fault=True)
        for _ in range(int(timeout / rig.plant.cycle) + 5):       # keep streaming the last target
            if csp.axis.psm.state is not State.OPERATION_ENABLED:
                break
            csp.step(csp.targets[-1])
        emcy = rig.take(0x082)
        assert [e.data[:3] for e in emcy] == [bytes((0x11, 0x86, 0x21))]   # 0x8611, error register 0x21
        # from the bus: the first TPDO whose position is further than the window from the demand
        error = np.array([d - p for d, p in zip(np.round(csp.demand() * csp.k_motor), csp.position)])
        first = int(np.argmax(np.abs(error) > window))
        assert abs(error[first]) > window > abs(error[first - 1])
        exceeded_at = (rig.sync_count - len(csp.targets) + first + 1) * rig.plant.cycle
        assert timeout - rig.plant.cycle <= emcy[0].t - exceeded_at <= timeout + rig.plant.cycle
        for _ in range(2000):
            csp.step(csp.targets[-1])
            if state_of(csp.status[-1]) is State.FAULT:
                break
        assert state_of(csp.status[-1]) is State.FAULT
        assert rig.read(2, 0x603F) == 0x8611
        assert rig.read(2, 0x1003, 0) >= 1 and rig.read(2, 0x1003, 1) & 0xFFFF == 0x8611
        csp.step(csp.targets[-1], cw=0x00)
        csp.step(csp.targets[-1], cw=0x80)              # the rising edge of bit 7
        assert state_of(csp.status[-1]) is State.SWITCH_ON_DISABLED
        assert rig.read(2, 0x603F) == 0
        here = rig.read(2, 0x6064)
        for cw in (0x06, 0x07, 0x0F):
            csp.step(here, cw=cw)
        assert state_of(csp.status[-1]) is State.OPERATION_ENABLED
        for _ in range(300):
            csp.step(here)
        # holding again (the arm sags a little while the integral takes the gravity load over)
        assert max(abs(e) for e in csp.error[-300:]) < window / 10 and csp.axis.fault_code == 0
        assert state_of(csp.status[-1]) is State.OPERATION_ENABLED


def test_software_position_limits_clamp_the_target_and_set_bit_11():
    with Lockstep((1,)) as rig:
        csp = Csp(rig, 1)
        limit = csp.hold + round(0.05 * csp.k_link)     # 0.05 rad ahead of where the joint stands
        rig.write(1, 0x607D, 2, limit)
        csp.move(0.15, 0.3, settle=400)
        beyond = np.array(csp.targets) > limit
        assert beyond.any()
        bit11 = np.array([bool(sw & 0x0800) for sw in csp.status])
        # set in the TPDO answering each target beyond the limit, and only then
        assert np.array_equal(bit11, beyond)
        planned = round(0.15 * csp.k_link) + csp.hold
        # the clamp holds: the abrupt stop of the demand overshoots a little, nothing like the plan
        assert max(csp.position) - limit < 0.05 * (planned - limit)
        assert csp.position[-1] == pytest.approx(limit, abs=rig.read(1, 0x6067))
        assert abs(csp.truth_link[-1] * csp.k_link - limit) < 0.001 * csp.k_link
        # a target back inside is followed again and the bit clears
        back = csp.hold + round(0.02 * csp.k_link)
        csp.move((back - limit) / csp.k_link, 0.3, start=limit)
        assert not any(sw & 0x0800 for sw in csp.status[-300:])
        assert csp.position[-1] == pytest.approx(back, abs=rig.read(1, 0x6067))
