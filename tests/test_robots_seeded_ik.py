"""The seeded IK (one OPW branch, full search as fallback) against the full nearest-branch search.

The reference is Kinematics.ik(..., search_all=True): all eight branches, the nearest within the limits. The
seeded path must give the same floats (or the same IKError) everywhere: clear of singularities, at and near the
wrist, elbow and shoulder singularities, on branch changes and across joint wraps. branch_of's margin is checked
on its own, on weld6 and on made-up geometries with a lateral offset and other joint maps.
"""
import math

import numpy as np
import pytest

import robots
from robots import opw

DEG = math.pi / 180.0
ROBOT = robots.load("weld6")
PAR = ROBOT.opw


@pytest.fixture()
def kin():
    return ROBOT.kinematics()


def solve(kin, pose, seed, search_all, polish=True):
    """ik's answer, or the IKError's message."""
    try:
        return kin.ik(pose, seed, polish=polish, search_all=search_all)
    except robots.IKError as e:
        return f"IKError: {e}"


def assert_same(kin, pose, seed, polish=True):
    fast = solve(kin, pose, seed, False, polish)
    full = solve(kin, pose, seed, True, polish)
    if isinstance(full, str) or isinstance(fast, str):
        assert fast == full
    else:
        assert np.array_equal(fast, full), (seed, fast, full)
    return full


def inside(q):
    return np.clip(q, ROBOT.q_min, ROBOT.q_max)


def q_of_theta3(theta3):
    """Robot q3 for an OPW θ3 (θ = sign·q + offset)."""
    return (theta3 - PAR.offsets[2]) * PAR.signs[2]


class CountFullSearches:
    """Counts the calls of opw.inverse_rp, the eight-branch search (the fallback of the seeded path)."""

    def __init__(self, monkeypatch):
        self.calls = 0
        real = opw.inverse_rp

        def counted(*args, **kwargs):
            self.calls += 1
            return real(*args, **kwargs)
        monkeypatch.setattr(opw, "inverse_rp", counted)


def test_random_postures_and_seeds_give_the_full_search_answer(kin):
    rng = np.random.default_rng(11)
    errors = 0
    for i in range(1500):
        q = rng.uniform(ROBOT.q_min, ROBOT.q_max)
        pose = kin.fk(q)
        # a cycle's step, a big jump (other branches nearer), and a seed from anywhere in the range
        for seed in (q + rng.normal(0.0, 0.003, ROBOT.n), q + rng.normal(0.0, 0.6, ROBOT.n),
                     rng.uniform(ROBOT.q_min, ROBOT.q_max)):
            errors += isinstance(assert_same(kin, pose, seed, polish=(i % 2 == 0)), str)
    assert errors < 200      # most poses reached: the comparison is mostly between solutions


def test_clear_of_singularities_only_one_branch_is_solved(kin, monkeypatch):
    count = CountFullSearches(monkeypatch)
    rng = np.random.default_rng(12)
    checked = 0
    for q in rng.uniform(ROBOT.q_min + 0.1, ROBOT.q_max - 0.1, size=(400, ROBOT.n)):
        s = kin.singularity(q)
        if min(s.wrist, s.elbow, s.shoulder) < 0.1:
            continue
        checked += 1
        seed = q + rng.normal(0.0, 0.002, ROBOT.n)
        got = kin.ik(kin.fk(q), seed)
        assert np.max(np.abs(got - q)) < 1e-9
    assert checked > 150
    assert count.calls == 0
    # and on a singularity it does search all eight, and still agrees with the reference
    q = np.array([0.2, 0.3, 0.4, 0.7, 0.0, -0.5])
    assert_same(kin, kin.fk(q), q)
    assert count.calls >= 2


@pytest.mark.parametrize("q5", [0.0, 1e-12, -1e-12, 1e-9, -1e-9, 1e-7, 1e-6, -1e-6, 1e-5, 3e-4, -3e-4, 0.01, -0.01])
def test_near_the_wrist_singularity(kin, q5):
    rng = np.random.default_rng(int(abs(q5) * 1e12) % 1000 + 13)
    for _ in range(40):
        q = inside(rng.uniform(ROBOT.q_min + 0.2, ROBOT.q_max - 0.2))
        q[4] = q5
        pose = kin.fk(q)
        for d5 in (0.0, 2e-6, -2e-6, 1e-3, -1e-3, 0.02, -0.02):   # seeds on both sides of q5 = 0
            seed = q + rng.normal(0.0, 0.002, ROBOT.n)
            seed[4] = q5 + d5
            assert_same(kin, pose, seed)


