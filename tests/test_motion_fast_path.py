"""The per-cycle fast paths of the motion code give what the plain formulas give.

Path.state() (floats) against derivs/rotation/rot_rates combined with numpy as the runner used to; the
runner's scalar joint checks against the same checks written with numpy; the command built without the
dataclass __init__ has every field and stays frozen.
"""
import dataclasses
import math

import numpy as np
import pytest

import robots
from gateway.motion import parse_program, so3
from gateway.motion.paths import ArcPath, BlendPath, LinePath, SubPath
from gateway.motion import runner as runner_module
from gateway.motion.runner import CycleCommand, MotionRunner, RunnerOptions

ROBOT = robots.load("weld6")


def reference_state(path, s, sd, sdd):
    p, dp, ddp = path.derivs(s)
    w1, w2 = path.rot_rates(s)
    return (p, path.rotation(s), dp * sd, w1 * sd, dp * sdd + ddp * (sd * sd), w1 * sdd + w2 * (sd * sd))


def paths():
    R0 = so3.rpy_to_matrix([math.pi, -0.4, 0.1])
    R1 = so3.rpy_to_matrix([math.pi - 0.3, -0.2, 0.6])
    p0, p1 = np.array([1.1, -0.15, 0.405]), np.array([1.2, 0.05, 0.43])
    line = LinePath(p0, R0, p1, R1)
    arc = ArcPath(p0, np.array([1.13, -0.1, 0.405]), np.array([1.14, -0.05, 0.405]), R0, R1)
    u1 = (p1 - p0) / np.linalg.norm(p1 - p0)
    u2 = np.array([0.0, 1.0, 0.0])
    W = so3.log3(R0.T @ R1)
    blend = BlendPath(p1, u1, u2, 0.01, R1, -0.05 * W, 0.4 * W, 0.05 * W, 0.4 * W)
    return {
        "line": line,
        "line without rotation": LinePath(p0, R0, p1, R0),
        "line by angle": LinePath(p0, R0, p0 + 1e-4, R1, by_angle=True),
        "arc": arc,
        "arc without rotation": ArcPath(p0, np.array([1.13, -0.1, 0.405]), np.array([1.14, -0.05, 0.405]), R0, R0),
        "blend": blend,
        "blend without rotation": BlendPath(p1, u1, u2, 0.01, R1, np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3)),
        "sub-path of a line": SubPath(line, 0.01, line.S - 0.02),
        "sub-path of an arc": SubPath(arc, 0.005, arc.S),
    }


@pytest.mark.parametrize("name", list(paths()))
def test_state_is_the_derivatives_combined(name):
    path = paths()[name]
    rng = np.random.default_rng(len(name))
    for s in np.concatenate([[0.0, path.S], rng.uniform(0.0, path.S, 40)]):
        sd, sdd = rng.uniform(0.0, 0.3), rng.uniform(-2.0, 2.0)
        got = path.state(float(s), sd, sdd)
        want = reference_state(path, float(s), sd, sdd)
        for g, w in zip(got, want):
            # the same floats: only the sign of a zero may differ where a vanishing term was dropped
            assert np.array_equal(np.asarray(g, dtype=float), w), (name, s, g, w)
        assert isinstance(got[1], np.ndarray) and got[1].shape == (3, 3)
        assert all(isinstance(x, list) and len(x) == 3 for i, x in enumerate(got) if i != 1)


@pytest.mark.parametrize("name", list(paths()))
def test_state_rotation_is_a_fresh_array(name):
    path = paths()[name]
    a = path.state(0.0, 0.1, 0.0)[1]
    before = np.array(path.rotation(0.0))
    a[:] = 0.0                          # a pose may own it (and freeze it): the path must not share it
    assert np.array_equal(path.rotation(0.0), before)


PROGRAM = """\
program: t
robot: weld6
defaults:
  linear: {velocity: 250, acceleration: 2000, jerk: 20000}
  angular: {velocity: 90, acceleration: 360, jerk: 3600}
  joint_speed: 50
instructions:
  - MOVJ: {joints: [0, 10, 0, 0, -80, 0]}
  - MOVL: {pose: {xyz: [1100, -150, 500], rpy: [180, -25, 180]}, speed: 100}
"""


