"""Robot descriptions: loading, caching, derived models, wire scaling (INTEGER32), drive-train consistency, and
clear one-line errors for broken files."""
import math
import shutil

import numpy as np
import pytest
import yaml

import robots
from robots.drivetrain import INT32_MAX

G = 9.81


@pytest.fixture(scope="module")
def robot():
    return robots.load("weld6")


def test_available_and_cached(robot):
    assert "weld6" in robots.available()
    assert robots.load("weld6") is robot
    assert robot.n == 6 and len(robot.joint_names) == 6 and len(robot.drives) == 6
    assert [d.joint for d in robot.drives] == list(robot.joint_names)
    for arr in (robot.q_min, robot.q_max, robot.v_max, robot.a_max, robot.j_max, robot.q_home):
        assert arr.shape == (6,)
        with pytest.raises(ValueError):
            arr[0] = 0.0          # the model is constant
    assert np.all(robot.q_min < robot.q_home) and np.all(robot.q_home < robot.q_max)


def test_unknown_robot_is_one_clear_line():
    with pytest.raises(robots.RobotError) as err:
        robots.load("weld99")
    msg = str(err.value)
    assert "weld99" in msg and "weld6" in msg and "\n" not in msg


def test_with_tool_and_payload_leave_the_original_alone(robot):
    kin = robot.kinematics()
    q = np.array([0.1, 0.2, 0.3, 0.4, -0.9, 0.6])
    before, g_before = kin.fk(q), robot.dynamics().gravity(q)
    straight = robots.Pose.from_xyz_rpy([0.0, 0.0, 0.45], [0.0, 0.0, 0.0])
    r2 = robot.with_tool(straight)
    assert r2.kinematics().fk(q).isclose(kin.fk_flange(q) * straight, 1e-12, 1e-12)
    r3 = robot.with_payload(8.0, [0.0, 0.0, 0.1], np.diag([0.05, 0.05, 0.01]))
    assert r3.payload.mass == 8.0 and r3.tool is robot.tool
    assert not np.allclose(r3.dynamics().gravity(q), g_before)
    assert kin.fk(q).isclose(before, 0.0, 0.0) and np.array_equal(robot.dynamics().gravity(q), g_before)
    assert robot.payload.mass == 3.5 and robot.tool is robots.load("weld6").tool
    with pytest.raises(robots.RobotError, match="payload"):
        robot.with_payload(-1.0, [0, 0, 0], np.eye(3) * 0.01)
    with pytest.raises(robots.RobotError, match="triangle"):
        robot.with_payload(1.0, [0, 0, 0], np.diag([0.01, 0.01, 0.05]))


def test_every_joint_range_fits_integer32(robot):
    for j, d in enumerate(robot.drives):
        per_rad = d.gear_ratio * d.encoder_increments / (2 * math.pi)
        for q in (robot.q_min[j], robot.q_max[j]):
            inc = (q / (2 * math.pi)) * d.gear_ratio * d.encoder_increments
            assert -INT32_MAX - 1 <= inc <= INT32_MAX
            assert d.to_increments(q) == round(q * per_rad)
            assert d.from_increments(d.to_increments(q)) == pytest.approx(q, abs=1.0 / per_rad)
        # velocities go on the wire as increments/s too
        assert d.motor.max_speed / (2 * math.pi) * d.encoder_increments <= INT32_MAX


def test_drive_trains_agree_with_the_published_limits(robot):
    for j, d in enumerate(robot.drives):
        m = d.motor
        # the published joint speed needs no more than the motor's maximum speed
        assert robot.v_max[j] * d.gear_ratio <= m.max_speed
        # and the back-EMF there stays below what the bus can drive
        assert m.back_emf_constant * robot.v_max[j] * d.gear_ratio < m.max_line_voltage
        # rms torque constant and line-line rms back-EMF constant describe the same machine
        assert m.torque_constant == pytest.approx(math.sqrt(3) * m.back_emf_constant, rel=0.05)
        assert m.torque_constant_dq == pytest.approx(m.torque_constant / math.sqrt(2), rel=0.05)
        assert robot.tau_max[j] == pytest.approx(d.peak_link_torque, rel=2e-3)   # URDF effort
        assert d.friction.static >= d.friction.coulomb > 0


