"""fmu.tuning: gains from bandwidths and back, and the closed velocity loop's -3 dB frequency against the
closed-form result for a PI on a pure inertia."""
from __future__ import annotations

import math

import pytest

from fmu import ServoParameterError, ServoParams, tuning


def test_gains_follow_the_rules_and_invert():
    inertia = tuning.total_inertia(1.6e-4, 2.0, 100.0)
    assert inertia == pytest.approx(1.6e-4 + 2.0 / 100.0 ** 2)
    g = tuning.gains_for(inertia, 80.0, current_bw=1500.0, integral_ratio=5.0, position_ratio=3.0)
    w = 2 * math.pi * 80.0
    assert (g.vel_kp, g.vel_ti, g.pos_kp) == pytest.approx((w * inertia, 5.0 / w, w / 3.0))
    assert g.current_tc == pytest.approx(1.0 / (2 * math.pi * 1500.0))
    b = tuning.bandwidths_of(g, inertia)
    assert (b.velocity, b.position, b.current) == pytest.approx((80.0, 80.0 / 3.0, 1500.0))


def test_defaults_are_the_rounded_tuning_of_the_nominal_axis():
    p = ServoParams()
    g = tuning.gains_for(p.total_inertia(2.0), 80.0)
    assert p.vel_kp == pytest.approx(g.vel_kp, rel=0.01)
    assert p.vel_ti == pytest.approx(g.vel_ti, rel=0.01)
    assert p.pos_kp == pytest.approx(g.pos_kp, rel=0.01)
    tuned = p.with_gains(g)
    assert (tuned.vel_kp, tuned.vel_ti, tuned.pos_kp, tuned.current_bw) == (g.vel_kp, g.vel_ti, g.pos_kp, 1000.0)


def test_p_loop_on_an_inertia_has_its_crossover_as_bandwidth():
    inertia = 3.6e-4
    g = tuning.Gains(vel_kp=2 * math.pi * 50.0 * inertia, vel_ti=0.0, pos_kp=1.0, current_bw=1e12)
    # T = w / (s + w): -3 dB exactly at the crossover
    assert tuning.velocity_bandwidth(g, inertia) == pytest.approx(50.0, rel=1e-6)


@pytest.mark.parametrize("ratio", [2.0, 4.0, 8.0])
def test_pi_loop_bandwidth_matches_the_closed_form(ratio):
    inertia, f_v = 3.6e-4, 80.0
    g = tuning.gains_for(inertia, f_v, current_bw=1e12, integral_ratio=ratio)
    # T = (w s + w^2/r) / (s^2 + w s + w^2/r); |T(j W)|^2 = 1/2 gives u = (W/w)^2 as the positive root of
    # u^2 - (1 + 2/r) u - 1/r^2 = 0
    b = 1.0 + 2.0 / ratio
    u = 0.5 * (b + math.sqrt(b * b + 4.0 / ratio ** 2))
    assert tuning.velocity_bandwidth(g, inertia) == pytest.approx(f_v * math.sqrt(u), rel=1e-6)
    assert abs(tuning.velocity_response(g, inertia, 1e-3)) == pytest.approx(1.0, abs=1e-6)


def test_bad_tuning_input_is_refused():
    with pytest.raises(ServoParameterError, match="inertia"):
        tuning.gains_for(-1.0, 80.0)
    with pytest.raises(ServoParameterError, match="velocity_bw"):
        tuning.gains_for(1e-4, 0.0)