def test_near_the_elbow_singularity(kin):
    q3_stretched = q_of_theta3(-PAR.psi3)        # θ3 + ψ3 = 0: the arm stretched
    assert ROBOT.q_min[2] < q3_stretched < ROBOT.q_max[2]
    rng = np.random.default_rng(14)
    for dq3 in (0.0, 1e-9, -1e-9, 1e-6, -1e-6, 1e-4, -1e-4, 0.003, -0.003, 0.05, -0.05):
        for _ in range(25):
            q = rng.uniform(ROBOT.q_min + 0.2, ROBOT.q_max - 0.2)
            q[2] = q3_stretched + dq3
            if not ROBOT.within_limits(q):
                continue
            pose = kin.fk(q)
            for d in (0.0, 1e-6, -1e-6, 2e-3, -2e-3, 0.03, -0.03):
                seed = q + rng.normal(0.0, 0.001, ROBOT.n)
                seed[2] = q[2] + d
                assert_same(kin, pose, seed)


def shoulder_singular_q3(q2):
    """q3 that puts the wrist centre on the J1 axis for this q2 (bisection on x1 = 0)."""
    def x1(q3):
        return opw.wrist_centre(PAR, [0.0, q2, q3, 0.0, -0.5, 0.0])[0]
    a, b = 0.0, 1.5
    assert x1(a) * x1(b) < 0.0
    for _ in range(80):
        m = 0.5 * (a + b)
        a, b = (a, m) if x1(a) * x1(m) <= 0.0 else (m, b)
    return a


def test_near_the_shoulder_singularity(kin):
    rng = np.random.default_rng(15)
    for q2 in (-0.5, -0.3):
        q3 = shoulder_singular_q3(q2)
        for dq3 in (0.0, 1e-10, -1e-10, 1e-7, -1e-7, 1e-4, -1e-4, 0.002, -0.002, 0.05, -0.05):
            for _ in range(20):
                q = rng.uniform(ROBOT.q_min + 0.3, ROBOT.q_max - 0.3)
                q[1], q[2] = q2, q3 + dq3
                pose = kin.fk(q)
                for d1 in (0.0, 0.5, -0.5, math.pi - 0.1):   # J1 seeds anywhere: near the axis it is almost free
                    seed = q + rng.normal(0.0, 0.001, ROBOT.n)
                    seed[0] = np.clip(q[0] + d1, ROBOT.q_min[0], ROBOT.q_max[0])
                    assert_same(kin, pose, seed)


def test_across_joint_wraps(kin):
    rng = np.random.default_rng(16)
    for _ in range(300):
        q = rng.uniform(ROBOT.q_min + 0.2, ROBOT.q_max - 0.2)
        # J1 at ±180° (both ends of its range are the same angle), J6 where two turns are inside (±150..210°),
        # J4 near its ends
        q[0] = rng.choice([-1.0, 1.0]) * (math.pi - rng.uniform(0.0, 0.01))
        q[5] = rng.choice([-1.0, 1.0]) * rng.uniform(150.0, 210.0) * DEG
        q[3] = rng.choice([-1.0, 1.0]) * rng.uniform(140.0, 150.0) * DEG
        pose = kin.fk(q)
        for seed6 in (q[5], q[5] - math.copysign(2.0 * math.pi, q[5]), -q[5], q[5] + 0.01):
            seed = q + rng.normal(0.0, 0.003, ROBOT.n)
            seed[0] = -q[0] if rng.uniform() < 0.5 else q[0]
            seed[5] = seed6
            assert_same(kin, pose, seed)


def test_a_walk_through_the_singularities_agrees_step_by_step(kin):
    # a cycle-like walk: each pose a small step on, seeded with the previous answer, passing q5 = 0, the
    # stretched elbow and J6 through ±180°
    q3s = q_of_theta3(-PAR.psi3)
    a = np.array([0.4, 0.2, q3s - 0.05, 0.6, -0.04, 170 * DEG])
    b = np.array([0.5, 0.25, q3s + 0.05, 0.7, 0.04, 190 * DEG])
    seed = a.copy()
    for lam in np.linspace(0.0, 1.0, 801):
        pose = kin.fk(a + lam * (b - a))
        got = assert_same(kin, pose, seed)
        if not isinstance(got, str):
            seed = got


def random_geometry(rng):
    """A made-up ortho-parallel arm: lateral offset b, elbow offset a2 of either sign, its own joint map."""
    return opw.OpwParameters(a1=rng.uniform(0.0, 0.4), a2=rng.uniform(-0.3, 0.3), b=rng.uniform(-0.2, 0.2),
                             c1=rng.uniform(0.3, 0.7), c2=rng.uniform(0.5, 1.2), c3=rng.uniform(0.5, 1.3),
                             c4=rng.uniform(0.05, 0.2), signs=tuple(rng.choice([-1.0, 1.0], 6)),
                             offsets=tuple(rng.uniform(-math.pi, math.pi, 6)))


