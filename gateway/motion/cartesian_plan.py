"""Planning MOVL/MOVC moves, alone or joined by corner blends, into a PathChain.

For each move: its geometry (line or arc), then, where a MOVL has a zone and the next is a MOVL, a
corner blend (paths.BlendPath) that replaces the last d and the first d of the two lines with
d = min(zone, 0.45·each line's length); the blend stays within the zone sphere of the corner. Every
segment is scanned with IK (time_scaling) and gets the path limits that keep the TCP within the
Cartesian limits and every joint within its limits (limits.path_limits).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import so3
from .limits import Constraint, LimitsError, path_limits
from .path_profile import PathChain, Report, Segment
from .paths import ArcPath, BlendPath, LinePath, PathError, SubPath
from .program import CartesianLimits, MovC, MovL
from .time_scaling import PathRefused, ScanOptions, run_steps, scan_path_steps

_BLEND_SHARE = 0.45          # a blend takes at most this share of each line it joins
_REVERSAL_COS = math.cos(math.radians(170.0))


@dataclass(frozen=True)
class ChainMove:
    """One move handed to the planner: program index, instruction, target (base frame), travel speed."""
    index: int
    instruction: object
    p: np.ndarray
    R: np.ndarray
    speed: float             # m/s, after the program's SPEED override


@dataclass(frozen=True)
class MovePlan:
    """What the planner decided for one move of a chain (for reports)."""
    index: int
    path: object             # full geometry of the move (before blends cut it)
    length: float            # m
    angle: float             # rad
    binding: str             # what limits the path speed most
    velocity: float          # planned path velocity limit (m/s, or rad/s if by angle)


@dataclass(frozen=True)
class ChainPlan:
    chain: PathChain
    moves: tuple             # MovePlan per move used
    q_end: np.ndarray
    notices: tuple           # texts about zones not used and why


class ChainRefused(ValueError):
    def __init__(self, position: int, reason: PathRefused | str):
        super().__init__(str(reason))
        self.position = position          # which move of the chain
        self.singular = getattr(reason, "singular", False)


def _line_or_arc(mv: ChainMove, p0, R0, limits: CartesianLimits):
    ins = mv.instruction
    if isinstance(ins, MovC):
        return ArcPath(p0, ins.via, mv.p, R0, mv.R)
    length = float(np.linalg.norm(mv.p - p0))
    angle = so3.angle_between(R0, mv.R)
    # parameterise by the rotation angle when rotation is what takes the time (or there is no length)
    by_angle = angle * (mv.speed / limits.angular.velocity) > length
    return LinePath(p0, R0, mv.p, mv.R, by_angle=by_angle)


def _segment_limits(path, speed: float, cart: CartesianLimits, scan, what: str):
    b = path.bounds
    cons = [Constraint(*b.lin, speed, cart.linear.acceleration, cart.linear.jerk, "travel speed"),
            Constraint(*b.rot, cart.angular.velocity, cart.angular.acceleration, cart.angular.jerk, "rotation")]
    cons += list(scan.constraints)
    try:
        return path_limits(math.inf, cons)
    except LimitsError as e:
        raise PathRefused(f"{what}: {e}") from None


def plan_chain(moves: list, p_start, R_start, q_start, kin, robot, cart: CartesianLimits,
               scan_options: ScanOptions = ScanOptions()) -> ChainPlan:
    """Plan moves[0], blended into the following ones while their zones allow; may use a prefix only.

    Raises ChainRefused(position, reason) for the first move that cannot be run."""
    return run_steps(plan_chain_steps(moves, p_start, R_start, q_start, kin, robot, cart, scan_options))


def plan_chain_steps(moves: list, p_start, R_start, q_start, kin, robot, cart: CartesianLimits,
                     scan_options: ScanOptions = ScanOptions()):
    """plan_chain as a generator yielding once per IK sample; returns the ChainPlan."""
    paths, notices = [], []
    p0, R0 = np.asarray(p_start, float), np.asarray(R_start, float)
    for k, mv in enumerate(moves):
        try:
            path = _line_or_arc(mv, p0, R0, cart)
        except PathError as e:
            if k == 0:
                raise ChainRefused(0, PathRefused(str(e))) from None
            break
        paths.append(path)
        p0, R0 = mv.p, mv.R
        ins = mv.instruction
        if k + 1 >= len(moves) or not (isinstance(ins, MovL) and ins.zone > 0):
            break
        nxt = moves[k + 1]
        p_next = np.asarray(nxt.p, float)
        ok = not path.by_angle and float(np.linalg.norm(p_next - mv.p)) > 0.0
        if ok:
            l2 = LinePath(mv.p, mv.R, p_next, nxt.R) if np.linalg.norm(p_next - mv.p) > 0 else None
            ok = l2 is not None and not (l2.angle * (nxt.speed / cart.angular.velocity) > l2.length)
            if ok and float(path._dp @ l2._dp) < _REVERSAL_COS:
                notices.append(f"zone of line {ins.line} not used: the path turns back on itself")
                break
        if not ok:
            notices.append(f"zone of line {ins.line} not used: a blend needs two lines parameterised by length "
                           "(one of them is mostly rotation or has no length)")
            break
    used = len(paths)
    # corner distances
    d = [0.0] * (used + 1)          # d[k]: distance cut at the corner between move k-1 and k
    for k in range(1, used):
        zone = moves[k - 1].instruction.zone
        d[k] = min(zone, _BLEND_SHARE * paths[k - 1].length, _BLEND_SHARE * paths[k].length)
    segments, move_plans = [], []
    q = np.asarray(q_start, float)
    for k in range(used):
        path, mv = paths[k], moves[k]
        what = f"{mv.instruction.kind} line {mv.instruction.line}"
        scale = 1.0
        if isinstance(path, LinePath) and path.by_angle:
            scale = path.length / path.angle
        a, b = d[k], path.S - d[k + 1]
        piece = path if (a == 0.0 and d[k + 1] == 0.0) else SubPath(path, a, b)
        try:
            scan = yield from scan_path_steps(kin, piece, q, robot, scan_options)
            limits, binding = _segment_limits(piece, mv.speed, cart, scan, what)
        except PathRefused as e:
            raise ChainRefused(k, e) from None
        q = scan.q_end
        segments.append(Segment(piece, limits, Report(k, a * scale, scale)))
        move_plans.append(MovePlan(mv.index, path, path.length, path.angle, binding, limits.velocity))
        if k + 1 < used:
            blend, dk = _corner(paths[k], paths[k + 1], d[k + 1])
            try:
                scan = yield from scan_path_steps(kin, blend, q, robot, scan_options)
                speed = min(mv.speed, moves[k + 1].speed)
                limits, _ = _segment_limits(blend, speed, cart, scan, what + " (blend)")
            except PathRefused as e:
                raise ChainRefused(k + 1, PathRefused(f"blend into line {moves[k + 1].instruction.line}: {e}",
                                                      getattr(e, "singular", False))) from None
            q = scan.q_end
            half = blend.S / 2.0
            segments.append(Segment(blend, limits, Report(k, path.length - dk, dk / half),
                                    Report(k + 1, 0.0, dk / half), half))
    return ChainPlan(chain=PathChain.build(segments), moves=tuple(move_plans), q_end=q, notices=tuple(notices))


def _corner(l1: LinePath, l2: LinePath, d: float):
    """Blend between two lines meeting at l1.p1 == l2.p0, cutting d off each."""
    u1 = l1.d / l1.length
    u2 = l2.d / l2.length
    blend = BlendPath(l1.p1, u1, u2, d, l1.R1,
                      phi_in=-(d / l1.length) * l1.W, dphi_in=l1.W / l1.length,
                      phi_out=(d / l2.length) * l2.W, dphi_out=l2.W / l2.length)
    return blend, d
