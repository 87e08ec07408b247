"""Weld program files: SI conversion of a valid program, one-line errors with the right line otherwise."""
import math
import textwrap

import numpy as np
import pytest

from gateway.motion import DEMO_PROGRAM, ArcOff, ArcOn, Dwell, MovC, MovJ, MovL, ProgramError, SpeedOverride, \
    ToolChange, load_program, parse_program

HEAD = """\
program: t
robot: weld6
defaults:
  linear: {velocity: 250, acceleration: 2000, jerk: 20000}
  angular: {velocity: 90, acceleration: 360, jerk: 3600}
tools:
  a: {xyz: [0, 0, 400], rpy: [0, 0, 0]}
  b: {xyz: [50, 0, 380], quat: {w: 1, x: 0, y: 0, z: 0}}
tool: a
instructions:
"""
HEAD_LINES = HEAD.count("\n")


def program(body: str):
    return parse_program(HEAD + textwrap.dedent(body), "weld.yaml")


def error_of(body: str) -> str:
    with pytest.raises(ProgramError) as e:
        program(body)
    msg = str(e.value)
    assert "\n" not in msg
    return msg


def rot(axis, a):
    c, s = math.cos(a), math.sin(a)
    if axis == "x":
        return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    if axis == "y":
        return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def test_valid_program_converts_shop_units_to_si():
    p = program("""\
        - MOVJ: {joints: [0, -30, 45, 0, -90, 10], speed: 40}
        - MOVL: {pose: {xyz: [1100, -150, 405], rpy: [180, -25, 90]}, speed: 15, zone: 5}
        - MOVL: {pose: {xyz: [1200, 0, 405], quat: {w: 0, x: 1, y: 0, z: 0}}, speed: 20}
        - SPEED: 50
        - TOOL: b
        - ARC_ON: {current: 180, voltage: 22.5, wire_feed: 9}
        - MOVC: {via: [1228.284, 11.716, 405], pose: {xyz: [1240, 40, 405], rpy: [0, 0, 0]}, speed: 12}
        - DWELL: 0.5
        - ARC_OFF
        """)
    kinds = [type(i) for i in p.instructions]
    assert kinds == [MovJ, MovL, MovL, SpeedOverride, ToolChange, ArcOn, MovC, Dwell, ArcOff]
    j, l1, l2, sp, tool, arc, c, dw, _ = p.instructions
    assert [i.line for i in p.instructions] == list(range(HEAD_LINES + 1, HEAD_LINES + 10))
    assert np.allclose(j.joints, np.radians([0, -30, 45, 0, -90, 10])) and j.speed == pytest.approx(0.4)
    assert np.allclose(l1.pose.p, [1.1, -0.15, 0.405]) and l1.speed == pytest.approx(0.015)
    assert l1.zone == pytest.approx(0.005)
    R = rot("z", math.radians(90)) @ rot("y", math.radians(-25)) @ rot("x", math.radians(180))
    assert np.allclose(l1.pose.R, R, atol=1e-12)
    assert np.allclose(l2.pose.R, np.diag([1.0, -1.0, -1.0]), atol=1e-12)     # w=0, x=1: half turn about x
    assert sp.fraction == pytest.approx(0.5)
    assert tool.tool.name == "b" and np.allclose(tool.tool.frame.p, [0.05, 0, 0.38])
    assert arc.schedule.current == 180 and arc.schedule.voltage == 22.5
    assert arc.schedule.wire_feed == pytest.approx(9 / 60)
    assert np.allclose(c.via, [1.228284, 0.011716, 0.405])
    assert dw.duration == 0.5
    lim = p.defaults.cartesian
    assert lim.linear.velocity == pytest.approx(0.25) and lim.linear.jerk == pytest.approx(20.0)
    assert lim.angular.acceleration == pytest.approx(math.radians(360))
    assert p.tool.name == "a" and p.defaults.joint_speed == 1.0 and p.defaults.on_singularity == "refuse"


def test_demo_program_loads():
    p = load_program(DEMO_PROGRAM)
    assert p.robot == "weld6" and p.source == "weld_demo.yaml"
    welds = [i for i in p.instructions if isinstance(i, (MovL, MovC)) and 0.005 <= i.speed <= 0.020]
    assert len(welds) >= 3 and any(isinstance(i, MovC) for i in welds)


L = HEAD_LINES + 1  # line of the first instruction


