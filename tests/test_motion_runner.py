"""The per-cycle runner on weld6 at 1 ms, offline: the commanded side's acceptance figures, refusals, stops."""
import math

import numpy as np
import pytest

import robots
from gateway.motion import ProgramError, parse_program
from gateway.motion.runner import MotionRunner, RunnerOptions

DT = 1e-3
V, A, J = 0.25, 2.0, 20.0        # the programs' linear limits in SI
ROBOT = robots.load("weld6")
KIN = ROBOT.kinematics()

HEAD = """\
program: t
robot: weld6
defaults:
  linear: {velocity: 250, acceleration: 2000, jerk: 20000}
  angular: {velocity: 90, acceleration: 360, jerk: 3600}
  joint_speed: 50
%s
instructions:
"""


def make(body, extra_defaults=""):
    text = HEAD % extra_defaults + body
    first = text.count("\n", 0, text.index("instructions:")) + 2      # line of the first instruction
    return parse_program(text, "t.yaml"), first


def run(program, options=None, q0=None, correction=None, at=None, max_steps=60000):
    """Run to done; correction(t, cmd_prev) -> None or (offset, velocity); at: {step: fn(runner)}."""
    runner = MotionRunner(ROBOT, program, DT, options)
    runner.start(ROBOT.q_home if q0 is None else q0)
    cmds, prev = [], None
    for k in range(1, max_steps + 1):
        if at and k in at:
            at[k](runner)
        c = runner.step(correction(k * DT, prev) if correction and prev is not None else None)
        cmds.append(c)
        prev = c
        if c.done:
            return runner, cmds
    raise AssertionError("program did not finish")


def pose_yaml(pose):
    x, y, z = np.asarray(pose.p) * 1e3
    r, p, w = np.degrees(pose.rpy())
    return f"{{xyz: [{x:.6f}, {y:.6f}, {z:.6f}], rpy: [{r:.9f}, {p:.9f}, {w:.9f}]}}"


def time_optimal(L, v, a, j):
    """Rest-to-rest minimum time over L with (v, a, j), closed form (peak velocity by bisection)."""
    def t_acc(vp):
        return vp / a + a / j if vp >= a * a / j else 2.0 * math.sqrt(vp / j)
    if v * t_acc(v) <= L:
        return 2.0 * t_acc(v) + (L - v * t_acc(v)) / v
    lo, hi = 0.0, v
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if mid * t_acc(mid) <= L else (lo, mid)
    return 2.0 * t_acc(lo)


def dist_to_segment(P, a, b):
    ab = b - a
    k = np.clip((P - a) @ ab / (ab @ ab), 0.0, 1.0)
    return np.linalg.norm(P - a - np.outer(k, ab), axis=1)


def fk_positions(cmds):
    return np.array([KIN.fk(c.q).p for c in cmds])


def third_difference_max(P, stride):
    Q = P[::stride]
    return float(np.max(np.linalg.norm(np.diff(Q, 3, axis=0), axis=1))) / (stride * DT) ** 3 if len(Q) > 3 else 0.0


P_START = np.array([1.10, -0.15, 0.50])
P_1 = np.array([1.15, 0.0, 0.45])
P_2 = np.array([1.25, 0.05, 0.42])
ACCEPT = """\
  - MOVJ: {pose: {xyz: [1100, -150, 500], rpy: [180, -25, 180]}}
  - MOVL: {pose: {xyz: [1150, 0, 450], rpy: [180, -25, 180]}, speed: 50}
  - MOVL: {pose: {xyz: [1250, 50, 420], rpy: [170, -20, 175]}, speed: 100}
  - MOVJ: {joints: [0, 0, 0, 0, -90, 0]}
"""


@pytest.fixture(scope="module")
def accepted():
    program, first = make(ACCEPT)
    runner, cmds = run(program)
    return program, first, runner, cmds


