"""weld6 kinematics: URDF (pinocchio) against the OPW equations, IK branches and limits, Jacobian, singularities."""
import math

import numpy as np
import pinocchio as pin
import pytest

import robots
from robots import opw

DEG = math.pi / 180.0


@pytest.fixture(scope="module")
def robot():
    return robots.load("weld6")


@pytest.fixture()
def kin(robot):
    return robot.kinematics()


def random_q(robot, n, seed, margin=0.0):
    rng = np.random.default_rng(seed)
    span = robot.q_max - robot.q_min
    return rng.uniform(robot.q_min + margin * span, robot.q_max - margin * span, size=(n, robot.n))


def clear_of_singularities(kin, q, limit=0.05):
    s = kin.singularity(q)
    return s.wrist > limit and s.elbow > limit and s.shoulder > limit


def test_urdf_fk_equals_opw_fk(robot, kin):
    for q in random_q(robot, 300, seed=1):
        urdf = kin.fk_flange(q)
        ref = opw.forward(robot.opw, q)
        assert np.max(np.abs(urdf.p - ref.p)) < 1e-12
        assert np.max(np.abs(urdf.R - ref.R)) < 1e-12


def test_tcp_is_flange_times_tool(robot, kin):
    for q in random_q(robot, 20, seed=2):
        expect = kin.fk_flange(q) * robot.tool
        assert kin.fk(q).isclose(expect, 1e-12, 1e-12)


def test_ik_of_fk_returns_q(robot, kin):
    checked = 0
    for q in random_q(robot, 400, seed=3):
        if not clear_of_singularities(kin, q):
            continue
        checked += 1
        pose = kin.fk(q)
        assert np.max(np.abs(kin.ik(pose, q) - q)) < 1e-9
        # seeded a little off, the nearest branch is still q's own
        nudged = q + np.random.default_rng(checked).normal(0.0, 0.05, robot.n)
        assert np.max(np.abs(kin.ik(pose, nudged) - q)) < 1e-9
    assert checked > 250


def test_ik_picks_the_branch_nearest_q_near(robot, kin):
    q = np.array([-0.13, -1.10, 1.65, -2.0, -0.8, 0.12])
    pose = kin.fk(q)
    for branch in kin.ik_all(pose, q):
        seed = branch + 0.02
        got = kin.ik(pose, seed)
        assert np.max(np.abs(got - branch)) < 1e-9


def test_all_eight_branches_where_they_exist(robot, kin):
    q = np.array([-0.13, -1.10, 1.65, -2.0, -0.8, 0.12])
    pose = kin.fk(q)
    sols = kin.ik_all(pose, q)
    assert len(sols) == 8
    for s in sols:
        assert robot.within_limits(s)
        assert kin.fk(s).isclose(pose, 1e-9, 1e-9)
    # pairwise distinct, and q itself among them
    for i in range(8):
        for j in range(i + 1, 8):
            assert np.max(np.abs(sols[i] - sols[j])) > 1e-3
    assert min(np.max(np.abs(s - q)) for s in sols) < 1e-9


def test_ik_all_keeps_exactly_the_branches_within_limits(robot, kin):
    tcp_inv = robot.tool.inverse()
    for q in random_q(robot, 60, seed=4):
        if not clear_of_singularities(kin, q):
            continue
        pose = kin.fk(q)
        raw, reachable, _ = opw.inverse(robot.opw, pose * tcp_inv)
        expected = 0
        for row in raw[reachable]:
            # each joint: is some 2π-equivalent inside its range?
            ok = all(any(robot.q_min[j] - 1e-9 <= row[j] + k * 2 * math.pi <= robot.q_max[j] + 1e-9
                         for k in (-2, -1, 0, 1, 2)) for j in range(robot.n))
            expected += ok
            assert kin.fk_flange(row).isclose(pose * tcp_inv, 1e-9, 1e-9)   # every raw branch is a solution
        assert reachable.sum() in (4, 8)   # the back (over the top) pair may be out of reach
        assert len(kin.ik_all(pose, q)) == expected


