"""Checks and joint-derived limits of a Cartesian path before it is run.

The path is sampled (about one sample per millimetre or per half degree), IK is solved at each sample
on the branch nearest the previous one, and from the joint angles along s come the bounds of q', q'',
q''' that turn joint velocity, acceleration and jerk limits into path limits (limits.Constraint): the
path speed is scaled so every joint stays within its limits, joints are never clipped. The scan refuses
a path whose IK fails, whose joint solution jumps (the branch it was on leaves the joint limits), or
that passes too near a singularity, naming where along the path.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

import robots

from .limits import Constraint


class PathRefused(ValueError):
    """A path that cannot be run; `singular` tells whether a singularity is the reason (MOVJ fallback)."""

    def __init__(self, text: str, singular: bool = False):
        super().__init__(text)
        self.singular = singular


@dataclass(frozen=True)
class ScanOptions:
    step_m: float = 1e-3         # sample spacing along a path in metres
    step_rad: float = math.radians(0.5)
    max_samples: int = 1500
    wrist: float = robots.Singularity.WRIST
    elbow: float = robots.Singularity.ELBOW
    shoulder: float = robots.Singularity.SHOULDER
    joint_margin: float = 0.95   # share of each joint limit a plan may use; the rest is for corrections
    jump: float = 0.2            # rad between neighbouring samples that counts as a branch change


@dataclass(frozen=True)
class PathScan:
    s: np.ndarray                # samples of the path coordinate
    q: np.ndarray                # (N, n) joint angles along the path
    constraints: tuple           # one Constraint per joint
    min_wrist: float

    @property
    def q_end(self) -> np.ndarray:
        return self.q[-1]


def format_s(s: float, unit: str) -> str:
    return f"{s * 1e3:.1f} mm" if unit == "m" else f"{math.degrees(s):.1f}°"


def scan_path(kin, path, q_start, robot, options: ScanOptions = ScanOptions()) -> PathScan:
    """Sample `path` (pose = (point, rotation) in the robot base frame), IK from q_start; PathRefused."""
    return run_steps(scan_path_steps(kin, path, q_start, robot, options))


def run_steps(gen):
    """Run a planning generator to its end and return its result."""
    while True:
        try:
            next(gen)
        except StopIteration as done:
            return done.value


def scan_path_steps(kin, path, q_start, robot, options: ScanOptions = ScanOptions()):
    """scan_path as a generator that yields once per IK sample (so a caller can spread it over cycles);
    its return value is the PathScan."""
    step = options.step_m if path.unit == "m" else options.step_rad
    n_samples = int(min(max(math.ceil(path.S / step), 16), options.max_samples)) + 1
    ss = np.linspace(0.0, path.S, n_samples)
    qs = np.empty((n_samples, robot.n))
    q_prev = np.asarray(q_start, dtype=float)
    total = format_s(path.S, path.unit)
    min_wrist = math.inf

    def solve(s, q_near):
        try:
            return kin.ik(robots.Pose._trusted(path.point(s), np.array(path.rotation(s))), q_near)
        except robots.IKError as e:
            if s >= path.S:
                raise PathRefused(f"target unreachable: {e}") from None
            raise PathRefused(f"IK fails at {format_s(s, path.unit)} of {total}: {e}") from None

    solve(path.S, q_prev)        # an unreachable target says so before anything along the way does
    yield
    for i, s in enumerate(ss):
        yield
        q = solve(s, q_prev)
        if i > 0 and np.max(np.abs(q - q_prev)) > options.jump:
            _check_continuity(solve, ss[i - 1], s, q_prev, q, options, path, robot, total)
        sing = kin.singularity(q)
        min_wrist = min(min_wrist, sing.wrist)
        near = sing.near(options.wrist, options.elbow, options.shoulder)
        if near:
            what = near[0]
            value = getattr(sing, what)
            limit = getattr(options, what)
            unit = " m" if what == "shoulder" else ""
            raise PathRefused(f"passes too near the {what} singularity at {format_s(s, path.unit)} of {total} "
                              f"({what} measure {value:.3f}{unit} < {limit:g}{unit})", singular=True)
        qs[i] = q
        q_prev = q
    d1 = np.gradient(qs, ss, axis=0)
    d2 = np.gradient(d1, ss, axis=0)
    d3 = np.gradient(d2, ss, axis=0)
    m = options.joint_margin
    cons = []
    for j in range(robot.n):
        # samples miss peaks between them: 5 % on the first derivative, more on the noisier higher ones
        cons.append(Constraint(1.05 * float(np.max(np.abs(d1[:, j]))), 1.1 * float(np.max(np.abs(d2[:, j]))),
                               1.2 * float(np.max(np.abs(d3[:, j]))),
                               m * float(robot.v_max[j]), m * float(robot.a_max[j]), m * float(robot.j_max[j]),
                               f"J{j + 1}"))
    return PathScan(s=ss, q=qs, constraints=tuple(cons), min_wrist=min_wrist)


def _check_continuity(solve, s0, s1, q0, q1, options, path, robot, total):
    """A big step between samples is either a steep but continuous stretch or a change of IK branch:
    halve the interval around the step until it either shrinks away (continuous) or stays (a jump)."""
    for _ in range(24):
        if np.max(np.abs(q1 - q0)) < 1e-3:
            return
        sm = 0.5 * (s0 + s1)
        qm = solve(sm, q0)
        if np.max(np.abs(qm - q0)) >= np.max(np.abs(q1 - qm)):
            s1, q1 = sm, qm
        else:
            s0, q0 = sm, qm
    dq = np.abs(q1 - q0)
    turns = np.abs(dq - 2.0 * math.pi * np.round(dq / (2.0 * math.pi)))
    wrapped = [j for j in range(len(dq)) if dq[j] > math.pi and turns[j] < 1e-3]
    if wrapped:      # the same angle a full turn away: the joint would have to pass its limit
        j = wrapped[0]
        raise PathRefused(f"J{j + 1} would leave its range {math.degrees(robot.q_min[j]):.1f}°.."
                          f"{math.degrees(robot.q_max[j]):.1f}° at {format_s(s0, path.unit)} of {total}")
    j = int(np.argmax(dq))
    raise PathRefused(f"the joint solution jumps at {format_s(s0, path.unit)} of {total} (J{j + 1} by "
                      f"{math.degrees(dq[j]):.1f}°): the IK branch the move is on leaves the joint limits "
                      f"or the path crosses a singularity")
