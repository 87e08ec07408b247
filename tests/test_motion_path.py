"""Paths and the 1-DoF path profile, without a robot: geometry, time optimality, blends, override, stops."""
import math

import numpy as np
import pytest

from gateway.motion import so3
from gateway.motion.limits import Constraint, path_limits, velocity_change_distance
from gateway.motion.path_profile import PathChain, PathMotion, Report, Segment
from gateway.motion.paths import ArcPath, BlendPath, LinePath, PathError, SubPath
from gateway.motion.phase_sync import PhaseMotion, phase_limits

DT = 1e-3
V, A, J = 0.25, 2.0, 20.0                                   # linear limits, m/s, m/s², m/s³
WV, WA, WJ = math.radians(90), math.radians(360), math.radians(3600)


def time_optimal(L, v, a, j):
    """Rest-to-rest minimum time for distance L: accelerate as fast as (a, j) allow to a peak velocity,
    cruise if it reached v, brake symmetrically. Closed form, peak velocity by bisection."""
    def t_acc(vp):
        return vp / a + a / j if vp >= a * a / j else 2.0 * math.sqrt(vp / j)
    if v * t_acc(v) <= L:
        return 2.0 * t_acc(v) + (L - v * t_acc(v)) / v
    lo, hi = 0.0, v
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if mid * t_acc(mid) <= L else (lo, mid)
    return 2.0 * t_acc(lo)


def limits_for(path, speed):
    b = path.bounds
    return path_limits(math.inf, [Constraint(*b.lin, speed, A, J, "travel speed"),
                                  Constraint(*b.rot, WV, WA, WJ, "rotation")])[0]


def run(motion, chain, t_end=60.0, at=None):
    """Sample a PathMotion every cycle; `at` maps cycle index -> callable(motion, t_prev)."""
    P, R, S = [], [], []
    k = 0
    while True:
        k += 1
        t = k * DT
        if at and k in at:
            at[k](motion, t - DT)
        st = motion.sample(t)
        seg = chain.segments[st.index]
        P.append(seg.path.point(st.s))
        R.append(seg.path.rotation(st.s))
        S.append(st.u)
        if motion.finished(t) or t > t_end:
            return np.array(P), R, np.array(S), t


def derivatives(P):
    v = np.linalg.norm(np.diff(P, axis=0), axis=1) / DT
    a = np.linalg.norm(np.diff(P, 2, axis=0), axis=1) / DT ** 2
    j = np.linalg.norm(np.diff(P, 3, axis=0), axis=1) / DT ** 3
    return v, a, j


# Sampled positions near 1 m carry rounding of a few 1e-16 m: the third difference /Δt³ turns 8 such
# errors into ~2 m/s³ at 1 ms. A difference quotient of a sampled signal is an average of the true
# derivative over its window, so beyond rounding it cannot exceed the true maximum.
JERK_ROUNDING = 8 * 4e-16 / DT ** 3


def test_line_is_exact_and_its_orientation_geodesic():
    R0, R1 = so3.rpy_to_matrix([math.pi, 0.1, 0.2]), so3.rpy_to_matrix([math.pi - 0.2, -0.1, 0.5])
    line = LinePath([1.0, 0.1, 0.4], R0, [1.2, -0.1, 0.5], R1)
    u = (line.p1 - line.p0) / np.linalg.norm(line.p1 - line.p0)
    for s in np.linspace(0, line.S, 7):
        assert np.array_equal(line.point(s), line.p0 + s * u) or np.allclose(line.point(s), line.p0 + s * u,
                                                                              atol=1e-16)
    assert np.allclose(line.point(line.S), line.p1, atol=1e-15)
    assert np.allclose(line.rotation(line.S), R1, atol=1e-12)
    # the angle to R0 grows linearly with s (geodesic, constant rate)
    angles = [so3.angle_between(R0, line.rotation(s)) for s in np.linspace(0, line.S, 5)]
    assert np.allclose(np.diff(angles), angles[-1] / 4, rtol=1e-9)
    # mostly rotation: parameterised by the angle, still exactly straight
    spin = LinePath([1.0, 0.1, 0.4], R0, [1.0, 0.1, 0.401], R1, by_angle=True)
    assert spin.S == pytest.approx(so3.angle_between(R0, R1))
    assert np.allclose(spin.point(spin.S / 2), [1.0, 0.1, 0.4005], atol=1e-15)


