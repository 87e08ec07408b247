"""Rotations: exponential/logarithm on SO(3), roll-pitch-yaw and quaternions.

Pinocchio's exp3/log3 are used because they stay exact near a half turn, where a naive
arccos-based logarithm loses its axis.

Conventions (also in PROGRAM.md): rpy are fixed-axis X-Y-Z angles, R = Rz(yaw)·Ry(pitch)·Rx(roll),
as in URDF and ROS; quaternions are given with named parts w, x, y, z.
"""
from __future__ import annotations

import math

import numpy as np
import pinocchio as pin


def exp3(w: np.ndarray) -> np.ndarray:
    """Rotation matrix of the rotation vector w (rad)."""
    return pin.exp3(np.asarray(w, dtype=float))


def log3(R: np.ndarray) -> np.ndarray:
    """Rotation vector (rad) of R, angle in [0, π]."""
    return pin.log3(np.asarray(R, dtype=float))


def rpy_to_matrix(rpy) -> np.ndarray:
    r, p, y = (float(a) for a in rpy)
    return pin.rpy.rpyToMatrix(r, p, y)


def matrix_to_rpy(R: np.ndarray) -> np.ndarray:
    return np.asarray(pin.rpy.matrixToRpy(np.asarray(R, dtype=float)))


def quat_to_matrix(w: float, x: float, y: float, z: float) -> np.ndarray:
    """Rotation of a unit quaternion (the caller checks the norm)."""
    n = math.sqrt(w * w + x * x + y * y + z * z)
    return pin.Quaternion(w / n, x / n, y / n, z / n).toRotationMatrix()


def angle_between(R0: np.ndarray, R1: np.ndarray) -> float:
    """Geodesic angle (rad) from R0 to R1."""
    return float(np.linalg.norm(log3(R0.T @ R1)))


def unwrap_near(angles: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """Shift each angle by multiples of 2π to be nearest its reference (the short way round)."""
    a = np.asarray(angles, dtype=float)
    ref = np.asarray(reference, dtype=float)
    return ref + (a - ref + math.pi) % (2.0 * math.pi) - math.pi