@pytest.mark.parametrize("body, expected", [
    ("- MOVL: {pose: {xyz: [1, 2, 3], rpy: [0, 0, 0]}, speed: -5}\n",
     f"weld.yaml:{L}: MOVL: speed -5 mm/s must be > 0"),
    ("- MOVJ: {joints: [0, 0, 0, 0, -90, 0]}\n- MOVL: {pose: {xyz: [1, 2, 3], rpy: [0, 0, 0]}, sped: 5}\n",
     f"weld.yaml:{L + 1}: MOVL: unknown key 'sped' (known: pose, speed, zone, on_singularity)"),
    ("- MOVL: {pose: {xyz: [1, 2, 3], rpy: [0, 0, 0]}}\n",
     f"weld.yaml:{L}: MOVL: missing 'speed'"),
    ("- MOVL:\n    pose: {xyz: [1, 2], rpy: [0, 0, 0]}\n    speed: 5\n",
     f"weld.yaml:{L + 1}: MOVL: pose.xyz: expected 3 numbers, got 2"),
    ("- MOVL: {pose: {xyz: [1, 2, 3], rpy: [0, 0, 0]}, speed: fast}\n",
     f"weld.yaml:{L}: MOVL: speed: expected a number, got 'fast'"),
    ("- MOVL: {pose: {xyz: [1, 2, 3], rpy: [0, 0, 0]}, speed: 300}\n",
     f"weld.yaml:{L}: MOVL: speed 300 mm/s exceeds defaults.linear.velocity 250 mm/s"),
    ("- MOVL: {pose: {xyz: [1, 2, 3], quat: {w: 1, x: 1, y: 0, z: 0}}, speed: 5}\n",
     f"weld.yaml:{L}: MOVL: pose.quat: norm 1.41421 is not 1 (a unit quaternion is expected)"),
    ("- MOVL: {pose: {xyz: [1, 2, 3]}, speed: 5}\n",
     f"weld.yaml:{L}: MOVL: pose: give the orientation as exactly one of 'rpy' (deg) or 'quat' (w, x, y, z)"),
    ("- MOVJ: {joints: [0, 0, 0, 0, -90, 0]}\n- WELD: {speed: 5}\n",
     f"weld.yaml:{L + 1}: unknown instruction 'WELD' (known: MOVJ, MOVL, MOVC, ARC_ON, ARC_OFF, DWELL, TOOL, SPEED)"),
    ("- TOOL: c\n",
     f"weld.yaml:{L}: TOOL: unknown tool 'c' (tools: a, b)"),
    ("- DWELL: 0\n", f"weld.yaml:{L}: DWELL: duration 0 s must be > 0"),
    ("- SPEED: 150\n", f"weld.yaml:{L}: SPEED: override 150 % must be <= 100 %"),
    ("- ARC_ON: {current: 180, voltage: 22}\n", f"weld.yaml:{L}: ARC_ON: missing 'wire_feed'"),
    ("- MOVJ: {joints: [0, 0, 0, 0, -90, 0], pose: {xyz: [1, 2, 3], rpy: [0, 0, 0]}}\n",
     f"weld.yaml:{L}: MOVJ: give exactly one of 'joints' (deg) or 'pose'"),
    ("- MOVL: {pose: {xyz: [1, 2, 3], rpy: [0, 0, 0]}, speed: 5, on_singularity: ignore}\n",
     f"weld.yaml:{L}: MOVL: on_singularity: 'ignore' is not one of refuse, movj"),
    ("- MOVL: {pose: {xyz: [1, 2, 3], rpy: [0, 0, 0]}, speed: 5, speed: 6}\n",
     f"weld.yaml:{L}: MOVL: key 'speed' given twice"),
    ("- MOVL: {pose: {xyz: [1, 2, 3], rpy: [0, 0, 0]}, speed: 5, zone: 2}\n- ARC_OFF\n",
     f"weld.yaml:{L}: MOVL: zone 2 mm needs a MOVL right after it to blend into (next is ARC_OFF at line {L + 1})"),
    ("- ARC_ON: {current: 180, voltage: 22, wire_feed: 8}\n- MOVJ: {joints: [0, 0, 0, 0, -90, 0]}\n- ARC_OFF\n",
     f"weld.yaml:{L + 1}: MOVJ: joint move while the arc is on (ARC_ON at line {L}); weld with MOVL or MOVC"),
    ("- ARC_ON: {current: 180, voltage: 22, wire_feed: 8}\n- DWELL: 1\n",
     f"weld.yaml:{L}: ARC_ON: the arc is switched on and never off (ARC_OFF missing)"),
    ("- ARC_OFF\n", f"weld.yaml:{L}: ARC_OFF: the arc is not on"),
    ("- MOVC: {via: [1, 2, 3], pose: {xyz: [1, 2, 3], rpy: [0, 0, 0]}, speed: 5}\n",
     f"weld.yaml:{L}: MOVC: via point coincides with the end point"),
    ("- MOVL: {pose: {xyz: [1, 2, 3], rpy: [0, 0, 0]}, speed: 5\n",
     None),   # YAML syntax error: the line of the problem is reported
])
def test_malformed_programs_name_file_and_line(body, expected):
    msg = error_of(body)
    if expected is None:
        assert msg.startswith(f"weld.yaml:{L + 1}: not valid YAML:"), msg
    else:
        assert msg == expected


def test_top_level_mistakes():
    with pytest.raises(ProgramError, match=r"^weld\.yaml:2: program file: unknown key 'robt'"):
        parse_program("program: x\nrobt: weld6\n", "weld.yaml")
    with pytest.raises(ProgramError, match=r"^weld\.yaml:1: program file: missing 'defaults'"):
        parse_program("program: x\nrobot: weld6\ninstructions: [ARC_OFF]\n", "weld.yaml")
    text = HEAD.replace("velocity: 250", "velocity: [250]") + "- DWELL: 1\n"
    with pytest.raises(ProgramError, match=r"^weld\.yaml:4: defaults\.linear\.velocity: expected a number, got a list$"):
        parse_program(text, "weld.yaml")
    with pytest.raises(ProgramError, match=r"^weld\.yaml:1: the file is empty$"):
        parse_program("", "weld.yaml")


def test_missing_file_is_one_line(tmp_path):
    with pytest.raises(ProgramError, match=r"cannot read the program"):
        load_program(tmp_path / "none.yaml")
