"""The default program of `hil run` runs through on weld6: arc on while welding, targets reached, arc on circle."""
import numpy as np

import robots
from gateway.motion import DEMO_PROGRAM, ArcOff, ArcOn, MovC, MovL, load_program
from gateway.motion.runner import MotionRunner

DT = 1e-3


def circumcentre(a, b, c):
    ab, ac = b - a, c - a
    n = np.cross(ab, ac)
    return a + np.cross((ab @ ab) * ac - (ac @ ac) * ab, n) / (2 * (n @ n))


def test_demo_program_runs_through():
    robot = robots.load("weld6")
    kin = robot.kinematics()
    program = load_program(DEMO_PROGRAM)
    runner = MotionRunner(robot, program, DT)
    runner.start(robot.q_home)
    cmds = []
    while True:
        c = runner.step()
        cmds.append(c)
        if c.done:
            break
        assert len(cmds) < 120_000
    assert cmds[-1].stop_reason is None and not runner.events
    Q = np.array([c.q for c in cmds])
    assert np.all(Q >= robot.q_min) and np.all(Q <= robot.q_max)
    assert np.all(np.abs(np.diff(Q, axis=0)) / DT <= robot.v_max)

    ins = program.instructions
    on = next(i for i, x in enumerate(ins) if isinstance(x, ArcOn))
    off = next(i for i, x in enumerate(ins) if isinstance(x, ArcOff))
    weld_lines = {x.line for x in ins[on + 1:off]}
    for c in cmds:
        if c.line is not None:
            assert c.arc_on == (c.line in weld_lines), c.line
    assert cmds[0].schedule is None and any(c.schedule is ins[on].schedule for c in cmds)

    prev_target = None
    for x in ins:
        if not isinstance(x, (MovL, MovC)):
            continue
        mine = [c for c in cmds if c.line == x.line]
        P = np.array([kin.fk(c.q).p for c in mine])
        if x.zone == 0:
            assert np.linalg.norm(P[-1] - x.pose.p) < 1e-6, x.line
        v = np.linalg.norm(np.diff(P, axis=0), axis=1) / DT
        assert v.max() <= x.speed * (1 + 1e-6)
        if isinstance(x, MovC):
            centre = circumcentre(prev_target, x.via, x.pose.p)
            radius = np.linalg.norm(prev_target - centre)
            assert np.max(np.abs(np.linalg.norm(P - centre, axis=1) - radius)) < 1e-6
        prev_target = x.pose.p
    # every weld move is in the record with its length
    recs = {m.line: m for m in runner.moves}
    assert recs[ins[on + 2].line].length > 0.09