def test_movl_lines_are_straight_and_reach_their_targets(accepted):
    program, first, runner, cmds = accepted
    assert cmds[-1].done and cmds[-1].stop_reason is None
    starts = {first + 1: P_START, first + 2: P_1}
    for line, target in ((first + 1, P_1), (first + 2, P_2)):
        seg = [c for c in cmds if c.kind == "MOVL" and c.line == line]
        P = fk_positions(seg)
        assert np.max(dist_to_segment(P, starts[line], target)) <= 1e-6
        assert np.linalg.norm(P[-1] - target) <= 1e-6
        R_target = program.instructions[line - first].pose.R
        assert math.acos(min(1.0, (np.trace(KIN.fk(seg[-1].q).R.T @ R_target) - 1) / 2)) <= 1e-6


def test_movl_jerk_and_speed_stay_within_limits(accepted):
    program, first, runner, cmds = accepted
    for line in (first + 1, first + 2):
        seg = [c for c in cmds if c.kind == "MOVL" and c.line == line]
        speed = program.instructions[line - first].speed
        P_cmd = np.array([c.pose.p for c in seg])
        P_fk = fk_positions(seg)
        # the command and its FK agree to δ; rounding of ~1 m coordinates is 2.2e-16 m per value
        delta = float(np.max(np.linalg.norm(P_fk - P_cmd, axis=1))) + 4.4e-16
        v = np.linalg.norm(np.diff(P_fk, axis=0), axis=1) / DT
        a = np.linalg.norm(np.diff(P_fk, 2, axis=0), axis=1) / DT ** 2
        assert v.max() <= speed * (1 + 1e-6) + 2 * delta / DT
        assert a.max() <= A * (1 + 1e-6) + 4 * delta / DT ** 2
        # a difference quotient averages the true jerk over its window: only rounding (8 values of
        # error δ) can lift it above the limit, 8δ/h³ with h the stride
        assert third_difference_max(P_cmd, 1) <= J + 8 * 4.4e-16 / DT ** 3
        assert third_difference_max(P_fk, 10) <= J + 8 * delta / (10 * DT) ** 3


def test_movl_durations_are_near_time_optimal(accepted):
    program, first, runner, cmds = accepted
    for line, (p0, p1) in ((first + 1, (P_START, P_1)), (first + 2, (P_1, P_2))):
        n = sum(1 for c in cmds if c.kind == "MOVL" and c.line == line)
        speed = program.instructions[line - first].speed
        T = time_optimal(float(np.linalg.norm(p1 - p0)), speed, A, J)
        assert T <= n * DT <= 1.05 * T + DT
        rec = next(m for m in runner.moves if m.line == line)
        assert rec.duration == pytest.approx(n * DT, abs=1.5 * DT)


def test_movj_reaches_its_target_within_joint_limits(accepted):
    program, first, runner, cmds = accepted
    Q = np.array([c.q for c in cmds])
    assert np.all(Q >= ROBOT.q_min - 1e-12) and np.all(Q <= ROBOT.q_max + 1e-12)
    speeds = np.abs(np.diff(np.vstack([ROBOT.q_home, Q]), axis=0)) / DT
    assert np.all(speeds <= ROBOT.v_max * (1 + 1e-9))
    movj1 = [c for c in cmds if c.kind == "MOVJ" and c.line == first]
    assert np.linalg.norm(KIN.fk(movj1[-1].q).p - P_START) <= 1e-9
    assert np.max(np.abs(np.diff([c.q for c in movj1], axis=0)) / DT / ROBOT.v_max) <= 0.5 * (1 + 1e-9)
    assert np.allclose(cmds[-1].q, np.radians([0, 0, 0, 0, -90, 0]), atol=1e-12)
    assert np.all(cmds[-1].qd == 0)


def _refusal(body, extra=""):
    program, first = make(body, extra)
    runner, cmds = run(program)
    return first, runner, cmds


