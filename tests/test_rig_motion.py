"""Issue 3's acceptance on the whole stack: a program MOVJ + MOVL + MOVL + MOVJ run by the master against the
plant on the virtual bus; the figures come from the states of every cycle (commanded joints, the drives' true
link angles), computed here independently of the motion code."""
import math

import numpy as np
import pytest
import robots
from ruckig import InputParameter, OutputParameter, Result, Ruckig

from gateway.rig import Rig, RunOptions
from programs import program

PROGRAM = program("rig_acceptance", """
  - MOVJ: {pose: {xyz: [1100, -100, 450], rpy: [180, -25, 180]}}
  - MOVL: {pose: {xyz: [1100, 60, 450], rpy: [180, -25, 180]}, speed: 100}
  - MOVL: {pose: {xyz: [1220, 60, 420], rpy: [180, -25, 180]}, speed: 100}
  - MOVJ: {joints: [0, 0, 0, 0, -90, 0]}
""")
V, A, J = 0.100, 2.0, 20.0           # the moves' travel speed and the linear limits, SI


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    path = tmp_path_factory.mktemp("prog") / "acceptance.yaml"
    path.write_text(PROGRAM)
    cycles = []
    rig = Rig(RunOptions(program=path, out=None, extra_cycles=300,
                         observer=lambda cmd, fb, q_act: cycles.append((cmd, q_act.copy()))))
    result = rig.run()
    return rig, result, cycles


def optimal_duration(length: float) -> float:
    otg = Ruckig(1)
    inp, out = InputParameter(1), OutputParameter(1)
    inp.current_position, inp.target_position = [0.0], [length]
    inp.max_velocity, inp.max_acceleration, inp.max_jerk = [V], [A], [J]
    assert otg.calculate(inp, out.trajectory) == Result.Working
    return out.trajectory.duration


def distance_to_line(p, a, b):
    u = (b - a) / np.linalg.norm(b - a)
    d = p - a
    return np.linalg.norm(d - np.outer(d @ u, u), axis=1)


def test_program_completes(run):
    rig, result, cycles = run
    assert result.stop_reason is None
    assert [m.kind for m in rig.runner.moves] == ["MOVJ", "MOVL", "MOVL", "MOVJ"]


@pytest.mark.parametrize("move", [1, 2])
def test_movl_commanded_and_actual_tcp_on_the_line(run, move):
    rig, result, cycles = run
    kin = rig.robot.kinematics()
    record = rig.runner.moves[move]
    a, b = np.array(record.start.p), np.array(record.end.p)
    rows = [(cmd, q) for cmd, q in cycles if cmd.move == record.index]
    commanded = np.array([kin.fk(cmd.q).p for cmd, _ in rows])
    actual = np.array([kin.fk(q).p for _, q in rows])
    assert len(rows) > 100
    assert distance_to_line(commanded, a, b).max() < 1e-6                # commanded TCP within 1 µm
    assert np.linalg.norm(commanded[-1] - b) < 1e-6                       # reaches the target
    assert distance_to_line(actual, a, b).max() < 1e-4                    # actual TCP within 0.1 mm


@pytest.mark.parametrize("move", [1, 2])
def test_movl_jerk_and_duration(run, move):
    rig, result, cycles = run
    kin = rig.robot.kinematics()
    record = rig.runner.moves[move]
    p = np.array([kin.fk(cmd.q).p for cmd, _ in cycles if cmd.move == record.index])
    dt = rig.options.cycle
    jerk = np.linalg.norm(np.diff(p, n=3, axis=0), axis=1) / dt ** 3
    assert jerk.max() <= J * (1 + 1e-4)
    length = float(np.linalg.norm(np.array(record.end.p) - np.array(record.start.p)))
    assert record.duration <= 1.05 * optimal_duration(length)


def test_movj_reaches_target_within_limits(run):
    rig, result, cycles = run
    q_cmd = np.array([cmd.q for cmd, _ in cycles])
    robot = rig.robot
    assert np.all(q_cmd >= robot.q_min - 1e-9) and np.all(q_cmd <= robot.q_max + 1e-9)
    assert np.abs(q_cmd[-1] - np.radians([0, 0, 0, 0, -90, 0])).max() < 1e-9
    q_true = cycles[-1][1]
    assert np.abs(q_true - np.radians([0, 0, 0, 0, -90, 0])).max() < 2e-4    # the drives got there too
