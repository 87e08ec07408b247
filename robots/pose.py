"""Pose: a rigid transform (position in m, rotation matrix), a small immutable value type."""
from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

from .errors import RobotError

_ORTHO_TOL = 1e-6


def _frozen(a: np.ndarray) -> np.ndarray:
    a.flags.writeable = False
    return a


def rot_x(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


class Pose:
    """Frame B seen from frame A: a point x_B maps to p + R·x_B. `a_T_b * b_T_c` is `a_T_c`.

    Immutable: p (3,) and R (3, 3) are read-only copies. Orientation angles (rpy) follow URDF/ROS:
    R = Rz(yaw)·Ry(pitch)·Rx(roll).
    """

    __slots__ = ("p", "R")

    def __init__(self, p, R) -> None:
        p = np.array(p, dtype=float).reshape(-1)
        R = np.array(R, dtype=float)
        if p.shape != (3,) or R.shape != (3, 3):
            raise RobotError(f"Pose needs p of shape (3,) and R of shape (3, 3), got {p.shape} and {R.shape}")
        if not (np.all(np.isfinite(p)) and np.all(np.isfinite(R))):
            raise RobotError("Pose has a non-finite position or rotation entry")
        err = float(np.max(np.abs(R.T @ R - np.eye(3))))
        if err > _ORTHO_TOL or np.linalg.det(R) < 0.0:
            raise RobotError(f"Pose.R is not a rotation matrix (max |RᵀR − I| = {err:.3g}, det = {np.linalg.det(R):.3g})")
        object.__setattr__(self, "p", _frozen(p))
        object.__setattr__(self, "R", _frozen(R))

    @classmethod
    def trusted(cls, p: np.ndarray, R: np.ndarray) -> "Pose":
        """The fast path for inner loops (~1 µs instead of ~10): a pose from a float64 p (3,) and a rotation
        matrix R (3, 3) that the caller vouches for (shapes right, finite, R orthonormal by construction).
        No check and no copy: the two arrays become the pose's own and are made read-only, so pass arrays
        nobody else keeps writing to (a fresh result, or a copy)."""
        self = object.__new__(cls)
        p.flags.writeable = False
        R.flags.writeable = False
        object.__setattr__(self, "p", p)
        object.__setattr__(self, "R", R)
        return self

    _trusted = trusted   # the former private name, kept for callers outside this package

    def __setattr__(self, name, value):
        raise AttributeError("Pose is immutable")

    def __reduce__(self):
        # pickle/copy through the constructor: the default slot restore would hit __setattr__
        return (Pose, (np.array(self.p), np.array(self.R)))

    # --- construction ------------------------------------------------------------------------------------
    @classmethod
    def identity(cls) -> "Pose":
        return cls.trusted(np.zeros(3), np.eye(3))

    @classmethod
    def from_xyz_rpy(cls, xyz, rpy) -> "Pose":
        roll, pitch, yaw = (float(v) for v in rpy)
        return cls(xyz, rot_z(yaw) @ rot_y(pitch) @ rot_x(roll))

    @classmethod
    def from_matrix(cls, T) -> "Pose":
        T = np.asarray(T, dtype=float)
        if T.shape != (4, 4) or not np.allclose(T[3], [0.0, 0.0, 0.0, 1.0]):
            raise RobotError(f"Pose.from_matrix needs a homogeneous 4x4 matrix, got shape {T.shape}")
        return cls(T[:3, 3], T[:3, :3])

    @classmethod
    def from_se3(cls, M: pin.SE3) -> "Pose":
        return cls.trusted(np.array(M.translation), np.array(M.rotation))

    @classmethod
    def exp(cls, twist) -> "Pose":
        """SE(3) exponential of a twist [v; ω] (m, rad): the inverse of log()."""
        return cls.from_se3(pin.exp6(np.asarray(twist, dtype=float)))

    # --- views -------------------------------------------------------------------------------------------
    @property
    def matrix(self) -> np.ndarray:
        T = np.eye(4)
        T[:3, :3] = self.R
        T[:3, 3] = self.p
        return T

    def to_se3(self) -> pin.SE3:
        return pin.SE3(np.array(self.R), np.array(self.p))

    def rpy(self) -> np.ndarray:
        """(roll, pitch, yaw) in rad, pitch in [-π/2, π/2]."""
        R = self.R
        pitch = math.atan2(-R[2, 0], math.hypot(R[0, 0], R[1, 0]))
        if math.cos(pitch) < 1e-12:  # gimbal lock: put the whole turn into yaw
            return np.array([0.0, pitch, math.atan2(-R[0, 1], R[1, 1])])
        return np.array([math.atan2(R[2, 1], R[2, 2]), pitch, math.atan2(R[1, 0], R[0, 0])])

    def rotation_vector(self) -> np.ndarray:
        """SO(3) logarithm of R: axis·angle (rad), angle in [0, π]."""
        return np.array(pin.log3(np.array(self.R)))

    def log(self) -> np.ndarray:
        """SE(3) logarithm [v; ω] (m, rad): Pose.exp(pose.log()) == pose."""
        return np.array(pin.log6(self.to_se3()).vector)

    # --- algebra -----------------------------------------------------------------------------------------
    def inverse(self) -> "Pose":
        Rt = self.R.T
        return Pose.trusted(-(Rt @ self.p), np.array(Rt))

    def __mul__(self, other: "Pose") -> "Pose":
        if not isinstance(other, Pose):
            return NotImplemented
        return Pose.trusted(self.R @ other.p + self.p, self.R @ other.R)

    def apply(self, points) -> np.ndarray:
        """Map points (3,) or (N, 3) from this pose's frame into the reference frame."""
        x = np.asarray(points, dtype=float)
        return x @ self.R.T + self.p

    def distance(self, other: "Pose") -> tuple[float, float]:
        """(translation distance in m, rotation angle in rad) between two poses."""
        dp = float(np.linalg.norm(other.p - self.p))
        dR = self.R.T @ other.R
        # atan2 form: accurate for tiny angles, where acos((tr − 1)/2) loses half the digits
        sin_a = 0.5 * math.sqrt((dR[2, 1] - dR[1, 2]) ** 2 + (dR[0, 2] - dR[2, 0]) ** 2 + (dR[1, 0] - dR[0, 1]) ** 2)
        return dp, math.atan2(sin_a, 0.5 * (dR[0, 0] + dR[1, 1] + dR[2, 2] - 1.0))

    def interpolate(self, other: "Pose", s: float) -> "Pose":
        """Straight line in position, geodesic (slerp) on SO(3) in rotation; s = 0 → self, s = 1 → other."""
        w = pin.log3(self.R.T @ other.R)
        return Pose.trusted(self.p + s * (other.p - self.p), self.R @ pin.exp3(s * w))

    def isclose(self, other: "Pose", tol_p: float = 1e-9, tol_r: float = 1e-9) -> bool:
        dp, dr = self.distance(other)
        return dp <= tol_p and dr <= tol_r

    def __repr__(self) -> str:
        x, y, z = self.p
        r, p, yw = np.degrees(self.rpy())
        return f"Pose(xyz=({x:.6f}, {y:.6f}, {z:.6f}) m, rpy=({r:.3f}, {p:.3f}, {yw:.3f})°)"
