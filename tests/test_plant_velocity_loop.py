"""Step responses of the drives' velocity loops (CSV, a velocity step on a moving axis, link free) against the
bandwidth the gains were designed for, from fmu/tuning.py (velocity_bandwidth of the gains read from
0x2001/0x2002 and the inertia the joint sees: rotor plus the link's M_ii(q) / N²).

The measured closed-loop gain |T(f)| is the spectrum of the step response's increments over that of the
step (so a one-cycle misalignment costs nothing), taken from the velocity actual value 0x606C of TPDO2.
The design model is a rigid axis; the plant's reducer is compliant, so the two agree to the degree the loop
is slower than the gear's anti-resonance f_a = sqrt(k/J_link)/2π:
- tuned at a seventh of f_a or lower (a commissioning script's gains_for(J, f)): within 5 %;
- the factory tuning at f_a / 2 (drives/axis.py): the motor's -3 dB point lies within 25 % of the rigid
  figure (below it: above ~f_a/2 the link no longer follows the motor one to one), and the link does not
  ring: its step overshoot stays within 10 points of the rigid model's.
The axis moves at 30 rad/s (motor) before the step so that friction does not reverse; joints 1 (vertical
axis) and 6 carry no gravity load that would change as they turn.
"""
import math
import struct

import numpy as np
import pytest

from drives.axis import gear_antiresonance
from fmu.tuning import Gains, gains_for, velocity_bandwidth, velocity_response
from plant_helpers import Lockstep

V0, STEP = 30.0, 20.0        # rad/s, motor
SAMPLES = 1000


def inertia(rig, node) -> float:
    p = rig.plant.axis(node).fmu.params
    return p.motor_inertia + rig.plant.dyn.mass_matrix(rig.plant.q)[node - 1, node - 1] / p.gear_ratio ** 2


def step_response(rig, node):
    """Velocity actual (TPDO2, 0x606C) after a CSV step V0 -> V0 + STEP, normalised; and the link's truth."""
    k = rig.plant.axis(node).model.increments_per_motor_rad
    n = rig.plant.axis(node).model.drive.gear_ratio
    rig.write(node, 0x1801, 1, 0x40000280 + node)                  # TPDO2: 0x606C, 0x6077
    rig.start_operational()
    rig.enable(node, 9)
    rig.write(node, 0x60FF, 0, round(V0 * k))
    rig.sync(500)
    rig.write(node, 0x60FF, 0, round((V0 + STEP) * k))
    motor, link = [], []
    for _ in range(SAMPLES):
        (tpdo2,) = [f for f in rig.sync() if f.cob_id == 0x280 + node]
        motor.append((struct.unpack("<ih", tpdo2.data)[0] / k - V0) / STEP)
        link.append((rig.plant.axis(node).link_velocity * n - V0) / STEP)
    return np.array(motor), np.array(link)


def gain_of(y: np.ndarray, f: np.ndarray, h: float) -> np.ndarray:
    """|T(f)| from a unit step response sampled every h (the step's increments are one unit sample)."""
    dy = np.diff(np.concatenate([[0.0], y]))
    t = np.arange(len(dy)) * h
    return np.abs(np.exp(-2j * np.pi * np.outer(f, t)) @ dy)


def minus_3db(y: np.ndarray, h: float, near: float) -> float:
    f = np.linspace(near / 20, 3 * near, 2400)
    g = gain_of(y, f, h)
    i = int(np.argmax(g < 1 / math.sqrt(2)))
    assert i > 0, "no -3 dB point in range"
    return float(f[i - 1] + (f[i] - f[i - 1]) * (g[i - 1] - 1 / math.sqrt(2)) / (g[i - 1] - g[i]))


def designed(rig, node):
    g = Gains(vel_kp=rig.read(node, 0x2001), vel_ti=rig.read(node, 0x2002), pos_kp=rig.read(node, 0x2000),
              current_bw=rig.read(node, 0x2003))
    j = inertia(rig, node)
    return g, j, velocity_bandwidth(g, j, vel_filter_tc=rig.read(node, 0x2006))


def rigid_overshoot(g, j, tc) -> float:
    """Peak of the rigid model's unit step response (inverse FFT of T over a long window)."""
    h, n = 1e-4, 2 ** 15
    f = np.fft.rfftfreq(n, h)
    t = np.array([velocity_response(g, j, x, vel_filter_tc=tc) if x > 0 else 1.0 for x in f])
    impulse = np.fft.irfft(t, n)
    return float(np.max(np.cumsum(impulse)))


@pytest.mark.parametrize("node,fraction", [(1, 1 / 8), (6, 1 / 7)], ids=["J1-main", "J6-wrist"])
def test_commissioned_bandwidth_is_measured_within_5_percent(node, fraction):
    with Lockstep((node,)) as rig:
        drive = rig.plant.axis(node).model.drive
        f_a = gear_antiresonance(drive, rig.plant.dyn.mass_matrix(rig.plant.q)[node - 1, node - 1])
        target = gains_for(inertia(rig, node), fraction * f_a, current_bw=rig.read(node, 0x2003))
        rig.write(node, 0x2001, 0, target.vel_kp)                  # what a commissioning script writes
        rig.write(node, 0x2002, 0, target.vel_ti)
        g, j, expected = designed(rig, node)
        motor, link = step_response(rig, node)
        assert minus_3db(motor, rig.plant.cycle, expected) == pytest.approx(expected, rel=0.05)
        assert minus_3db(link, rig.plant.cycle, expected) == pytest.approx(expected, rel=0.05)
        assert motor[-100:] == pytest.approx(np.ones(100), abs=0.01)           # settles on the new speed


@pytest.mark.parametrize("node", [1, 4], ids=["J1-main", "J4-wrist"])
def test_factory_tuning_matches_its_design_and_does_not_ring(node):
    with Lockstep((node,)) as rig:
        g, j, expected = designed(rig, node)
        motor, link = step_response(rig, node)
        assert minus_3db(motor, rig.plant.cycle, expected) == pytest.approx(expected, rel=0.25)
        assert link.max() <= rigid_overshoot(g, j, rig.read(node, 0x2006)) + 0.10
        tail = link[300:]                                           # 0.3 s on: the gear mode has died out
        assert np.ptp(tail) < 0.02
