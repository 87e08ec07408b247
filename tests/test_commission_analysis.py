"""gateway.commission.analysis: step figures, frequency response from steps and inertia from torque, against
responses whose figures are known in closed form."""
from __future__ import annotations

import math

import numpy as np
import pytest

from gateway.commission import analysis as an

T = 1e-3


def first_order_record(tau: float, lead: int = 100, n: int = 2000, amplitude: float = 2.0, y0: float = 0.5):
    """A step at sample ``lead`` through a first-order lag sampled exactly: the command acts over the cycle
    after it, so sample lead + m is the continuous response at m cycles."""
    u = np.r_[np.zeros(lead), np.full(n, amplitude)]
    a = math.exp(-T / tau)
    y = np.empty(len(u))
    y[0] = 0.0
    for k in range(1, len(u)):
        y[k] = a * y[k - 1] + (1 - a) * u[k - 1]
    return u, y + y0, an.StepWindow(lead, lead + n, 50, amplitude)


def test_first_order_figures_match_the_closed_form():
    tau = 0.02
    u, y, w = first_order_record(tau)
    f = an.step_figures(y, [w], T)
    # 10 % at τ ln(10/9), 90 % at τ ln 10; into the 2 % band at τ ln 50
    assert f.rise_time == pytest.approx(tau * math.log(9.0), rel=0.01)
    assert f.settling_time == pytest.approx(tau * math.log(50.0), rel=0.01)
    assert f.overshoot == pytest.approx(0.0, abs=1e-12)
    assert f.steady_state_error == pytest.approx(0.0, abs=1e-9)
    assert f.settled


def test_second_order_overshoot_and_steady_state_error():
    zeta, wn = 0.3, 2 * math.pi * 10.0
    lead, n = 50, 1500
    t = np.arange(n) * T
    wd = wn * math.sqrt(1 - zeta ** 2)
    resp = 1 - np.exp(-zeta * wn * t) * (np.cos(wd * t) + zeta / math.sqrt(1 - zeta ** 2) * np.sin(wd * t))
    gain = 0.95                                   # reaches 95 % of the command: 5 % steady-state error
    y = np.r_[np.zeros(lead), gain * 3.0 * resp]
    w = an.StepWindow(lead, lead + n, 40, 3.0)
    f = an.step_figures(y, [w], T)
    assert f.overshoot == pytest.approx(math.exp(-zeta * math.pi / math.sqrt(1 - zeta ** 2)), rel=0.01)
    assert f.steady_state_error == pytest.approx(0.05 * 3.0, rel=0.01)


def test_steps_down_count_like_steps_up():
    tau = 0.01
    u, y, w = first_order_record(tau)
    down = an.StepWindow(w.start, w.end, w.before, -w.amplitude)
    f_up = an.step_figures(y, [w], T)
    f_down = an.step_figures(-y, [down], T)
    assert f_down.rise_time == pytest.approx(f_up.rise_time)
    assert f_down.settling_time == pytest.approx(f_up.settling_time)


def test_unsettled_response_says_so():
    u, y, w = first_order_record(0.5, n=400)     # τ = 0.5 s in a 0.4 s window
    with pytest.raises(an.AnalysisError, match="moved"):
        an.step_figures(y - 0.5 + 0.0, [an.StepWindow(w.start, w.end, w.before, 100.0)], T)
    f = an.step_figures(y, [w], T)
    assert not f.settled and math.isnan(f.settling_time)


def test_frequency_response_of_a_sampled_first_order_lag():
    # y[k+1] = a y[k] + (1 - a) u[k]: H(z) = (1 - a) / (z - a); |H| = 1/√2 where
    # cos ω = 1 - (1 - a)² / (2 a)   (ω = 2π f T)
    tau = 0.01
    u, y, w = first_order_record(tau, n=1000)
    a = math.exp(-T / tau)
    f_expected = math.acos(1 - (1 - a) ** 2 / (2 * a)) / (2 * math.pi * T)
    fr = an.frequency_response(u, y, [w], T)
    assert fr.static_gain == pytest.approx(1.0, abs=1e-6)
    assert fr.bandwidth() == pytest.approx(f_expected, rel=2e-3)
    # the whole magnitude, not only its crossing
    z = np.exp(2j * math.pi * fr.frequency * T)
    assert np.allclose(fr.magnitude, np.abs((1 - a) / (z - a)), rtol=1e-3, atol=1e-4)


def test_frequency_response_averages_steps_of_both_signs():
    tau = 0.01
    u, y, w = first_order_record(tau, n=1000, y0=0.0)
    # the same record mirrored: a step down of the same size, averaged with the step up
    u2 = np.r_[u, u[-1] - u[w.start:]]
    y2 = np.r_[y, y[-1] - (y[w.start:] - y[w.start - 1])]
    w2 = an.StepWindow(len(u), len(u) + 1000, 50, -w.amplitude)
    one = an.frequency_response(u, y, [w], T)
    both = an.frequency_response(u2, y2, [w, w2], T)
    assert both.bandwidth() == pytest.approx(one.bandwidth(), rel=1e-3)


def test_notch_and_peak_are_found():
    f = np.geomspace(1, 400, 800)
    s = 2j * math.pi * f
    wa, wr = 2 * math.pi * 50, 2 * math.pi * 10
    h = (s ** 2 / wa ** 2 + 0.02 * s / wa + 1) / (s ** 2 / wr ** 2 + 0.6 * s / wr + 1)
    fr = an.FrequencyResponse(f, h, 1.0)
    assert 9.0 < fr.bandwidth() < 20.0
    assert fr.notch() == pytest.approx(50.0, rel=0.01)
    f_peak, m_peak = fr.peak()
    assert m_peak > 1.0 and f_peak < fr.bandwidth()


def test_inertia_from_torque_of_a_step_with_friction_and_gravity():
    J, c, b, g = 3.0e-3, 0.4, 2e-4, -0.05       # N·m, N·m·s/rad, N·m/rad: friction and a gravity gradient
    lead, n, v1, dv = 200, 600, 5.0, 4.0
    t = np.arange(n) * T
    # a response with a ringing part, as a two-mass drive shows
    resp = 1 - np.exp(-t / 0.02) * np.cos(2 * math.pi * 15 * t)
    v = np.r_[np.full(lead, v1), v1 + dv * resp]
    theta = np.cumsum(v) * T
    torque = c + b * v + g * theta
    torque[1:] += J * np.diff(v) / T             # what accelerates it, over the cycle before each sample
    w = an.StepWindow(lead, lead + n, 100, dv)
    assert an.inertia_from_step(v, torque, theta, w, T) == pytest.approx(J, rel=0.01)


def test_windows_too_short_or_empty_are_refused():
    with pytest.raises(an.AnalysisError, match="too short"):
        an.StepWindow(10, 15, 5, 1.0)
    with pytest.raises(an.AnalysisError, match="zero amplitude"):
        an.StepWindow(10, 100, 5, 0.0)
    with pytest.raises(an.AnalysisError, match="no step"):
        an.step_figures(np.zeros(10), [], T)