def test_unreachable_targets_are_refused_before_moving():
    first, runner, cmds = _refusal("  - MOVL: {pose: {xyz: [3000, 0, 500], rpy: [180, 0, 180]}, speed: 50}\n")
    reason = cmds[-1].stop_reason
    assert cmds[-1].done and reason.startswith(f"MOVL line {first}: target unreachable: unreachable: ")
    assert "\n" not in reason and all(np.array_equal(c.q, ROBOT.q_home) for c in cmds)
    first, runner, cmds = _refusal("  - MOVJ: {pose: {xyz: [3000, 0, 500], rpy: [180, 0, 180]}}\n")
    assert cmds[-1].stop_reason.startswith(f"MOVJ line {first}: target unreachable: unreachable: ")


Q_A = [0, 10, -20, 20, -30, 0]
Q_B = np.radians([0, 10, -20, 20, 30, 0])


def test_movl_through_the_wrist_singularity_is_refused():
    target = pose_yaml(KIN.fk(Q_B))
    body = f"  - MOVJ: {{joints: {Q_A}}}\n  - MOVL: {{pose: {target}, speed: 50}}\n"
    first, runner, cmds = _refusal(body)
    reason = cmds[-1].stop_reason
    assert reason.startswith(f"MOVL line {first + 1}: passes too near the wrist singularity at ")
    assert reason.endswith("< 0.1)")
    # the robot stopped at the MOVJ target and did not start the line
    assert np.allclose(cmds[-1].q, np.radians(Q_A), atol=1e-12)
    assert not any(c.kind == "MOVL" for c in cmds)
    # the measure it names is the robot's own at the place it names
    mm = float(reason.split(" at ")[1].split(" mm")[0])
    line_pts = KIN.fk(np.radians(Q_A)).p, KIN.fk(Q_B).p
    assert 0 < mm < 1e3 * np.linalg.norm(line_pts[1] - line_pts[0])


def test_on_singularity_movj_runs_the_move_in_joint_space():
    target = pose_yaml(KIN.fk(Q_B))
    body = f"  - MOVJ: {{joints: {Q_A}}}\n  - MOVL: {{pose: {target}, speed: 50, on_singularity: movj}}\n"
    first, runner, cmds = _refusal(body)
    assert cmds[-1].done and cmds[-1].stop_reason is None
    assert any(e.text.startswith(f"MOVL line {first + 1} runs as MOVJ: passes too near the wrist singularity")
               for e in runner.events)
    assert np.linalg.norm(KIN.fk(cmds[-1].q).p - KIN.fk(Q_B).p) <= 1e-9


def test_movl_leaving_the_joint_limits_is_refused():
    body = ("  - MOVJ: {pose: {xyz: [-1000, 50, 800], rpy: [180, 0, 0]}}\n"
            "  - MOVL: {pose: {xyz: [-1000, -50, 800], rpy: [180, 0, 0]}, speed: 50}\n")
    program, first = make(body)
    runner, cmds = run(program, q0=np.radians([170, 0, 0, 0, -90, 0]))
    assert cmds[-1].stop_reason == f"MOVL line {first + 1}: J1 would leave its range -180.0°..180.0° at 50.0 mm of 100.0 mm"


WELD = """\
  - MOVJ: {pose: {xyz: [1100, -150, 405], rpy: [180, -25, 180]}}
  - ARC_ON: {current: 180, voltage: 22.5, wire_feed: 8}
  - MOVL: {pose: {xyz: [1100, 0, 405], rpy: [180, -25, 180]}, speed: 15}
  - ARC_OFF
  - MOVL: {pose: {xyz: [1100, 0, 500], rpy: [180, -25, 180]}, speed: 100}
"""
W0, W1 = np.array([1.10, -0.15, 0.405]), np.array([1.10, 0.0, 0.405])


def _check_stop_at_rest_within_limits(cmds, k_fail):
    Q = np.array([c.q for c in cmds])
    assert np.all(Q >= ROBOT.q_min - 1e-12) and np.all(Q <= ROBOT.q_max + 1e-12)
    qd = np.diff(Q, axis=0) / DT
    qdd = np.diff(Q, 2, axis=0) / DT ** 2
    assert np.all(np.abs(qd) <= ROBOT.v_max * (1 + 1e-9))
    assert np.all(np.abs(qdd[k_fail - 2:]) <= ROBOT.a_max * (1 + 1e-3))
    assert np.max(np.abs(qd[-1])) <= np.max(ROBOT.j_max) * DT ** 2     # at rest at the end
    assert cmds[-1].done


