"""The figures a welder asks for: how far the torch was from the seam along the weld.

Torch-to-seam error: each actual TCP position (FK of the drives' true link angles) against the true
seam, the polyline of the recording's ground truth (``/seam/truth_world``), split along that seam's
measuring axes into lateral (y, across the seam in the plate) and height (z, along the plate normal).
Each TCP sample is matched to the nearest point of the true seam; samples that fall before its first or
after its last point are left out (no truth there), and ``coverage`` says how many were kept.
RMS, maximum and 95th percentile are of the absolute error, lateral and height separately and of
their combined distance.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin


class MetricsError(ValueError):
    """Figures that cannot be computed (no truth, no samples); one line."""


@dataclass(frozen=True)
class ErrorFigures:
    rms: float          # m
    max: float          # m, of |error|
    p95: float          # m, 95th percentile of |error|
    n: int

    @classmethod
    def of(cls, e) -> "ErrorFigures":
        a = np.abs(np.asarray(e, dtype=float))
        if a.size == 0:
            return cls(float("nan"), float("nan"), float("nan"), 0)
        return cls(float(np.sqrt(np.mean(a * a))), float(a.max()), float(np.percentile(a, 95)), int(a.size))

    def to_dict(self, unit: float = 1e-3) -> dict:
        """In mm by default (what a welder reads)."""
        return {"rms": self.rms / unit, "max": self.max / unit, "p95": self.p95 / unit, "n": self.n}


@dataclass(frozen=True)
class SeamErrors:
    t: np.ndarray             # s, the samples kept
    index: np.ndarray         # their indices in the arrays given (to look up e.g. the path distance)
    s: np.ndarray             # m along the true seam polyline (from its first point)
    lateral: np.ndarray       # m, signed: + is to the measuring frame's y (left of travel)
    height: np.ndarray        # m, signed: + is away from the workpiece
    coverage: float           # share of the samples asked about that had truth

    @property
    def distance(self) -> np.ndarray:
        return np.hypot(self.lateral, self.height)

    def figures(self) -> dict[str, ErrorFigures]:
        return {"lateral": ErrorFigures.of(self.lateral), "height": ErrorFigures.of(self.height),
                "total": ErrorFigures.of(self.distance)}

    def to_dict(self) -> dict:
        """report.json form: figures in mm, and the coverage."""
        return {k: f.to_dict() for k, f in self.figures().items()} | {"coverage": self.coverage}


class TrueSeam:
    """The true seam: points M×3 (m, world) in seam order, each with its axes (M×3×3: columns x along the
    seam, y lateral, z height)."""

    def __init__(self, points, axes):
        self.points = np.asarray(points, dtype=float)
        self.axes = np.asarray(axes, dtype=float)
        if self.points.ndim != 2 or self.points.shape[1] != 3 or len(self.points) < 2:
            raise MetricsError(f"true seam: points have shape {self.points.shape}, expected M×3 with M >= 2")
        if self.axes.shape != (len(self.points), 3, 3):
            raise MetricsError(f"true seam: axes have shape {self.axes.shape}, expected ({len(self.points)}, 3, 3)")
        seg = np.diff(self.points, axis=0)
        self._len = np.linalg.norm(seg, axis=1)
        self._s = np.concatenate([[0.0], np.cumsum(self._len)])

    @classmethod
    def from_track(cls, track) -> "TrueSeam":
        """From a made recording: /seam/truth_world for the points, /seam/sensor_pose for the axes (or the
        polyline's direction and the world's z where the recording has no poses)."""
        truth = getattr(track, "truth", None)
        if truth is None or truth.world is None:
            raise MetricsError(f"{track.path}: the recording has no ground truth (/seam/truth_world)")
        pts = truth.world
        if track.pose is not None and len(track.pose) == len(pts) and np.isfinite(track.pose).all():
            q = track.pose[:, 3:]
            axes = np.array([pin.Quaternion(w, x, y, z).toRotationMatrix() for x, y, z, w in q])
            return cls(pts, axes)
        return cls.from_points(pts)

    @classmethod
    def from_points(cls, points, up=(0.0, 0.0, 1.0)) -> "TrueSeam":
        """Axes from the polyline itself: x along it, z towards ``up`` (made normal to x), y = z × x."""
        pts = np.asarray(points, dtype=float)
        x = np.gradient(pts, axis=0)
        x /= np.linalg.norm(x, axis=1, keepdims=True)
        up = np.asarray(up, dtype=float)
        z = up - (x @ up)[:, None] * x
        z /= np.linalg.norm(z, axis=1, keepdims=True)
        y = np.cross(z, x)
        return cls(pts, np.stack([x, y, z], axis=2))

    def errors(self, t, positions, mask=None) -> SeamErrors:
        """Torch-to-seam errors of TCP ``positions`` (N×3, m) at times ``t``; ``mask`` picks the samples to
        judge (e.g. arc on)."""
        t = np.asarray(t, dtype=float).reshape(-1)
        p = np.asarray(positions, dtype=float)
        if p.shape != (len(t), 3):
            raise MetricsError(f"positions have shape {p.shape}, expected ({len(t)}, 3)")
        sel = np.ones(len(t), bool) if mask is None else np.asarray(mask, dtype=bool)
        idx = np.flatnonzero(sel)
        if len(idx) == 0:
            raise MetricsError("no samples to judge (none with the arc on?)")
        keep, s_out, lat, hei = [], [], [], []
        a, b = self.points[:-1], self.points[1:]
        ab = b - a
        L2 = np.where(self._len > 0, self._len ** 2, 1.0)
        hint = None
        for k in idx:
            lo, hi = (0, len(a)) if hint is None else (max(hint - 200, 0), min(hint + 200, len(a)))
            i, f, raw = _nearest(p[k], a[lo:hi], ab[lo:hi], L2[lo:hi])
            i += lo
            if hint is not None and (i == lo and lo > 0 or i == hi - 1 and hi < len(a)):
                i, f, raw = _nearest(p[k], a, ab, L2)    # left the window: search it all
            hint = i
            if i == 0 and raw < 0.0 or i == len(a) - 1 and raw > 1.0:
                continue                                 # beyond an end of the true seam
            e = p[k] - (a[i] + f * ab[i])
            R = self.axes[i]
            keep.append(k)
            s_out.append(self._s[i] + f * self._len[i])
            lat.append(float(e @ R[:, 1]))
            hei.append(float(e @ R[:, 2]))
        keep = np.array(keep, dtype=int)
        return SeamErrors(t[keep], keep, np.array(s_out), np.array(lat), np.array(hei), len(keep) / len(idx))


def _nearest(p, a, ab, L2):
    """(segment, fraction clipped to 0..1, fraction unclipped) of the polyline point nearest to p."""
    f = np.einsum("ij,ij->i", p - a, ab) / L2
    fc = np.clip(f, 0.0, 1.0)
    x = a + fc[:, None] * ab
    d2 = np.einsum("ij,ij->i", p - x, p - x)
    i = int(np.argmin(d2))
    return i, float(fc[i]), float(f[i])