def test_joint_beyond_a_full_turn_wraps_to_the_nearest_equivalent(robot, kin):
    # T turns ±210°: 200° and −160° are the same flange; the one nearest q_near wins
    q = np.array([0.3, 0.2, 0.1, 0.4, -1.0, 200 * DEG])
    pose = kin.fk(q)
    near_plus = q.copy()
    near_plus[5] = 190 * DEG
    near_minus = q.copy()
    near_minus[5] = -170 * DEG
    assert kin.ik(pose, near_plus)[5] == pytest.approx(200 * DEG, abs=1e-9)
    assert kin.ik(pose, near_minus)[5] == pytest.approx(-160 * DEG, abs=1e-9)


def test_unreachable_pose_raises(robot, kin):
    far = robots.Pose.from_xyz_rpy([3.0, 0.0, 1.0], [0.0, math.pi, 0.0])
    with pytest.raises(robots.IKError) as err:
        kin.ik(far, robot.q_home)
    msg = str(err.value)
    assert msg.startswith("unreachable: ") and "\n" not in msg
    with pytest.raises(robots.IKError, match="^unreachable: "):
        kin.ik_all(far)


def test_pose_reachable_only_outside_limits_raises(robot, kin):
    # U at −95° (limit −86°): every branch of this pose breaks a limit
    q = np.radians([0.0, 0.0, -95.0, 0.0, -90.0, 0.0])
    pose = kin.fk(q)
    assert kin.ik_all(pose) == []
    with pytest.raises(robots.IKError) as err:
        kin.ik(pose, robot.q_home)
    msg = str(err.value)
    assert msg.startswith("outside joint limits: J3 (joint_3_u) would need -95.0°")
    assert "\n" not in msg


def test_singularity_measures_match_opw_angles(robot, kin):
    # the general measures (from the joint axes pinocchio places) against the OPW angles
    par = robot.opw
    for q in random_q(robot, 50, seed=5):
        t = par.to_opw(q)
        s = kin.singularity_from_axes(q)
        fast = kin.singularity(q)
        assert (fast.wrist, fast.elbow, fast.shoulder) == pytest.approx((s.wrist, s.elbow, s.shoulder), abs=1e-12)
        assert s.wrist == pytest.approx(abs(math.sin(t[4])), abs=1e-12)
        assert s.elbow == pytest.approx(abs(math.sin(t[2] + math.atan2(par.a2, par.c3))), abs=1e-12)
        c = opw.wrist_centre(par, q)
        assert s.shoulder == pytest.approx(math.hypot(c[0], c[1]), abs=1e-12)


def test_wrist_singularity_at_q5_zero(robot, kin):
    q = np.array([0.2, 0.3, 0.4, 0.7, 0.0, -0.5])
    s = kin.singularity(q)
    assert s.wrist < 1e-12
    assert s.near_wrist() and "wrist" in s.near() and not s.near_elbow() and not s.near_shoulder()
    off = q.copy()
    off[4] = 0.3
    assert kin.singularity(off).wrist == pytest.approx(math.sin(0.3), abs=1e-12)
    assert not kin.singularity(off).near()
    # at the singularity only q4 + q6 is fixed: IK keeps q4 where the robot is and still hits the pose
    pose = kin.fk(q)
    seed = q.copy()
    seed[3] = 0.5
    sol = kin.ik(pose, seed)
    assert sol[3] == pytest.approx(0.5, abs=1e-9)
    assert kin.fk(sol).isclose(pose, 1e-9, 1e-9)
    with pytest.raises(robots.SingularityError, match="^singular: wrist"):
        kin.joint_velocity(q, np.array([0.1, 0.0, 0.0, 0.0, 0.0, 0.0]))