def test_arc_through_three_points():
    p0, via, p1 = np.array([1.25, 0.0, 0.4]), np.array([1.278284, 0.011716, 0.4]), np.array([1.29, 0.04, 0.4])
    arc = ArcPath(p0, via, p1, np.eye(3), np.eye(3))
    assert arc.radius == pytest.approx(0.04, abs=1e-6)
    assert np.allclose(arc.center, [1.25, 0.04, 0.4], atol=1e-6)
    assert arc.length == pytest.approx(0.04 * math.pi / 2, rel=1e-5)
    pts = np.array([arc.point(s) for s in np.linspace(0, arc.S, 201)])
    assert np.allclose(np.linalg.norm(pts - arc.center, axis=1), arc.radius, atol=1e-12)
    assert np.min(np.linalg.norm(pts - via, axis=1)) < 1e-3 * arc.S
    assert np.allclose(pts[-1], p1, atol=1e-12)
    with pytest.raises(PathError, match="on one line"):
        ArcPath(p0, p0 + [0.01, 0, 0], p0 + [0.02, 0, 0], np.eye(3), np.eye(3))


@pytest.mark.parametrize("length, speed", [(0.2, 0.015), (0.15, 0.25), (0.004, 0.25)])
def test_single_line_profile_is_time_optimal(length, speed):
    line = LinePath([1.0, 0.0, 0.4], np.eye(3), [1.0 + length, 0.0, 0.4], np.eye(3))
    lim = limits_for(line, speed)
    chain = PathChain.build([Segment(line, lim, Report(0, 0.0))])
    motion = PathMotion(chain, 0.0)
    P, _, _, t_end = run(motion, chain)
    T = time_optimal(length, speed, A, J)
    assert motion.end_time == pytest.approx(T, rel=1e-9)
    assert t_end <= T + DT
    assert np.allclose(P[-1], line.p1, atol=1e-15)
    v, a, j = derivatives(P)
    assert v.max() <= speed * (1 + 1e-9) and a.max() <= A * (1 + 1e-9) and j.max() <= J + JERK_ROUNDING


def corner_chain(zone, speed, rot=True, angle_deg=90.0):
    R0 = so3.rpy_to_matrix([math.pi, 0, 0])
    R1 = so3.rpy_to_matrix([math.pi, 0, 0.3]) if rot else R0
    R2 = so3.rpy_to_matrix([math.pi - 0.2, 0, 0.3]) if rot else R0
    P0, P1 = np.array([1.0, 0.0, 0.4]), np.array([1.2, 0.0, 0.4])
    th = math.radians(angle_deg)
    P2 = P1 + 0.15 * np.array([math.cos(th), math.sin(th), 0.0])
    l1, l2 = LinePath(P0, R0, P1, R1), LinePath(P1, R1, P2, R2)
    d = min(zone, 0.45 * l1.length, 0.45 * l2.length)
    u1, u2 = l1.d / l1.length, l2.d / l2.length
    blend = BlendPath(P1, u1, u2, d, R1, -(d / l1.length) * l1.W, l1.W / l1.length,
                      (d / l2.length) * l2.W, l2.W / l2.length)
    segs = [Segment(SubPath(l1, 0, l1.S - d), limits_for(l1, speed), Report(0, 0.0)),
            Segment(blend, limits_for(blend, speed), Report(0, l1.S - d, d / (blend.S / 2)),
                    Report(1, 0.0, d / (blend.S / 2)), blend.S / 2),
            Segment(SubPath(l2, d, l2.S), limits_for(l2, speed), Report(1, d))]
    return PathChain.build(segs), (l1, l2, P1, d)


@pytest.mark.parametrize("zone, speed, angle", [(0.005, 0.015, 90.0), (0.010, 0.25, 90.0), (0.02, 0.25, 30.0),
                                                (0.01, 0.25, 150.0)])
def test_blend_stays_in_zone_and_holds_limits(zone, speed, angle):
    chain, (l1, l2, corner, d) = corner_chain(zone, speed, angle_deg=angle)
    motion = PathMotion(chain, 0.0)
    P, R, _, _ = run(motion, chain)
    # every point is on one of the two lines or inside the zone sphere of the corner
    def dist_to_segment(p, a, b):
        ab = b - a
        k = np.clip((p - a) @ ab / (ab @ ab), 0.0, 1.0)
        return np.linalg.norm(p - a - k * ab)
    for p in P:
        on_line = min(dist_to_segment(p, l1.p0, l1.p1), dist_to_segment(p, l2.p0, l2.p1)) < 1e-12
        assert on_line or np.linalg.norm(p - corner) <= d * (1 + 1e-12)
    assert np.min(np.linalg.norm(P - corner, axis=1)) > 0.0     # it did cut the corner
    assert np.allclose(P[-1], l2.p1, atol=1e-15)
    v, a, j = derivatives(P)
    assert v.max() <= speed * (1 + 1e-9)
    assert a.max() <= A * (1 + 1e-6)
    assert j.max() <= J + JERK_ROUNDING
    w = np.array([so3.log3(R[i].T @ R[i + 1]) for i in range(len(R) - 1)]) / DT
    assert np.linalg.norm(w, axis=1).max() <= WV * (1 + 1e-6)
    assert (np.linalg.norm(np.diff(w, axis=0), axis=1) / DT).max() <= WA * (1 + 1e-3)