def wrapped_distance(a, b):
    d = (np.asarray(a) - np.asarray(b) + math.pi) % (2.0 * math.pi) - math.pi
    return float(np.linalg.norm(d))


@pytest.mark.parametrize("geometry", ["weld6", 0, 1, 2, 3])
def test_branch_margin_is_a_lower_bound_on_every_other_branch(geometry):
    rng = np.random.default_rng(17 if geometry == "weld6" else 100 + geometry)
    par = PAR if geometry == "weld6" else random_geometry(rng)
    rows_checked = 0
    for i in range(400):
        q = rng.uniform(-math.pi, math.pi, 6)
        if i % 4 == 1:      # near the wrist singularity
            q[4] = (par.offsets[4] * -1.0 + rng.normal(0.0, 1e-3)) * par.signs[4]
        flange = opw.forward(par, q)
        q_all, reachable, _ = opw.inverse_rp(par, flange.R, flange.p, par.to_opw(q))
        branch, margin = opw.branch_of(par, par.to_opw_list(q.tolist()))
        assert margin >= 0.0
        if margin > 1e-6:
            # the posture is its own branch's solution
            assert reachable[branch] and wrapped_distance(q_all[branch], q) < 1e-7
        for r in np.flatnonzero(reachable):
            if r != branch:
                rows_checked += 1
                assert wrapped_distance(q_all[r], q) >= margin - 1e-9
    assert rows_checked > 1000


def test_inverse_branch_is_that_row_of_inverse_rp():
    rng = np.random.default_rng(18)
    for par in (PAR, random_geometry(rng), random_geometry(rng)):
        for _ in range(200):
            q = rng.uniform(-math.pi, math.pi, 6)
            flange = opw.forward(par, q)
            hint = par.to_opw(rng.uniform(-math.pi, math.pi, 6))
            q_all, reachable, _ = opw.inverse_rp(par, flange.R, flange.p, hint)
            for b in range(8):
                row = opw.inverse_branch(par, flange.R.tolist(), flange.p.tolist(), hint.tolist(), b)
                if reachable[b]:
                    assert row == q_all[b].tolist()
                else:
                    assert row is None


def test_trusted_pose_keeps_the_arrays_and_freezes_them():
    p, R = np.array([0.1, 0.2, 0.3]), np.eye(3)
    pose = robots.Pose.trusted(p, R)
    assert pose.p is p and pose.R is R
    with pytest.raises(ValueError):
        p[0] = 1.0
    with pytest.raises(AttributeError):
        pose.p = np.zeros(3)
    assert pose.isclose(robots.Pose(p, R), 0.0, 0.0)


def test_fk_jacobian_is_fk_and_jacobian(kin):
    rng = np.random.default_rng(19)
    for q in rng.uniform(ROBOT.q_min, ROBOT.q_max, size=(30, ROBOT.n)):
        kin.fk(rng.uniform(ROBOT.q_min, ROBOT.q_max))        # the workspace holds another posture before
        pose, J = kin.fk_jacobian(q)
        assert np.array_equal(pose.p, kin.fk(q).p) and np.array_equal(pose.R, kin.fk(q).R)
        assert np.array_equal(J, kin.jacobian(q))


def test_ik_jacobian_is_ik_and_the_jacobian_at_its_answer(kin, monkeypatch):
    rng = np.random.default_rng(20)
    cases = []
    for i in range(200):
        q = rng.uniform(ROBOT.q_min, ROBOT.q_max)
        if i % 4 == 0:
            q[4] = rng.normal(0.0, 1e-9)          # at the wrist singularity
        cases.append((kin.fk(q), q + rng.normal(0.0, 0.01, ROBOT.n)))

    def check_all():
        solved = 0
        for pose, seed in cases:
            want = solve(kin, pose, seed, False)
            try:
                got, J = kin.ik_jacobian(pose, seed)
            except robots.IKError as e:
                assert want == f"IKError: {e}"
                continue
            solved += 1
            assert np.array_equal(got, want)
            assert np.array_equal(J, kin.jacobian(got))
        assert solved > 150

    check_all()
    # the branch where the analytic answer needs the DLS polish: every residual check made to fail
    polished = []

    def never_ok(*args):
        polished.append(1)
        return False
    monkeypatch.setattr(type(kin), "_placement_ok", staticmethod(never_ok))
    check_all()
    assert len(polished) > 300