def reference_check(q, q1, q2, dt, speed_tolerance, accel_check):
    """The joint checks with numpy (argmax: the first of equals), as the runner wrote them before."""
    past = np.maximum(ROBOT.q_min - q, q - ROBOT.q_max)
    j = int(np.argmax(past))
    if past[j] > 1e-9:
        return (f"J{j + 1} command {math.degrees(q[j]):.2f}° outside its range "
                f"{math.degrees(ROBOT.q_min[j]):.1f}°..{math.degrees(ROBOT.q_max[j]):.1f}°")
    speed = np.abs(q - q1) / dt
    over = speed / ROBOT.v_max
    j = int(np.argmax(over))
    if over[j] > 1.0 + speed_tolerance:
        return f"J{j + 1} speed {math.degrees(speed[j]):.1f}°/s over its limit {math.degrees(ROBOT.v_max[j]):.1f}°/s"
    if accel_check is not None:
        acc = np.abs(q - 2.0 * q1 + q2) / dt ** 2
        over = acc / ROBOT.a_max
        j = int(np.argmax(over))
        if over[j] > accel_check * (1.0 + speed_tolerance):
            return (f"J{j + 1} acceleration {math.degrees(acc[j]):.0f}°/s² over {accel_check:g} × its limit "
                    f"{math.degrees(ROBOT.a_max[j]):.0f}°/s²")
    return None


@pytest.mark.parametrize("accel_check", [None, 1.0])
def test_joint_checks_name_the_joint_the_numpy_checks_name(accel_check):
    program = parse_program(PROGRAM, "t.yaml")
    runner = MotionRunner(ROBOT, program, 1e-3, RunnerOptions(accel_check=accel_check))
    runner.start(ROBOT.q_home)
    rng = np.random.default_rng(21)
    messages = set()
    for _ in range(3000):
        q2 = rng.uniform(ROBOT.q_min, ROBOT.q_max)
        q1 = np.clip(q2 + ROBOT.v_max * 1e-3 * rng.uniform(-1.0, 1.0, ROBOT.n), ROBOT.q_min, ROBOT.q_max)
        if rng.uniform() < 0.5:   # a step near the speed limit
            step = ROBOT.v_max * 1e-3 * rng.uniform(-1.2, 1.2, ROBOT.n) * (rng.uniform(size=ROBOT.n) < 0.3)
        else:                     # the previous step again, changed by about the acceleration limit
            step = (q1 - q2) + ROBOT.a_max * 1e-6 * rng.uniform(-1.2, 1.2, ROBOT.n)
        q = q1 + step
        if rng.uniform() < 0.2:   # past a range end
            j = rng.integers(ROBOT.n)
            q[j] = (ROBOT.q_max[j] if rng.uniform() < 0.5 else ROBOT.q_min[j]) + rng.normal(0.0, 1e-3)
        runner._q, runner._q_hist = q1, (q2, q2)
        got = runner._check_joints(q)
        assert got == reference_check(q, q1, q2, 1e-3, runner.options.speed_tolerance, accel_check)
        messages.add(got.split()[1] if got else None)
    assert {"command", "speed", None} <= messages
    assert ("acceleration" in messages) == (accel_check is not None)


def test_commands_have_every_field_and_stay_frozen():
    program = parse_program(PROGRAM, "t.yaml")
    runner = MotionRunner(ROBOT, program, 1e-3)
    runner.start(ROBOT.q_home)
    names = {f.name for f in dataclasses.fields(CycleCommand)}
    segments = set()
    while True:
        cmd = runner.step()
        assert set(vars(cmd)) == names
        segments.add(cmd.segment)
        if cmd.done:
            break
    assert {"joint", "line", ""} <= segments
    with pytest.raises(dataclasses.FrozenInstanceError):
        cmd.t = 0.0
    target = robots.Pose.from_xyz_rpy([1.1, -0.15, 0.5], np.radians([180, -25, 180]))
    assert cmd.stop_reason is None and cmd.pose.isclose(target, 1e-9, 1e-9)


def run_commands(program, solver=None, monkeypatch=None):
    if solver is not None:
        monkeypatch.setattr(runner_module, "_JacobianSolver", solver)
    runner = MotionRunner(ROBOT, program, 1e-3)
    runner.start(ROBOT.q_home)
    out = []
    while True:
        cmd = runner.step()
        out.append(cmd)
        if cmd.done:
            return out


def test_the_inverse_stand_in_solves_as_the_lu_does(monkeypatch):
    # where eigenpy is missing the runner inverts J with numpy: the same commands to rounding
    program = parse_program(PROGRAM, "t.yaml")
    lu = run_commands(program)
    inv = run_commands(program, runner_module._InverseSolver, monkeypatch)
    assert len(lu) == len(inv) and [c.segment for c in lu] == [c.segment for c in inv]
    for a, b in zip(lu, inv):
        assert np.array_equal(a.q, b.q)
        assert np.allclose(a.qd, b.qd, rtol=0.0, atol=1e-12) and np.allclose(a.qdd, b.qdd, rtol=0.0, atol=1e-9)


