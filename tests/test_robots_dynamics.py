"""weld6 dynamics: gravity against independent statics, posture and payload effects, loads() for the drives."""
import math
import xml.etree.ElementTree as ET

import numpy as np
import pytest

import robots

G = 9.81
DEG = math.pi / 180.0


@pytest.fixture(scope="module")
def robot():
    return robots.load("weld6")


def urdf_links(robot):
    """Per moving link (child of each joint): joint origin offset and mass/COM, read from the URDF text."""
    root = ET.parse(robot.source.parent / "weld6.urdf").getroot()
    links = {ln.get("name"): ln for ln in root.findall("link")}
    out = []
    for j in root.findall("joint"):
        if j.get("type") != "revolute":
            continue
        child = links[j.find("child").get("link")]
        inertial = child.find("inertial")
        out.append((np.array([float(v) for v in j.find("origin").get("xyz").split()]),
                    float(inertial.find("mass").get("value")),
                    np.array([float(v) for v in inertial.find("origin").get("xyz").split()])))
    return out


def test_gravity_at_zero_matches_hand_statics(robot):
    # at q = 0 every URDF frame is aligned with the base, so COMs are sums of offsets; the flange is Ry(90°)
    links = urdf_links(robot)
    origins = np.cumsum([o for o, _, _ in links], axis=0)          # joint origins in the base frame
    coms = [origins[i] + c for i, (_, _, c) in enumerate(links)]
    masses = [m for _, m, _ in links]
    flange = origins[5] + np.array([0.100, 0.0, 0.0])
    Ry90 = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])
    coms.append(flange + Ry90 @ robot.payload.com)
    masses.append(robot.payload.mass)
    x2, x3 = origins[1][0], origins[2][0]
    # holding torque about +y (J2) and −y (J3): gravity −m·g·ẑ at lever x − x_axis
    g2 = -G * sum(m * (c[0] - x2) for m, c in zip(masses[1:], coms[1:]))
    g3 = G * sum(m * (c[0] - x3) for m, c in zip(masses[2:], coms[2:]))
    g = robot.dynamics().gravity(np.zeros(6))
    assert g[1] == pytest.approx(g2, rel=1e-12)
    assert g[2] == pytest.approx(g3, rel=1e-12)
    assert g[0] == pytest.approx(0.0, abs=1e-9) and g[3] == pytest.approx(0.0, abs=1e-9)


def potential_energy(robot, q):
    import pinocchio as pin
    data = robot.model.createData()
    pin.forwardKinematics(robot.model, data, q)
    g = np.linalg.norm(robot.model.gravity.linear)
    return sum(robot.model.inertias[i].mass * g * data.oMi[i].act(robot.model.inertias[i].lever)[2]
               for i in range(1, robot.model.njoints))


def test_gravity_is_the_gradient_of_potential_energy(robot):
    dyn = robot.dynamics()
    h = 1e-6
    rng = np.random.default_rng(11)
    for q in rng.uniform(robot.q_min, robot.q_max, size=(10, 6)):
        fd = np.array([(potential_energy(robot, q + h * e) - potential_energy(robot, q - h * e)) / (2 * h)
                       for e in np.eye(6)])
        assert np.max(np.abs(dyn.gravity(q) - fd)) < 1e-5


def test_j2_holding_torque_depends_on_posture_and_payload(robot):
    kin, dyn = robot.kinematics(), robot.dynamics()
    par = robot.opw
    stretched = np.array([0.0, 90 * DEG, 90 * DEG + math.atan2(par.a2, par.c3), 0.0, 0.0, 0.0])
    assert kin.singularity(stretched).elbow < 1e-12                        # really stretched, horizontal
    folded = np.array([0.0, -30 * DEG, -80 * DEG, 0.0, -90 * DEG, 0.0])
    g_st, g_fo = dyn.gravity(stretched)[1], dyn.gravity(folded)[1]
    assert abs(g_st) > 3 * abs(g_fo)
    assert g_st < 0.0     # the stretched arm pulls forward (+L), so holding it takes negative torque

    # 10 kg at 0.1 m along the flange z: J2 must hold exactly m·g·lever more
    heavy = robot.with_payload(10.0, [0.0, 0.0, 0.1], np.diag([0.02, 0.02, 0.01]))
    for q in (stretched, folded, robot.q_home):
        x_load = kin.fk_flange(q).apply([0.0, 0.0, 0.1])[0]
        x_old = kin.fk_flange(q).apply(robot.payload.com)[0]
        x_j2 = robot.opw.a1 * math.cos(q[0])
        expect = -G * (10.0 * (x_load - x_j2) - robot.payload.mass * (x_old - x_j2))
        assert heavy.dynamics().gravity(q)[1] - dyn.gravity(q)[1] == pytest.approx(expect, rel=1e-9)
    assert robot.payload.mass == 3.5                                        # the original keeps its payload


def test_loads_are_rnea_without_own_inertia(robot):
    dyn = robot.dynamics()
    rng = np.random.default_rng(12)
    for _ in range(20):
        q = rng.uniform(robot.q_min, robot.q_max)
        v = rng.uniform(-robot.v_max, robot.v_max)
        a = rng.uniform(-robot.a_max, robot.a_max)
        M = dyn.mass_matrix(q)
        tau = dyn.rnea(q, v, a)
        load, m_diag = dyn.loads(q, v, a)
        assert np.allclose(m_diag, np.diag(M), rtol=0, atol=1e-12)
        assert np.allclose(load, tau - np.diag(M) * a, rtol=0, atol=1e-9)
        assert np.allclose(load, dyn.rnea(q, v, np.zeros(6)) + (M - np.diag(np.diag(M))) @ a, rtol=0, atol=1e-9)
        assert np.allclose(M, M.T) and np.all(np.linalg.eigvalsh(M) > 0)
        assert np.allclose(dyn.rnea(q, np.zeros(6), np.zeros(6)), dyn.gravity(q), atol=1e-9)


def test_drives_can_hold_and_accelerate_the_arm(robot):
    # the estimated drive data must be able to do what the published speed and estimated limits ask
    dyn = robot.dynamics()
    par = robot.opw
    stretched = np.array([0.0, 90 * DEG, 90 * DEG + math.atan2(par.a2, par.c3), 0.0, -90 * DEG, 0.0])
    for q in (robot.q_home, stretched):
        g, m = np.abs(dyn.gravity(q)), np.diag(dyn.mass_matrix(q))
        for j, d in enumerate(robot.drives):
            friction = d.friction.static * d.gear_ratio
            assert g[j] + m[j] * robot.a_max[j] + friction < d.peak_link_torque, robot.joint_names[j]
            assert g[j] < d.rated_link_torque, robot.joint_names[j]
