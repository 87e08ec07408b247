"""WorldSeam: the seam as points in the world, and what a laser plane cuts out of it.

A recording becomes a WorldSeam on the controller side (gateway.tracking.world_seam_from_track: the
recorded or nominal sensor poses applied to the recorded frames), so the recording's own noise, spatter
and dropouts are in it. The simulated sensor then measures it from wherever the robot really is: the
laser plane (the measuring frame's y-z plane) cuts the polyline through the valid points, and the cut
is reported in the measuring frame. A cut on a stretch the recording has no seam for (its frames were
invalid there) is a dropout, as the real sensor had one there.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from robots import Pose

from .description import FieldOfView

_WINDOW = 256          # valid points searched each side of the last cut before the whole seam is searched


class WorldSeamError(ValueError):
    """A world seam that cannot be measured (shapes, no valid points); one line."""


@dataclass(frozen=True)
class Cut:
    """One measurement of the seam in the measuring frame (m); ``reason`` says why it is invalid."""
    valid: bool
    lateral: float
    height: float
    quality: float
    gap: float
    reason: str = ""       # "", "dropout", "out of view", "no seam in the laser plane"
    index: int = -1        # segment of the valid polyline cut (a hint for the next search)


class WorldSeam:
    """Seam points in the world, in seam order: points N×3 (m), valid N, quality N (0..1), gap N (m).

    Constant once built; ``cut`` only reads it.
    """

    def __init__(self, points, valid, quality, *, joint_type: int = 0, gap=None, source: str = "world seam"):
        pts = np.asarray(points, dtype=float)
        n = len(pts)
        valid = np.asarray(valid, dtype=bool).reshape(-1)
        quality = np.asarray(quality, dtype=float).reshape(-1)
        gap = np.zeros(n) if gap is None else np.asarray(gap, dtype=float).reshape(-1)
        if pts.ndim != 2 or pts.shape[1] != 3:
            raise WorldSeamError(f"{source}: points have shape {pts.shape}, expected N×3")
        for name, a in (("valid", valid), ("quality", quality), ("gap", gap)):
            if a.shape != (n,):
                raise WorldSeamError(f"{source}: {name} has {a.shape[0]} rows for {n} points")
        valid = valid & np.isfinite(pts).all(axis=1)
        keep = np.flatnonzero(valid)
        if len(keep) < 2:
            raise WorldSeamError(f"{source}: fewer than 2 valid seam points ({len(keep)} of {n})")
        self.source = source
        self.joint_type = int(joint_type)
        self.points, self.valid, self.quality, self.gap = pts, valid, quality, gap
        # the polyline through the valid points; a segment bridging invalid points is a dropout
        self._p = pts[keep]
        self._q = np.clip(np.nan_to_num(quality[keep]), 0.0, 1.0)
        self._g = np.nan_to_num(gap[keep])
        self._bridged = np.diff(keep) > 1

    def __len__(self) -> int:
        return len(self.points)

    @property
    def valid_points(self) -> np.ndarray:
        return self._p

    def cut(self, frame: Pose, fov: FieldOfView | None = None, hint: int | None = None) -> Cut:
        """The seam where the laser plane of the measuring frame ``frame`` (world) cuts it, in that frame.

        Of several cuts the one nearest the frame's origin is taken. ``hint``: the ``index`` of the last
        cut, so that a sensor moving along the seam searches near it first.
        """
        n = len(self._p)
        if hint is not None and hint >= 0:
            lo, hi = max(0, hint - _WINDOW), min(n, hint + _WINDOW + 2)
            found = self._cut_in(frame, lo, hi)
            if found is None and (lo > 0 or hi < n):
                found = self._cut_in(frame, 0, n)
        else:
            found = self._cut_in(frame, 0, n)
        if found is None:
            return Cut(False, float("nan"), float("nan"), 0.0, 0.0, "no seam in the laser plane", -1)
        i, f, lat, h = found
        if self._bridged[i]:
            return Cut(False, float("nan"), float("nan"), 0.0, 0.0, "dropout", i)
        if fov is not None and not fov.contains(lat, h):
            return Cut(False, float("nan"), float("nan"), 0.0, 0.0, "out of view", i)
        q = self._q[i] + f * (self._q[i + 1] - self._q[i])
        g = self._g[i] + f * (self._g[i + 1] - self._g[i])
        return Cut(True, lat, h, float(q), float(g), "", i)

    def _cut_in(self, frame: Pose, lo: int, hi: int):
        """(segment, fraction, lateral, height) of the cut nearest the origin among points lo..hi-1, or None."""
        p = self._p[lo:hi]
        if len(p) < 2:
            return None
        R, o = frame.R, frame.p
        s = (p - o) @ R[:, 0]                       # signed distance from the laser plane
        a, b = s[:-1], s[1:]
        cross = np.flatnonzero(((a <= 0.0) & (b > 0.0)) | ((a >= 0.0) & (b < 0.0)))
        if len(cross) == 0:
            return None
        f = a[cross] / (a[cross] - b[cross])
        x = p[cross] + f[:, None] * (p[cross + 1] - p[cross])
        local = (x - o) @ R                          # into the measuring frame
        k = int(np.argmin(local[:, 1] ** 2 + local[:, 2] ** 2))
        return lo + int(cross[k]), float(f[k]), float(local[k, 1]), float(local[k, 2])