def test_torch_payload_within_published_wrist_allowances(robot):
    # MA2010 manual: B and R 22 N·m / 0.65 kg·m², T 9.8 N·m / 0.17 kg·m², 10 kg payload
    p = robot.payload
    c4 = robot.opw.c4
    lever_b = math.hypot(p.com[2] + c4, p.com[0])          # COM from the B axis, B axis ⟂ flange z
    lever_t = math.hypot(p.com[0], p.com[1])               # COM from the T axis (flange z)
    assert p.mass <= 10.0
    assert p.mass * G * lever_b <= 22.0
    assert p.mass * G * lever_t <= 9.8
    assert p.inertia[1, 1] + p.mass * lever_b**2 <= 0.65
    assert p.inertia[2, 2] + p.mass * lever_t**2 <= 0.17


def test_locked_motor_modes_are_those_of_a_real_arm(robot):
    # gear stiffness against the link inertia at home: first modes of a 10 kg arm sit around 10–30 Hz
    m = np.diag(robot.dynamics().mass_matrix(robot.q_home))
    for j in range(3):
        f = math.sqrt(robot.drives[j].gear_stiffness / m[j]) / (2 * math.pi)
        assert 8.0 < f < 40.0, robot.joint_names[j]


# --- broken descriptions -------------------------------------------------------------------------------------
@pytest.fixture()
def copy_dir(tmp_path, robot):
    src = robot.source.parent
    for name in ("weld6.yaml", "weld6.urdf"):
        shutil.copy(src / name, tmp_path / name)
    return tmp_path


def edit_yaml(path, change):
    doc = yaml.safe_load(path.read_text())
    change(doc)
    path.write_text(yaml.safe_dump(doc, sort_keys=False, allow_unicode=True))


def expect_error(path, *fragments):
    with pytest.raises(robots.RobotError) as err:
        robots.load_file(path)
    msg = str(err.value)
    assert "\n" not in msg, msg
    for f in fragments:
        assert f in msg, msg
    return msg


def test_copy_of_the_description_loads(copy_dir):
    assert robots.load_file(copy_dir / "weld6.yaml").name == "weld6"


def test_invalid_yaml(copy_dir):
    p = copy_dir / "weld6.yaml"
    p.write_text(p.read_text().replace("a1: 0.150", "a1: [0.150"))
    msg = expect_error(p, "weld6.yaml", "not valid YAML")
    line = next(n for n, text in enumerate(p.read_text().splitlines(), 1) if "a1: [0.150" in text)
    # the parser gives up further down; it names the line where the unclosed bracket began
    assert f"started on line {line}" in msg, msg


@pytest.mark.parametrize("change, fragments", [
    (lambda d: d["opw"].pop("c3"), ("weld6.yaml", "opw.c3 is missing")),
    (lambda d: d["drives"][2].update(gear_ratio="abc"), ("drives[2].gear_ratio must be a number",)),
    (lambda d: d["drives"][1]["gear"].update(stiffness="6.7e5"), ("drives[1].gear.stiffness", "1.0e+5")),
    (lambda d: d["opw"].update(c3=1.0), ("opw does not describe the URDF geometry",)),
    (lambda d: d["opw"].update(signs=[1, 1, 1, -1, -1, -1]), ("opw does not describe the URDF geometry",)),
    # the classic: a phase-peak constant where line-line rms is meant
    (lambda d: d["drives"][0]["motor"].update(back_emf_v_per_krpm=31.4 * 2.12),
     ("drives[0].motor.back_emf_v_per_krpm", "rms")),
    (lambda d: d["drives"][3].update(encoder_increments=2**28), ("drives[3].encoder_increments", "INTEGER32")),
    (lambda d: d["drives"][4].update(encoder_increments=1.5), ("drives[4].encoder_increments", "integer")),
    (lambda d: d.update(home_deg=[0, 0, 0, 0, 120, 0]), ("home_deg", "joint_5_b")),
    (lambda d: d["drives"].reverse(), ("drives[0].joint",)),
    (lambda d: d.update(acceleration_limits=[8, 8, 10, 30, 30]), ("acceleration_limits must be a list of 6",)),
    (lambda d: d["payload"].update(mass=-2), ("payload.mass must be ≥ 0",)),
    (lambda d: d.update(urdf="nope.urdf"), ("nope.urdf", "not found")),
    (lambda d: d.update(joints=["joint_1_s", "joint_2_l"]), ("joints",)),
])
def test_broken_description_fields(copy_dir, change, fragments):
    p = copy_dir / "weld6.yaml"
    edit_yaml(p, change)
    expect_error(p, *fragments)


def test_broken_urdf(copy_dir):
    u = copy_dir / "weld6.urdf"
    u.write_text(u.read_text()[:2000])
    expect_error(copy_dir / "weld6.yaml", "weld6.urdf", "pinocchio cannot build")


def test_missing_file(tmp_path):
    expect_error(tmp_path / "none.yaml", "none.yaml", "cannot read")
