"""Path mode against the study's phase-synchronised mode, on the same random MOVLs (for the benchmark).

Each move starts from a random posture within the workspace (clear of singularities), goes 50–300 mm
in a random direction with a random reorientation of up to 30°, at a random travel speed. Both modes
plan it with the same limits (the path mode's joint-aware path limits; phase mode spreads them over
x, y, z as the study did); each is sampled at 1 ms and measured: largest distance from the straight
line, duration, and for phase mode whether Ruckig kept phase synchronisation. A second run of each
move lowers the override to 50 % at 40 % of the way (a re-plan from a moving state), where the
fallback shows most. Nothing here asserts which mode is better: the rows show it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

import robots

from . import so3
from .cartesian_plan import ChainMove, ChainRefused, plan_chain
from .path_profile import PathMotion
from .phase_sync import PhaseMotion, phase_limits
from .program import CartesianLimits, Limits, MovL, Pose

DEFAULT_LIMITS = CartesianLimits(linear=Limits(0.25, 2.0, 20.0),
                                 angular=Limits(math.radians(90), math.radians(360), math.radians(3600)))


@dataclass(frozen=True)
class SyncComparison:
    index: int
    length_mm: float
    rotation_deg: float
    speed_mm_s: float
    path_duration: float         # s
    phase_duration: float        # s
    path_deviation_um: float     # µm, largest distance from the line (sampled, 1 ms)
    phase_deviation_um: float
    phase_fallback: bool         # Ruckig fell back to time synchronisation
    replan_path_deviation_um: float    # the same move with the override dropped to 50 % at 40 %
    replan_phase_deviation_um: float
    replan_phase_fallback: bool
    path_max_speed_mm_s: float   # largest sampled TCP speed: the box limits of phase mode let a
    phase_max_speed_mm_s: float  # diagonal line run faster than its travel speed


def _deviation(points, p0, p1) -> float:
    d = p1 - p0
    r = points - p0
    along = (r @ d) / float(d @ d)
    return float(np.max(np.linalg.norm(r - np.outer(along, d), axis=1)))


def _max_speed(points, cycle) -> float:
    return float(np.max(np.linalg.norm(np.diff(points, axis=0), axis=1))) / cycle if len(points) > 1 else 0.0


def _run_path(plan, cycle, replan_at):
    seg = plan.chain.segments[0]
    return _cycles(PathMotion(plan.chain, 0.0), cycle, replan_at, lambda st: seg.path.point(st.s))


def _run_phase(p0, R0, p1, R1, v, a, j, cycle, replan_at):
    m = PhaseMotion(p0, R0, p1, R1, v, a, j, 0.0)
    pts, t = _cycles(m, cycle, replan_at, lambda sample: sample[0])
    return pts, t, m.checks


def _cycles(m, cycle, replan_at, point):
    """The motion sampled cycle by cycle to its end, halving its speed at replan_at (s, or None): the TCP
    points (point() of each sample) and the end time."""
    pts, k = [], 0
    while True:
        k += 1
        t = k * cycle
        if replan_at is not None and abs(t - cycle - replan_at) < 0.5 * cycle:
            m.set_override(0.5, t - cycle)
        pts.append(point(m.sample(t)))
        if m.finished(t):
            return np.array(pts), t


def compare_sync_modes(robot, n_moves: int, seed: int, limits: CartesianLimits = DEFAULT_LIMITS,
                       cycle: float = 1e-3, phase_layout: str = "box") -> list:
    """Rows of SyncComparison for n_moves random MOVLs (reproducible from seed)."""
    if isinstance(robot, str):
        robot = robots.load(robot)
    kin = robot.kinematics()
    rng = np.random.default_rng(seed)
    lo = robot.q_min + 0.2 * (robot.q_max - robot.q_min)
    hi = robot.q_max - 0.2 * (robot.q_max - robot.q_min)
    rows = []
    attempts = 0
    while len(rows) < n_moves:
        attempts += 1
        if attempts > 50 * n_moves + 100:
            raise RuntimeError(f"found only {len(rows)} feasible random moves in {attempts} tries")
        q0 = rng.uniform(lo, hi)
        if kin.singularity(q0).near():
            continue
        start = kin.fk(q0)
        direction = rng.normal(size=3)
        direction /= np.linalg.norm(direction)
        length = rng.uniform(0.05, 0.30)
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        angle = math.radians(rng.uniform(0.0, 30.0))
        p1 = np.array(start.p) + length * direction
        R1 = np.array(start.R) @ so3.exp3(angle * axis)
        speed = rng.uniform(0.01, limits.linear.velocity)
        ins = MovL(line=0, pose=Pose(p1, R1), speed=speed)
        try:
            plan = plan_chain([ChainMove(0, ins, p1, R1, speed)], start.p, start.R, q0, kin, robot, limits)
        except ChainRefused:
            continue
        path = plan.chain.segments[0].path
        lim = plan.chain.segments[0].limits
        if path.unit != "m":
            continue          # mostly rotation: no line to compare
        v, a, j = phase_limits(start.p, p1, lim, limits.angular, phase_layout)
        p0 = np.array(start.p)
        pts, t_path = _run_path(plan, cycle, None)
        ppts, t_phase, checks = _run_phase(p0, np.array(start.R), p1, R1, v, a, j, cycle, None)
        rp_pts, _ = _run_path(plan, cycle, 0.4 * t_path)
        rq_pts, _, rchecks = _run_phase(p0, np.array(start.R), p1, R1, v, a, j, cycle, 0.4 * t_phase)
        rows.append(SyncComparison(
            index=len(rows), length_mm=length * 1e3, rotation_deg=math.degrees(angle), speed_mm_s=speed * 1e3,
            path_duration=t_path, phase_duration=t_phase,
            path_deviation_um=_deviation(pts, p0, p1) * 1e6, phase_deviation_um=_deviation(ppts, p0, p1) * 1e6,
            phase_fallback=not checks[0].phase,
            replan_path_deviation_um=_deviation(rp_pts, p0, p1) * 1e6,
            replan_phase_deviation_um=_deviation(rq_pts, p0, p1) * 1e6,
            replan_phase_fallback=not all(c.phase for c in rchecks),
            path_max_speed_mm_s=_max_speed(pts, cycle) * 1e3, phase_max_speed_mm_s=_max_speed(ppts, cycle) * 1e3))
    return rows


def summarize(rows) -> dict:
    """Totals of a comparison: fallbacks, worst deviations, mean duration ratio."""
    n = len(rows)
    return {
        "moves": n,
        "phase_fallbacks": sum(r.phase_fallback for r in rows),
        "replan_phase_fallbacks": sum(r.replan_phase_fallback for r in rows),
        "max_path_deviation_um": max((r.path_deviation_um for r in rows), default=0.0),
        "max_phase_deviation_um": max((r.phase_deviation_um for r in rows), default=0.0),
        "max_replan_path_deviation_um": max((r.replan_path_deviation_um for r in rows), default=0.0),
        "max_replan_phase_deviation_um": max((r.replan_phase_deviation_um for r in rows), default=0.0),
        "max_phase_over_travel_speed": max((r.phase_max_speed_mm_s / r.speed_mm_s for r in rows), default=math.nan),
        "mean_phase_over_path_duration": float(np.mean([r.phase_duration / r.path_duration for r in rows]))
        if n else math.nan,
    }
