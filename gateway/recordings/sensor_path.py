"""SensorPath: where the seam sensor's measuring frame is at each capture, along the nominal path.

One row per sensor frame: capture time t (s), position (m) and orientation (unit quaternion x, y, z, w)
of the measuring frame in the world, and the path position s (m) of the point it measures (the nominal
seam point at the look-ahead). The lead generates it from the planned weld path, sampled at the sensor
rate; ``SensorPath.line`` makes a straight one for tests and examples.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import SensorPathError


@dataclass(frozen=True)
class SensorPath:
    t: np.ndarray                # N, s, strictly increasing (rounded to ns when written)
    position: np.ndarray         # N×3, m, world
    orientation: np.ndarray      # N×4, unit quaternion (x, y, z, w), world <- measuring frame
    s: np.ndarray                # N, m, path position of the measured point, non-decreasing
    frame_id: str = "world"

    def __post_init__(self):
        t = np.asarray(self.t, dtype=float).reshape(-1)
        n = len(t)
        pos = np.asarray(self.position, dtype=float)
        quat = np.asarray(self.orientation, dtype=float)
        s = np.asarray(self.s, dtype=float).reshape(-1)
        if n == 0:
            raise SensorPathError("sensor path: no samples")
        for name, a, shape in (("position", pos, (n, 3)), ("orientation", quat, (n, 4)), ("s", s, (n,))):
            if a.shape != shape:
                raise SensorPathError(f"sensor path: {name} has shape {a.shape}, expected {shape} for {n} times")
            bad = ~np.isfinite(a.reshape(n, -1)).all(axis=1)
            if bad.any():
                raise SensorPathError(f"sensor path: {name} is not finite at row {int(np.flatnonzero(bad)[0])}")
        if not np.isfinite(t).all():
            raise SensorPathError("sensor path: t has non-finite values")
        if n > 1 and not (np.diff(t) > 0).all():
            i = int(np.flatnonzero(np.diff(t) <= 0)[0]) + 1
            raise SensorPathError(f"sensor path: times do not increase at row {i} ({t[i - 1]!r} then {t[i]!r} s)")
        if n > 1 and not (np.diff(s) >= 0).all():
            i = int(np.flatnonzero(np.diff(s) < 0)[0]) + 1
            raise SensorPathError(f"sensor path: path position s goes back at row {i} ({s[i - 1]!r} then {s[i]!r} m)")
        norm = np.linalg.norm(quat, axis=1)
        if (np.abs(norm - 1.0) > 1e-3).any():
            i = int(np.flatnonzero(np.abs(norm - 1.0) > 1e-3)[0])
            raise SensorPathError(f"sensor path: orientation at row {i} is not a unit quaternion (norm {norm[i]:.6g})")
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "position", pos)
        object.__setattr__(self, "orientation", quat / norm[:, None])
        object.__setattr__(self, "s", s)

    def __len__(self) -> int:
        return len(self.t)

    @property
    def stamp_ns(self) -> np.ndarray:
        return np.round(self.t * 1e9).astype(np.int64)

    @classmethod
    def line(cls, start, direction, *, speed: float, rate: float, length: float, t0: float = 0.0,
             up=(0.0, 0.0, 1.0), frame_id: str = "world") -> "SensorPath":
        """A straight path from ``start`` along ``direction`` at ``speed`` (m/s), sampled at ``rate`` (Hz)
        over ``length`` (m). The measuring frame: x along the direction, z towards ``up`` (away from the
        workpiece), y = z × x (to the left)."""
        if not (speed > 0 and rate > 0 and length > 0):
            raise SensorPathError("sensor path: speed, rate and length must be positive")
        d = np.asarray(direction, dtype=float)
        d = d / np.linalg.norm(d)
        zu = np.asarray(up, dtype=float) - np.dot(up, d) * d
        if np.linalg.norm(zu) < 1e-9:
            raise SensorPathError("sensor path: direction is parallel to up")
        zu /= np.linalg.norm(zu)
        yl = np.cross(zu, d)
        q = _quat_from_matrix(np.column_stack([d, yl, zu]))
        n = int(np.floor(length / speed * rate)) + 1
        t = t0 + np.arange(n) / rate
        s = (t - t0) * speed
        pos = np.asarray(start, dtype=float) + s[:, None] * d
        return cls(t, pos, np.repeat(q[None], n, axis=0), s, frame_id)


def _quat_from_matrix(r: np.ndarray) -> np.ndarray:
    """Unit quaternion (x, y, z, w) of a rotation matrix."""
    w = np.sqrt(max(0.0, 1.0 + r[0, 0] + r[1, 1] + r[2, 2])) / 2
    x = np.sqrt(max(0.0, 1.0 + r[0, 0] - r[1, 1] - r[2, 2])) / 2
    y = np.sqrt(max(0.0, 1.0 - r[0, 0] + r[1, 1] - r[2, 2])) / 2
    z = np.sqrt(max(0.0, 1.0 - r[0, 0] - r[1, 1] + r[2, 2])) / 2
    x = np.copysign(x, r[2, 1] - r[1, 2])
    y = np.copysign(y, r[0, 2] - r[2, 0])
    z = np.copysign(z, r[1, 0] - r[0, 1])
    q = np.array([x, y, z, w])
    return q / np.linalg.norm(q)
