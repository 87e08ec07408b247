"""Analytic kinematics of ortho-parallel arms with a spherical wrist (OPW).

Brandstötter, Angerer, Hofbaur 2014, "An analytical solution of the inverse kinematics problem of industrial
serial manipulators with an ortho-parallel basis and a spherical wrist". OPW angles θ relate to the robot's
joint angles q by θ = sign·q + offset. In OPW's zero posture the arm points straight up; J1 turns about z, J2 and
J3 about y, J4 about the forearm, J5 about the wrist's y, J6 about the flange z.
The inverse returns all eight branches: shoulder front/back × elbow up/down × wrist flip.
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
        # as arrays once: these maps run every IK call
        sg, off = np.array(self.signs, dtype=float), np.array(self.offsets, dtype=float)
        sg.flags.writeable = off.flags.writeable = False
        object.__setattr__(self, "_signs", sg)
        object.__setattr__(self, "_offsets", off)

    def to_opw(self, q) -> np.ndarray:
        return self._signs * np.asarray(q, dtype=float) + self._offsets

    def from_opw(self, theta) -> np.ndarray:
        # signs are ±1, their own inverse
        return (np.asarray(theta, dtype=float) - self._offsets) * self._signs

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
    return Pose._trusted(c + par.c4 * R[:, 2], R)


@dataclass(frozen=True)
class ArmGeometry:
    """What the position part of the inverse found: for the failure message when nothing is reachable."""

    wrist_centre: np.ndarray
    shoulder_distance: tuple[float, float]   # wrist centre from the J2 axis, front and back (over the top) branch
    reach: tuple[float, float]               # min and max of that distance the arm can make


def inverse(par: OpwParameters, flange: Pose, theta_hint=None) -> tuple[np.ndarray, np.ndarray, ArmGeometry]:
    """All eight OPW solutions for a flange pose: see inverse_rp."""
    return inverse_rp(par, flange.R, flange.p, theta_hint)


def inverse_rp(par: OpwParameters, R: np.ndarray, p: np.ndarray, theta_hint=None):
    """All eight OPW solutions for a flange at position p (3,) with rotation R (3, 3).

    Returns (q, reachable, geometry): q (8, 6) robot joint angles (NaN rows where the arm cannot reach), not yet
    wrapped into joint limits; reachable (8,) bool. Rows 0–3: shoulder front elbow up/down, shoulder back elbow
    up/down; rows 4–7 the same with the wrist flipped. Where an angle is free (wrist or shoulder singularity)
    it takes its value from theta_hint (OPW angles of the current joints), so the robot does not spin there.
    Plain floats throughout: for one pose, numpy's per-call overhead costs more than the arithmetic.
    """
    a1, a2, b, c1, c2, c3, c4 = par.a1, par.a2, par.b, par.c1, par.c2, par.c3, par.c4
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = R.tolist()
    px, py, pz = p.tolist()
    cx, cy, cz = px - c4 * r02, py - c4 * r12, pz - c4 * r22
    hint = (0.0,) * 6 if theta_hint is None else [float(v) for v in theta_hint]

    rxy2 = cx * cx + cy * cy - b * b
    k2 = a2 * a2 + c3 * c3
    k = math.sqrt(k2)
    reach = (abs(c2 - k), c2 + k)
    nan_row = [math.nan] * 6
    rows = [nan_row] * 8
    reachable = [False] * 8
    if rxy2 < 0.0:  # inside the cylinder of radius |b| around J1: no arm plane passes through the wrist centre
        return (np.full((8, 6), np.nan), np.zeros(8, bool),
                ArmGeometry(np.array([cx, cy, cz]), (math.nan, math.nan), reach))

    nx1 = math.sqrt(rxy2) - a1
    phi = math.atan2(cy, cx) if math.hypot(cx, cy) > _SINGULAR_TOL else hint[0] + math.atan2(b, nx1 + a1)
    t1_front = phi - math.atan2(b, nx1 + a1)
    t1_back = phi + math.atan2(b, nx1 + a1) - math.pi
    dz = cz - c1
    s1_2 = nx1 * nx1 + dz * dz
    s2_2 = (nx1 + 2.0 * a1) ** 2 + dz * dz
    s1, s2 = math.sqrt(s1_2), math.sqrt(s2_2)
    psi3 = math.atan2(a2, c3)

    for pair, (s_2, s, t1, sign_atan, x_in) in enumerate(
        ((s1_2, s1, t1_front, 1.0, nx1), (s2_2, s2, t1_back, -1.0, nx1 + 2.0 * a1))
    ):
        arg3 = (s_2 - c2 * c2 - k2) / (2.0 * c2 * k)
        if abs(arg3) > 1.0 + _REACH_TOL or s == 0.0:
            continue
        arg2 = (s_2 + c2 * c2 - k2) / (2.0 * s * c2)
        acos2 = math.acos(max(-1.0, min(1.0, arg2)))
        acos3 = math.acos(max(-1.0, min(1.0, arg3)))
        base2 = sign_atan * math.atan2(x_in, dz)
        c1v, s1v = math.cos(t1), math.sin(t1)
        for elbow, sgn in ((0, -1.0), (1, 1.0)):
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
            reachable[i] = reachable[i + 4] = True

    geometry = ArmGeometry(np.array([cx, cy, cz]), (s1, s2), reach)
    return par.from_opw(np.array(rows)), np.array(reachable), geometry