def test_correction_out_of_reach_is_a_controlled_stop():
    program, first = make(WELD)
    t_jump = []

    def correction(t, prev):
        if prev.kind == "MOVL" and prev.arc_on and prev.s > 0.05:
            t_jump.append(t)
            return np.array([0.0, 0.0, -2.0]), np.zeros(3)      # 2 m under the table: out of reach
        return np.zeros(3), np.zeros(3)

    runner, cmds = run(program, correction=correction)
    reason = cmds[-1].stop_reason
    assert reason.startswith(f"MOVL line {first + 2} at 50.0 mm: IK fails: unreachable: ")
    k_fail = int(round(t_jump[0] / DT)) - 1
    # it braked along the seam: still on the line, short of its end, at rest, joints within limits
    P = fk_positions(cmds[k_fail:])
    assert np.max(dist_to_segment(P, W0, W1)) <= 1e-6
    assert np.linalg.norm(P[-1] - W0) < np.linalg.norm(W1 - W0)
    assert not any(c.kind == "MOVL" and c.line == first + 4 for c in cmds)
    _check_stop_at_rest_within_limits(cmds, k_fail)


def test_correction_jump_over_joint_speed_is_a_controlled_stop():
    program, first = make(WELD)

    def correction(t, prev):
        if prev.kind == "MOVL" and prev.arc_on and prev.s > 0.03:
            return np.array([0.0, 0.02, 0.0]), np.zeros(3)       # 20 mm sideways in one cycle
        return np.zeros(3), np.zeros(3)

    runner, cmds = run(program, correction=correction)
    reason = cmds[-1].stop_reason
    assert reason.startswith(f"MOVL line {first + 2} at 30.0 mm: J") and " over its limit " in reason
    k = next(i for i, c in enumerate(cmds) if c.stopping)
    _check_stop_at_rest_within_limits(cmds, k)
    assert np.max(dist_to_segment(fk_positions(cmds[k:]), W0, W1)) <= 1e-6


def test_smooth_correction_is_added_and_fed_forward():
    program, first = make(WELD)

    def correction(t, prev):
        if prev.kind == "MOVL" and prev.arc_on:
            w = 2 * math.pi * 0.5
            return (np.array([0.0, 0.0, 5e-4 * math.sin(w * t)]), np.array([0.0, 0.0, 5e-4 * w * math.cos(w * t)]))
        return None

    runner, cmds = run(program, correction=correction)
    assert cmds[-1].stop_reason is None
    weld = [c for c in cmds if c.kind == "MOVL" and c.line == first + 2]
    for c in weld[5:-5]:
        p = KIN.fk(c.q).p
        assert np.linalg.norm(p - c.pose.p) < 1e-9               # the command includes the correction
        assert abs(np.linalg.norm(c.correction) - abs(p[2] - 0.405)) < 1e-9
        assert abs(c.twist[2] - c.correction[2] * 0 - 5e-4 * math.pi * math.cos(math.pi * c.t)) < 1e-9
    # the retract starts where the corrected seam ended and goes straight to its own target
    retract = [c for c in cmds if c.kind == "MOVL" and c.line == first + 4]
    assert np.allclose(KIN.fk(retract[-1].q).p, [1.1, 0.0, 0.5], atol=1e-9)


def test_external_stop_brakes_on_the_line():
    program, first = make(WELD)
    runner, cmds = run(program, at={3000: lambda r: r.stop("drive 3: following error")})
    assert cmds[-1].stop_reason == "drive 3: following error"
    k = 2999
    P = fk_positions(cmds[k:])
    assert np.max(dist_to_segment(P, W0, W1)) <= 1e-6
    _check_stop_at_rest_within_limits(cmds, k)
    # a stop in a MOVJ brakes the joints
    runner, cmds = run(program, at={100: lambda r: r.stop("drive 1: fault")})
    assert cmds[-1].stop_reason == "drive 1: fault" and len(cmds) < 400
    _check_stop_at_rest_within_limits(cmds, 99)


