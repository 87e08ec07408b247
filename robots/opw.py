"""Analytic kinematics of ortho-parallel arms with a spherical wrist (OPW).

Brandstötter, Angerer, Hofbaur 2014, "An analytical solution of the inverse kinematics problem of industrial
serial manipulators with an ortho-parallel basis and a spherical wrist". OPW angles θ relate to the robot's
joint angles q by θ = sign·q + offset. In OPW's zero posture the arm points straight up; J1 turns about z, J2 and
J3 about y, J4 about the forearm, J5 about the wrist's y, J6 about the flange z.
The inverse returns all eight branches: shoulder front/back × elbow up/down × wrist flip; inverse_branch
computes one of them, and branch_of names the branch a posture lies on with a distance no other branch's
solution can come within (what lets a seeded IK solve one branch instead of eight).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .pose import Pose

_REACH_TOL = 1e-10      # acos arguments this far beyond ±1 count as the boundary (stretched/folded arm)
_SINGULAR_TOL = 1e-10   # |sin θ5| or the wrist centre's distance from the J1 axis (m) below which an angle is free


@dataclass(frozen=True)
class OpwParameters:
    """Seven lengths (m) and the joint map. a1: J1→J2 offset along x; a2: elbow offset; b: lateral offset;
    c1: J2 height; c2: J2→J3; c3: J3→wrist centre; c4: wrist centre→flange."""

    a1: float
    a2: float
    b: float
    c1: float
    c2: float
    c3: float
    c4: float
    signs: tuple[float, ...] = (1.0,) * 6
    offsets: tuple[float, ...] = (0.0,) * 6   # rad

    def __post_init__(self):
        # as arrays and float lists once: these maps run every IK call
        sg, off = np.array(self.signs, dtype=float), np.array(self.offsets, dtype=float)
        sg.flags.writeable = off.flags.writeable = False
        object.__setattr__(self, "_signs", sg)
        object.__setattr__(self, "_offsets", off)
        object.__setattr__(self, "_map", tuple(zip(sg.tolist(), off.tolist())))
        # derived lengths, computed as the inverse always did (the same floats, bit for bit)
        k2 = self.a2 * self.a2 + self.c3 * self.c3
        k = math.sqrt(k2)
        object.__setattr__(self, "_k2", k2)
        object.__setattr__(self, "_k", k)
        object.__setattr__(self, "_psi3", math.atan2(self.a2, self.c3))
        # bound on |d x1 / d(θ2, θ3)| of the wrist centre's arm-plane abscissa x1 (see branch_of)
        object.__setattr__(self, "_x1_lipschitz", math.hypot(self.c2 + k, k))

    def to_opw(self, q) -> np.ndarray:
        return self._signs * np.asarray(q, dtype=float) + self._offsets

    def from_opw(self, theta) -> np.ndarray:
        # signs are ±1, their own inverse
        return (np.asarray(theta, dtype=float) - self._offsets) * self._signs

    def to_opw_list(self, q) -> list[float]:
        """to_opw on a sequence of floats, as floats (the same values as to_opw, without numpy's per-call cost)."""
        return [s * v + o for (s, o), v in zip(self._map, q)]

    def from_opw_list(self, theta) -> list[float]:
        return [(t - o) * s for (s, o), t in zip(self._map, theta)]

    @property
    def psi3(self) -> float:
        return math.atan2(self.a2, self.c3)

    @property
    def kappa(self) -> float:
        """Distance from the J3 axis to the wrist centre."""
        return math.hypot(self.a2, self.c3)


def _rz(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _ry(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def wrist_centre(par: OpwParameters, q) -> np.ndarray:
    """Wrist centre (m, base frame) for robot joint angles q."""
    t = par.to_opw(q)
    k, psi3 = par.kappa, par.psi3
    cx1 = par.c2 * math.sin(t[1]) + k * math.sin(t[1] + t[2] + psi3) + par.a1
    cz1 = par.c2 * math.cos(t[1]) + k * math.cos(t[1] + t[2] + psi3)
    c1, s1 = math.cos(t[0]), math.sin(t[0])
    return np.array([cx1 * c1 - par.b * s1, cx1 * s1 + par.b * c1, cz1 + par.c1])


def forward(par: OpwParameters, q) -> Pose:
    """Flange pose in the base frame for robot joint angles q (rad)."""
    t = par.to_opw(q)
    c = wrist_centre(par, q)
    R = _rz(t[0]) @ _ry(t[1] + t[2]) @ _rz(t[3]) @ _ry(t[4]) @ _rz(t[5])
    return Pose.trusted(c + par.c4 * R[:, 2], R)


@dataclass(frozen=True)
class ArmGeometry:
    """What the position part of the inverse found: for the failure message when nothing is reachable."""

    wrist_centre: np.ndarray
    shoulder_distance: tuple[float, float]   # wrist centre from the J2 axis, front and back (over the top) branch
    reach: tuple[float, float]               # min and max of that distance the arm can make


def inverse(par: OpwParameters, flange: Pose, theta_hint=None) -> tuple[np.ndarray, np.ndarray, ArmGeometry]:
    """All eight OPW solutions for a flange pose: see inverse_rp."""
    return inverse_rp(par, flange.R, flange.p, theta_hint)


def inverse_rp(par: OpwParameters, R, p, theta_hint=None):
    """All eight OPW solutions for a flange at position p (3,) with rotation R (3, 3) (arrays or nested float
    sequences).

    Returns (q, reachable, geometry): q (8, 6) robot joint angles (NaN rows where the arm cannot reach), not yet
    wrapped into joint limits; reachable (8,) bool. Rows 0–3: shoulder front elbow up/down, shoulder back elbow
    up/down; rows 4–7 the same with the wrist flipped (branch_of names the row a posture lies on). Where an angle
    is free (wrist or shoulder singularity) it takes its value from theta_hint (OPW angles of the current
    joints), so the robot does not spin there.
    Plain floats throughout: for one pose, numpy's per-call overhead costs more than the arithmetic.
    """
    rows: list = [None] * 8
    R, p, hint = _as_floats(R, p, theta_hint)
    geo = _branches(par, R, p, hint, (0, 1), (0, 1), rows)
    cx, cy, cz, s1, s2, reach = geo
    if s1 is None:   # inside the cylinder of radius |b| around J1: no arm plane passes through the wrist centre
        return (np.full((8, 6), np.nan), np.zeros(8, bool),
                ArmGeometry(np.array([cx, cy, cz]), (math.nan, math.nan), reach))
    nan_row = [math.nan] * 6
    reachable = np.array([r is not None for r in rows])
    q = par.from_opw(np.array([nan_row if r is None else r for r in rows]))
    return q, reachable, ArmGeometry(np.array([cx, cy, cz]), (s1, s2), reach)


def inverse_branch(par: OpwParameters, R, p, theta_hint, branch: int) -> list[float] | None:
    """The one row `branch` (0–7, numbered as in inverse_rp) of the inverse, as robot joint angles (floats, not
    wrapped into limits), or None where that branch cannot reach the pose. R: three rows of three floats, p and
    theta_hint: sequences of floats (lists, not arrays: this is the per-cycle path). The same arithmetic as
    inverse_rp computes for that row, so the same floats, at a third of the cost."""
    rows: list = [None] * 8
    _branches(par, R, p, theta_hint, _PAIR_OF[branch], _ELBOW_OF[branch], rows)
    row = rows[branch]
    return None if row is None else par.from_opw_list(row)


_PAIR_OF = tuple(((b & 3) >> 1,) for b in range(8))
_ELBOW_OF = tuple((b & 1,) for b in range(8))


def branch_of(par: OpwParameters, theta) -> tuple[int, float]:
    """The branch (row of inverse_rp) a posture with OPW angles theta lies on, and its margin (rad).

    Each branch has fixed signs of three functions of the angles: the wrist centre's abscissa x1 in the arm
    plane (+ front, − back over the top), sin(θ3 + ψ3) (+ elbow row 0 of a pair, − row 1) and sin θ5 (+ rows
    0–3, − the flipped rows 4–7). A solution on another branch has at least one of them at the other sign or
    zero, so its Euclidean joint distance from theta is at least the margin: min(|x1| / L, asin|sin(θ3 + ψ3)|,
    asin|sin θ5|), with L the largest slope of x1 in (θ2, θ3). The margin is zero on a boundary (shoulder,
    elbow or wrist singularity). Joint signs ±1 and 2π turns leave these distances as they are.
    """
    t2, t3, t5 = float(theta[1]), float(theta[2]), float(theta[4])
    psi3 = par._psi3
    x1 = par.c2 * math.sin(t2) + par._k * math.sin(t2 + t3 + psi3) + par.a1
    e = math.sin(t3 + psi3)
    w = math.sin(t5)
    branch = (0 if x1 > 0.0 else 2) + (0 if e > 0.0 else 1) + (0 if w > 0.0 else 4)
    margin = min(abs(x1) / par._x1_lipschitz, math.asin(min(abs(e), 1.0)), math.asin(min(abs(w), 1.0)))
    return branch, margin


def _as_floats(R, p, theta_hint):
    R = R.tolist() if hasattr(R, "tolist") else R
    p = p.tolist() if hasattr(p, "tolist") else p
    hint = (0.0,) * 6 if theta_hint is None else (
        theta_hint.tolist() if hasattr(theta_hint, "tolist") else theta_hint)
    return R, p, hint


def _branches(par: OpwParameters, R, p, hint, pairs, elbows, rows):
    """The OPW angles of the requested shoulder pairs (0 front, 1 back) and elbows (0, 1), both wrists each,
    written into rows[i] (None stays where a branch cannot reach). Returns (cx, cy, cz, s1, s2, reach): the
    wrist centre, its distance from the J2 axis on either side (None, None inside the |b| cylinder) and the
    arm's reach. One code path for one branch or all eight, so both give the same floats."""
    a1, b, c1, c2 = par.a1, par.b, par.c1, par.c2
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = R
    px, py, pz = p
    c4 = par.c4
    cx, cy, cz = px - c4 * r02, py - c4 * r12, pz - c4 * r22

    rxy2 = cx * cx + cy * cy - b * b
    k, k2 = par._k, par._k2
    reach = (abs(c2 - k), c2 + k)
    if rxy2 < 0.0:
        return cx, cy, cz, None, None, reach

    nx1 = math.sqrt(rxy2) - a1
    phi = math.atan2(cy, cx) if math.hypot(cx, cy) > _SINGULAR_TOL else hint[0] + math.atan2(b, nx1 + a1)
    dz = cz - c1
    s1_2 = nx1 * nx1 + dz * dz
    s2_2 = (nx1 + 2.0 * a1) ** 2 + dz * dz
    s1, s2 = math.sqrt(s1_2), math.sqrt(s2_2)
    psi3 = par._psi3

    for pair in pairs:
        if pair == 0:
            s_2, s, t1, sign_atan, x_in = s1_2, s1, phi - math.atan2(b, nx1 + a1), 1.0, nx1
        else:
            s_2, s, t1, sign_atan, x_in = s2_2, s2, phi + math.atan2(b, nx1 + a1) - math.pi, -1.0, nx1 + 2.0 * a1
        arg3 = (s_2 - c2 * c2 - k2) / (2.0 * c2 * k)
        if abs(arg3) > 1.0 + _REACH_TOL or s == 0.0:
            continue
        arg2 = (s_2 + c2 * c2 - k2) / (2.0 * s * c2)
        acos2 = math.acos(max(-1.0, min(1.0, arg2)))
        acos3 = math.acos(max(-1.0, min(1.0, arg3)))
        base2 = sign_atan * math.atan2(x_in, dz)
        c1v, s1v = math.cos(t1), math.sin(t1)
        for elbow in elbows:
            sgn = -1.0 if elbow == 0 else 1.0
            i = 2 * pair + elbow
            t2 = sgn * acos2 + base2
            t3 = -sgn * acos3 - psi3
            # wrist: R_ce = R_0c^T·R with R_0c = Rz(θ1)·Ry(θ2+θ3), then R_ce = Rz(θ4)·Ry(θ5)·Rz(θ6) (ZYZ)
            c23, s23 = math.cos(t2 + t3), math.sin(t2 + t3)
            # rows of R_0c^T: x_c = (c1 c23, s1 c23, −s23), y_c = (−s1, c1, 0), z_c = (c1 s23, s1 s23, c23)
            xc0, xc1, xc2 = c1v * c23, s1v * c23, -s23
            zc0, zc1, zc2 = c1v * s23, s1v * s23, c23
            e00 = xc0 * r00 + xc1 * r10 + xc2 * r20
            e02 = xc0 * r02 + xc1 * r12 + xc2 * r22
            e10 = -s1v * r00 + c1v * r10
            e12 = -s1v * r02 + c1v * r12
            e20 = zc0 * r00 + zc1 * r10 + zc2 * r20
            e21 = zc0 * r01 + zc1 * r11 + zc2 * r21
            e22 = zc0 * r02 + zc1 * r12 + zc2 * r22
            s5 = math.hypot(e02, e12)
            if s5 >= _SINGULAR_TOL:
                t4, t5, t6 = math.atan2(e12, e02), math.atan2(s5, e22), math.atan2(e21, -e20)
                flip = (t4 + math.pi, -t5, t6 - math.pi)
            elif e22 > 0.0:   # θ5 = 0: only θ4 + θ6 is fixed; keep θ4 where it is
                t4, t5 = hint[3], 0.0
                t6 = math.atan2(e10, e00) - t4
                flip = (t4, 0.0, t6)
            else:             # θ5 = π: only θ4 − θ6 is fixed
                t4, t5 = hint[3], math.pi
                t6 = t4 - math.atan2(-e10, -e00)
                flip = (t4, -math.pi, t6)
            rows[i] = [t1, t2, t3, t4, t5, t6]
            rows[i + 4] = [t1, t2, t3, *flip]
    return cx, cy, cz, s1, s2, reach