@pytest.mark.parametrize("solver", ["lu", "inverse"])
def test_an_exactly_singular_jacobian_falls_back_to_differences(solver, monkeypatch):
    import types
    program = parse_program(PROGRAM, "t.yaml")
    runner = MotionRunner(ROBOT, program, 1e-3)
    if solver == "inverse":
        monkeypatch.setattr(runner_module, "_JacobianSolver", runner_module._InverseSolver)
    runner.start(ROBOT.q_home)
    kin = runner._kin
    q0 = ROBOT.q_home + 0.01
    runner._q, runner._qd = q0, np.full(ROBOT.n, 0.5)
    pose = kin.fk(q0 + 1e-4)
    zero_jacobian = types.SimpleNamespace(ik_jacobian=lambda pose, q: (kin.ik(pose, q), np.zeros((6, 6))),
                                          jacobian=lambda q: np.zeros((6, 6)))
    runner._kin = zero_jacobian
    q, qd, qdd = runner._solve(pose, np.ones(6), [0.0] * 6)
    assert np.allclose(q, q0 + 1e-4, atol=1e-9)
    assert np.allclose(qd, (q - q0) / 1e-3) and np.allclose(qdd, (qd - 0.5) / 1e-3)


WELD = PROGRAM + """\
  - ARC_ON: {current: 180, voltage: 22.5, wire_feed: 8.0}
  - MOVL: {pose: {xyz: [1100, -120, 500], rpy: [180, -25, 180]}, speed: 15}
  - ARC_OFF
"""


def run_tracked(make_correction):
    """Run WELD feeding make_correction(k) -> correction on every cycle after one with the arc on."""
    runner = MotionRunner(ROBOT, parse_program(WELD, "t.yaml"), 1e-3)
    runner.start(ROBOT.q_home)
    cmds, prev = [], None
    for k in range(20000):
        prev = runner.step(make_correction(k) if prev is not None and prev.arc_on else None)
        cmds.append(prev)
        if prev.done:
            return runner, cmds
    raise AssertionError("the program did not finish")


def sine(k):
    t = k * 1e-3
    return [0.0, 1e-3 * math.sin(math.pi * t), 0.0], [0.0, 1e-3 * math.pi * math.cos(math.pi * t), 0.0]


def test_corrections_in_any_3_vector_form_give_the_same_commands():
    _, ref = run_tracked(lambda k: tuple(np.array(x) for x in sine(k)))
    assert sum(np.any(c.correction != 0.0) for c in ref) > 1000 and ref[-1].stop_reason is None
    forms = {
        "lists": sine,
        "tuples": lambda k: tuple(tuple(x) for x in sine(k)),
        "row vectors": lambda k: tuple(np.array([x]) for x in sine(k)),
        "column vectors": lambda k: tuple(np.array(x).reshape(3, 1) for x in sine(k)),
        "strided views": lambda k: tuple(np.array([x, x]).T[:, 0] for x in sine(k)),
    }
    for name, form in forms.items():
        _, got = run_tracked(form)
        assert len(got) == len(ref), name
        for a, b in zip(got, ref):
            assert np.array_equal(a.q, b.q) and np.array_equal(a.qdd, b.qdd)
            assert np.array_equal(a.correction, b.correction)


def test_a_correction_array_reused_by_the_caller_is_not_aliased():
    # the caller fills the same two arrays every cycle: the runner must have copied last cycle's values
    # (its acceleration feed-forward differentiates the correction velocity)
    offset, velocity = np.zeros(3), np.zeros(3)

    def reused(k):
        o, v = sine(k)
        offset[:], velocity[:] = o, v
        return offset, velocity
    _, got = run_tracked(reused)
    _, ref = run_tracked(lambda k: tuple(np.array(x) for x in sine(k)))
    assert len(got) == len(ref)
    assert all(np.array_equal(a.qdd, b.qdd) and np.array_equal(a.correction, b.correction) for a, b in zip(got, ref))


@pytest.mark.parametrize("bad, reason", [(([0.0, 0.001], [0.0, 0.0, 0.0]), "malformed correction"),
                                         (("abc", [0.0, 0.0, 0.0]), "malformed correction"),
                                         (([0.0, math.nan, 0.0], [0.0, 0.0, 0.0]), "non-finite correction"),
                                         (([0.0, 0.0, 0.0], [math.inf, 0.0, 0.0]), "non-finite correction")])
def test_a_bad_correction_is_a_controlled_stop(bad, reason):
    runner, cmds = run_tracked(lambda k: bad if k > 1500 else sine(k))
    assert cmds[-1].stop_reason is not None and reason in cmds[-1].stop_reason
    assert any("controlled stop" in e.text and reason in e.text for e in runner.events)