def test_override_slows_the_line_without_leaving_it():
    program, first = make(WELD.replace("speed: 15}", "speed: 60}"))
    runner, cmds = run(program, at={1200: lambda r: r.set_override(0.5)})
    seg = [c for c in cmds if c.kind == "MOVL" and c.line == first + 2]
    P = fk_positions(seg)
    assert np.max(dist_to_segment(P, W0, W1)) <= 1e-6
    v = np.linalg.norm(np.diff(P, axis=0), axis=1) / DT
    assert v.max() <= 0.06 * (1 + 1e-6) and v[-600:-200].max() <= 0.03 * (1 + 1e-6)
    assert third_difference_max(np.array([c.pose.p for c in seg]), 1) <= J + 8 * 4.4e-16 / DT ** 3


def test_blend_in_a_program_stays_in_its_zone():
    body = """\
  - MOVJ: {pose: {xyz: [1100, -150, 405], rpy: [180, -25, 180]}}
  - MOVL: {pose: {xyz: [1100, 0, 405], rpy: [180, -25, 180]}, speed: 200, zone: 8}
  - MOVL: {pose: {xyz: [1200, 0, 405], rpy: [180, -25, 190]}, speed: 200}
"""
    program, first = make(body)
    runner, cmds = run(program)
    assert cmds[-1].stop_reason is None
    moving = [c for c in cmds if c.kind == "MOVL"]
    P = fk_positions(moving)
    corner = np.array([1.1, 0.0, 0.405])
    off = np.minimum(dist_to_segment(P, W0, corner), dist_to_segment(P, corner, np.array([1.2, 0.0, 0.405])))
    assert np.all((off <= 1e-6) | (np.linalg.norm(P - corner, axis=1) <= 0.008 + 1e-6))
    assert np.any(off > 1e-4)                                   # the corner was cut, not stopped at
    assert any(c.segment == "blend" for c in moving)
    v = np.linalg.norm(np.diff(P, axis=0), axis=1) / DT
    assert v.min() > 0.0                                         # it did not stop at the corner
    P_cmd = np.array([c.pose.p for c in moving])
    assert third_difference_max(P_cmd, 1) <= J + 8 * 4.4e-16 / DT ** 3
    a = np.linalg.norm(np.diff(P_cmd, 2, axis=0), axis=1) / DT ** 2
    assert v.max() <= 0.2 * (1 + 1e-6) and a.max() <= A * (1 + 1e-6)
    assert np.allclose(P[-1], [1.2, 0.0, 0.405], atol=1e-9)


def test_phase_mode_reports_when_ruckig_falls_back():
    body = """\
  - MOVJ: {pose: {xyz: [1100, -100, 450], rpy: [180, -25, 180]}}
  - MOVL: {pose: {xyz: [1180, -40, 450], rpy: [180, -25, 200]}, speed: 250}
"""
    program, first = make(body)
    runner, cmds = run(program, RunnerOptions(sync="phase"))
    texts = [e.text for e in runner.events]
    hit = [t for t in texts if t.startswith(f"MOVL line {first + 1}: Ruckig fell back to time synchronisation, "
                                            "path deviates by ")]
    assert hit and hit[0].endswith(" mm")
    rec = next(m for m in runner.moves if m.line == first + 1)
    assert rec.sync == "phase" and rec.max_line_deviation > 1e-4
    reported = float(hit[0].split("deviates by ")[1].split(" mm")[0]) * 1e-3
    assert reported == pytest.approx(rec.max_line_deviation, rel=0.05)
    # the path mode runs the same line straight
    runner, cmds = run(program)
    rec = next(m for m in runner.moves if m.line == first + 1)
    assert rec.sync == "path" and rec.max_line_deviation < 1e-9
    assert not any("fell back" in e.text for e in runner.events)