def test_override_replans_online_within_limits():
    line = LinePath([1.0, 0.0, 0.4], np.eye(3), [1.3, 0.0, 0.4], np.eye(3))
    lim = limits_for(line, 0.25)
    chain = PathChain.build([Segment(line, lim, Report(0, 0.0))])
    motion = PathMotion(chain, 0.0)
    at = {400: lambda m, t: m.set_override(0.3, t), 900: lambda m, t: m.set_override(1.0, t)}
    P, _, _, _ = run(motion, chain, at=at)
    v, a, j = derivatives(P)
    assert a.max() <= A * (1 + 1e-6) and j.max() <= J + JERK_ROUNDING
    assert v[600:850].max() <= 0.3 * 0.25 * (1 + 1e-9)          # slowed to 30 % after the change settled
    assert np.allclose(P[-1], line.p1, atol=1e-15)
    assert np.all(np.diff(P[:, 0]) >= 0)                       # never backwards along the line


def test_stop_brakes_along_the_path():
    chain, (l1, l2, corner, d) = corner_chain(0.01, 0.25)
    motion = PathMotion(chain, 0.0)
    P, _, U, t_end = run(motion, chain, at={300: lambda m, t: m.stop(t)})
    assert motion.stopping and U[-1] < chain.total                # stopped before the end of the chain
    v, a, j = derivatives(P)
    assert v[-1] <= J * DT ** 2 and a.max() <= A * (1 + 1e-6) and j.max() <= J + JERK_ROUNDING
    assert np.all(np.diff(U) >= -1e-15)


def test_chain_junction_velocities_are_feasible():
    chain, _ = corner_chain(0.01, 0.25)
    b = chain.boundary
    assert b[0] == 0.0 and b[-1] == 0.0 and 0.0 < b[1] <= chain.segments[1].limits.velocity
    for k, seg in enumerate(chain.segments):
        need = velocity_change_distance(b[k], b[k + 1], seg.limits.acceleration, seg.limits.jerk)
        assert need <= seg.path.S


def test_phase_mode_check_reports_fallback():
    # a 100 mm diagonal with a 20° turn: the rotation's scaled profile would break the rotational
    # limits, so Ruckig drops phase synchronisation and x and y follow different profile shapes
    p0 = np.array([1.0, 0.1, 0.5])
    p1 = p0 + 0.1 * np.array([0.8, 0.6, 0.0])
    R0 = so3.rpy_to_matrix([math.pi, 0.0, 0.0])
    R1 = so3.rpy_to_matrix([math.pi, 0.0, 0.35])
    lin = limits_for(LinePath(p0, R0, p1, R1), 0.25)
    angular = type("L", (), {"velocity": WV, "acceleration": WA, "jerk": WJ})
    m = PhaseMotion(p0, R0, p1, R1, *phase_limits(p0, p1, lin, angular, "box"), 0.0)
    check = m.checks[0]
    assert not check.phase
    text = check.describe("MOVL line 12")
    assert text.startswith("MOVL line 12: Ruckig fell back to time synchronisation, path deviates by ")
    assert text.endswith(" mm")
    # the reported deviation is what sampling the trajectory independently shows
    pts = np.array([m.sample(t)[0] for t in np.arange(0, m.end_time, DT)])
    u = (p1 - p0) / np.linalg.norm(p1 - p0)
    r = pts - p0
    dev = np.linalg.norm(r - np.outer(r @ u, u), axis=1).max()
    assert dev > 1e-4 and check.deviation == pytest.approx(dev, rel=0.05)
    # a line without reorientation stays phase-synchronised and straight
    ok = PhaseMotion(p0, R0, p1, R0, *phase_limits(p0, p1, lin, angular, "box"), 0.0).checks[0]
    assert ok.phase and ok.deviation < 1e-12
    # re-planned from a moving state (override), phase synchronisation is lost as well
    m2 = PhaseMotion(p0, R0, p1, R0, *phase_limits(p0, p1, lin, angular, "box"), 0.0)
    again = m2.set_override(0.5, 0.3 * m2.end_time)
    assert not again.phase and again.deviation > 1e-5