def test_shoulder_singularity_keeps_q1(robot, kin):
    # wrist centre on the J1 axis: q1 is free, IK keeps the robot's q1 and still reaches the pose
    par = robot.opw

    def x_centre(q3):
        return opw.wrist_centre(par, [0.0, -0.5, q3, 0.0, -0.5, 0.0])[0]

    a, b = 0.0, 1.5
    assert x_centre(a) * x_centre(b) < 0.0
    for _ in range(80):   # bisection for the U angle that puts the centre on the axis
        m = 0.5 * (a + b)
        a, b = (a, m) if x_centre(a) * x_centre(m) <= 0.0 else (m, b)
    q = np.array([0.3, -0.5, a, 0.4, -0.5, 0.2])
    assert kin.singularity(q).shoulder < 1e-12 and kin.singularity(q).near() == ("shoulder",)
    pose = kin.fk(q)
    seed = q.copy()
    seed[0] = 0.7
    sol = kin.ik(pose, seed)
    assert sol[0] == pytest.approx(0.7, abs=1e-12)
    assert kin.fk(sol).isclose(pose, 1e-9, 1e-9)


def test_jacobian_matches_finite_differences(robot, kin):
    h = 1e-6
    for q in random_q(robot, 10, seed=6):
        J = kin.jacobian(q)
        R0 = kin.fk(q).R
        for j in range(robot.n):
            dq = np.zeros(robot.n)
            dq[j] = h
            plus, minus = kin.fk(q + dq), kin.fk(q - dq)
            v = (plus.p - minus.p) / (2 * h)
            w = (pin.log3(plus.R @ R0.T) - pin.log3(minus.R @ R0.T)) / (2 * h)   # world axes
            assert np.max(np.abs(J[:3, j] - v)) < 1e-7
            assert np.max(np.abs(J[3:, j] - w)) < 1e-7


def test_joint_velocity_solves_the_twist(robot, kin):
    for q in random_q(robot, 20, seed=7):
        if not clear_of_singularities(kin, q):
            continue
        twist = np.array([0.01, -0.02, 0.005, 0.02, 0.0, -0.01])
        qd = kin.joint_velocity(q, twist)
        assert np.max(np.abs(kin.jacobian(q) @ qd - twist)) < 1e-10


def test_dls_converges_and_is_bounded(robot, kin):
    q = np.array([0.4, 0.5, 0.3, -0.6, -1.1, 0.9])
    pose = kin.fk(q)
    got = kin.ik_dls(pose, q + 0.05, tol=1e-10, max_iter=50)
    assert kin.fk(got).isclose(pose, 1e-9, 1e-9)
    assert np.max(np.abs(got - q)) < 1e-8
    with pytest.raises(robots.IKError, match="^did not converge: "):
        kin.ik_dls(pose, q + 0.5, tol=1e-12, max_iter=1)


def test_pose_algebra():
    a = robots.Pose.from_xyz_rpy([0.1, -0.2, 0.3], [0.3, -0.4, 2.0])
    b = robots.Pose.from_xyz_rpy([1.0, 0.5, -0.2], [-1.0, 0.2, -0.5])
    assert np.allclose(a.rpy(), [0.3, -0.4, 2.0], atol=1e-12)
    assert (a * a.inverse()).isclose(robots.Pose.identity(), 1e-12, 1e-12)
    assert np.allclose((a * b).matrix, a.matrix @ b.matrix, atol=1e-12)
    assert robots.Pose.exp(a.log()).isclose(a, 1e-12, 1e-12)
    assert a.interpolate(b, 0.0).isclose(a, 1e-12, 1e-12) and a.interpolate(b, 1.0).isclose(b, 1e-12, 1e-12)
    mid = a.interpolate(b, 0.5)
    _, full = a.distance(b)
    assert a.distance(mid)[1] == pytest.approx(full / 2, abs=1e-12)
    assert np.allclose(mid.p, (a.p + b.p) / 2)
    import copy
    import pickle
    assert pickle.loads(pickle.dumps(a)).isclose(a, 0.0, 0.0) and copy.deepcopy(b).isclose(b, 0.0, 0.0)
    with pytest.raises(AttributeError):
        a.p = np.zeros(3)
    with pytest.raises(robots.RobotError, match="not a rotation matrix"):
        robots.Pose([0, 0, 0], np.diag([1.0, 1.0, -1.0]))


def test_fk_many_is_fk_of_each(robot, kin):
    qs = random_q(robot, 20, seed=7)
    p, R = kin.fk_many(qs)
    for k, q in enumerate(qs):
        pose = kin.fk(q)
        assert np.array_equal(p[k], pose.p) and np.array_equal(R[k], pose.R)