def test_program_checked_against_the_robot():
    program, first = make("  - MOVJ: {joints: [0, 0, 0, 0, -90]}\n")
    with pytest.raises(ProgramError, match=rf"^t\.yaml:{first}: MOVJ: 5 joints given, robot weld6 has 6$"):
        MotionRunner(ROBOT, program, DT)
    program, first = make("  - MOVJ: {joints: [0, 0, 0, 0, 120, 0]}\n")
    with pytest.raises(ProgramError, match=rf"^t\.yaml:{first}: MOVJ: J5 = 120\.0° is outside its range "
                                           r"-135\.0°\.\.90\.0°$"):
        MotionRunner(ROBOT, program, DT)


def test_joint_limits_slow_the_path_instead_of_clipping_joints():
    qm = np.radians([0, 10, -20, 30, 12, 0])
    mid = KIN.fk(qm)
    lo = robots.Pose(np.asarray(mid.p) - [0, 0, 0.1], mid.R)
    hi = robots.Pose(np.asarray(mid.p) + [0, 0, 0.1], mid.R)
    body = f"  - MOVJ: {{pose: {pose_yaml(lo)}}}\n  - MOVL: {{pose: {pose_yaml(hi)}, speed: 250}}\n"
    program, first = make(body)
    runner, cmds = run(program, q0=qm)
    assert cmds[-1].stop_reason is None
    rec = next(m for m in runner.moves if m.line == first + 1)
    assert rec.binding.startswith("J")                       # a joint, not the travel speed, set the pace
    seg = [c for c in cmds if c.line == first + 1]
    assert len(seg) * DT > time_optimal(0.2, 0.25, A, J)        # slower than the Cartesian limits allow
    Q = np.array([c.q for c in seg])
    qd, qdd = np.diff(Q, axis=0) / DT, np.diff(Q, 2, axis=0) / DT ** 2
    qddd = np.diff(Q[::5], 3, axis=0) / (5 * DT) ** 3
    assert np.all(np.abs(qd) <= ROBOT.v_max) and np.all(np.abs(qdd) <= ROBOT.a_max)
    assert np.all(np.abs(qddd) <= ROBOT.j_max)
    P = fk_positions(seg)
    assert np.max(dist_to_segment(P, np.asarray(lo.p), np.asarray(hi.p))) <= 1e-6


def test_planning_can_be_spread_over_cycles():
    program, first = make(WELD)
    _, plain = run(program)
    runner = MotionRunner(ROBOT, program, DT, RunnerOptions(plan_steps_per_cycle=3))
    kin = runner._kins[None]
    calls = []
    counted = type("Counted", (), {"ik": lambda self, pose, q: (calls.append(1), kin.ik(pose, q))[1],
                                   "__getattr__": lambda self, name: getattr(kin, name)})()
    runner._kins[None] = counted
    runner.start(ROBOT.q_home)
    cmds, per_step = [], []
    while not (cmds and cmds[-1].done):
        n0 = len(calls)
        cmds.append(runner.step())
        per_step.append(len(calls) - n0)
    assert cmds[-1].stop_reason is None
    assert max(per_step) <= 3 + 2            # the plan's share plus the cycle's own IK
    waiting = [c for c in cmds if c.segment == "planning"]
    assert len(waiting) > 40 and all(np.all(c.qd == 0) for c in waiting)
    # the same motion, only later: the weld line's commands are those of the unbounded run
    a = [c.q for c in plain if c.line == first + 2 and c.segment == "line"]
    b = [c.q for c in cmds if c.line == first + 2 and c.segment == "line"]
    assert len(a) == len(b) and np.allclose(a, b, atol=1e-12)


def _drift(speed, direction):
    """A correction that starts moving at `speed` (m/s) 20 mm into the weld and keeps going."""
    t0 = []
    d = np.asarray(direction, float) / np.linalg.norm(direction)

    def correction(t, prev):
        if prev.kind == "MOVL" and prev.arc_on and prev.s > 0.02:
            t0.append(t)
            return speed * (t - t0[0]) * d, speed * d
        return np.zeros(3), np.zeros(3)
    return correction


def test_correction_driving_into_a_singularity_ends_in_a_joint_brake():
    program, first = make(WELD)
    runner, cmds = run(program, correction=_drift(0.3, [1, 0, 0]))
    reason = cmds[-1].stop_reason
    assert reason.startswith(f"MOVL line {first + 2} at ") and " speed " in reason and " over its limit " in reason
    assert any(e.text.startswith("braking in joint space: ") for e in runner.events)
    k = next(i for i, c in enumerate(cmds) if c.stopping)
    _check_stop_at_rest_within_limits(cmds, k)


def test_optional_acceleration_check_stops_at_the_first_violation():
    program, first = make(WELD)
    runner, cmds = run(program, RunnerOptions(accel_check=1.0), correction=_drift(0.2, [0, -1, 0]))
    reason = cmds[-1].stop_reason
    assert reason.startswith(f"MOVL line {first + 2} at 20.0 mm: J") and " acceleration " in reason
    assert " over 1 × its limit " in reason
    Q = np.array([c.q for c in cmds])
    qdd = np.diff(np.vstack([ROBOT.q_home, ROBOT.q_home, Q]), 2, axis=0) / DT ** 2
    assert np.all(np.abs(qdd) <= ROBOT.a_max * (1 + 1e-6))      # never commanded beyond the joint limits
    k = next(i for i, c in enumerate(cmds) if c.stopping)
    _check_stop_at_rest_within_limits(cmds, k)


def test_tool_change_moves_the_tcp_the_program_names():
    body = """\
  - MOVJ: {pose: {xyz: [1100, -150, 450], rpy: [180, -25, 180]}}
  - TOOL: long
  - MOVL: {pose: {xyz: [1100, -150, 450], rpy: [180, -25, 180]}, speed: 50}
  - MOVL: {pose: {xyz: [1150, -100, 450], rpy: [180, -25, 180]}, speed: 50}
"""
    text = (HEAD % "" ).replace("instructions:\n", "tools:\n  a: {xyz: [56.2, 0, 389.0], rpy: [0, 22, 0]}\n"
                                 "  long: {xyz: [56.2, 0, 489.0], rpy: [0, 22, 0]}\ntool: a\ninstructions:\n")
    program = parse_program(text + body, "t.yaml")
    runner, cmds = run(program)
    assert cmds[-1].stop_reason is None
    long_kin = ROBOT.with_tool(robots.Pose.from_xyz_rpy([0.0562, 0, 0.489], np.radians([0, 22, 0]))).kinematics()
    # after the change the same joints put the longer tool's TCP 100 mm further along the torch: the
    # first MOVL goes back to the programmed point with the new TCP, the second on from there
    ends = [c for c in cmds if c.kind == "MOVL"]
    assert np.allclose(long_kin.fk(ends[-1].q).p, [1.15, -0.10, 0.45], atol=1e-9)
    assert np.allclose(ends[-1].pose.p, [1.15, -0.10, 0.45], atol=1e-9)
    first_movl = [c for c in cmds if c.kind == "MOVL" and c.line == ends[0].line]
    assert np.allclose(long_kin.fk(first_movl[-1].q).p, [1.10, -0.15, 0.45], atol=1e-9)
    assert np.linalg.norm(KIN.fk(first_movl[-1].q).p - [1.10, -0.15, 0.45]) > 0.09


def test_movl_to_where_the_tcp_is_does_nothing():
    body = """\
  - MOVJ: {pose: {xyz: [1100, -150, 450], rpy: [180, -25, 180]}}
  - MOVL: {pose: {xyz: [1100, -150, 450], rpy: [180, -25, 180]}, speed: 50}
"""
    program, first = make(body)
    runner, cmds = run(program)
    assert cmds[-1].stop_reason is None and not any(c.kind == "MOVL" for c in cmds)
    assert [e.text for e in runner.events] == [f"MOVL line {first + 1}: already at its target"]
