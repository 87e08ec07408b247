"""Straight lines in a 2-D profile: total-least-squares fits, RANSAC, a robust noise estimate.

A line is held in normal form ``n·p = c`` with ``|n| = 1``, so vertical lines (a wall seen edge-on) are
as well represented as horizontal ones; distances are perpendicular, as the sensor's noise is not
purely in z once the surface is inclined.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

MAD_TO_SIGMA = 1.4826


@dataclass(frozen=True)
class Line:
    n: np.ndarray     # unit normal (ny, nz)
    c: float          # offset: n·p = c

    @property
    def direction(self) -> np.ndarray:
        return np.array([-self.n[1], self.n[0]])

    def distance(self, p: np.ndarray) -> np.ndarray:
        """Signed perpendicular distance of points p (N×2)."""
        return p @ self.n - self.c

    def z_at(self, y) -> np.ndarray:
        """z of the line at lateral y (the line must not be vertical)."""
        return (self.c - self.n[0] * np.asarray(y, dtype=float)) / self.n[1]

    def tilt(self) -> float:
        """Angle to the lateral (y) axis, rad, in [0, pi/2]."""
        d = self.direction
        return float(np.arctan2(abs(d[1]), abs(d[0])))


def angle_between(a: Line, b: Line) -> float:
    """Acute angle between two lines, rad, in [0, pi/2]."""
    cos = abs(float(a.direction @ b.direction))
    return float(np.arccos(min(1.0, cos)))


def intersect(a: Line, b: Line) -> np.ndarray | None:
    """The intersection point, or None for (near) parallel lines."""
    m = np.vstack([a.n, b.n])
    det = np.linalg.det(m)
    if abs(det) < 1e-9:
        return None
    return np.linalg.solve(m, np.array([a.c, b.c]))


def fit_tls(p: np.ndarray) -> Line:
    """Total-least-squares line through points p (N×2, N >= 2)."""
    centre = p.mean(axis=0)
    q = p - centre
    _, vecs = np.linalg.eigh(q.T @ q)
    n = vecs[:, 0]                      # eigenvector of the smallest eigenvalue: the normal
    if n[1] < 0 or (n[1] == 0 and n[0] < 0):
        n = -n                          # a fixed sign, so "above the line" means n·p > c for flat lines
    return Line(n, float(n @ centre))


def rms(line: Line, p: np.ndarray) -> float:
    return float(np.sqrt(np.mean(line.distance(p) ** 2))) if len(p) else float("nan")


SCORE_POINTS = 256        # RANSAC scores candidate lines on at most this many points, evenly spread


def ransac(p: np.ndarray, tol: float, rng: np.random.Generator, iterations: int = 200,
           min_inliers: int = 2) -> tuple[Line, np.ndarray] | None:
    """Robust line through p: MSAC over random point pairs, then two TLS refits on the inliers.

    Candidates are scored on an evenly spread subset of the points (cost grows with points x samples);
    the refits use all of them.

    Returns the line and the inlier mask, or None if no line has ``min_inliers`` points within ``tol``.
    """
    n = len(p)
    if n < max(2, min_inliers):
        return None
    i = rng.integers(0, n, iterations)
    j = rng.integers(0, n, iterations)
    keep = i != j
    i, j = i[keep], j[keep]
    if not len(i):
        return None
    d = p[j] - p[i]
    length = np.hypot(d[:, 0], d[:, 1])
    ok = length > 0
    i, j, d, length = i[ok], j[ok], d[ok], length[ok]
    if not len(i):
        return None
    normals = np.stack([-d[:, 1], d[:, 0]], axis=1) / length[:, None]
    offsets = np.einsum("kd,kd->k", normals, p[i])
    sub = p[::max(1, n // SCORE_POINTS)]
    dist = np.abs(sub @ normals.T - offsets)                   # subset × samples
    cost = np.minimum(dist, tol) ** 2                          # MSAC: inliers cost their residual, outliers tol²
    best = int(np.argmin(cost.sum(axis=0)))
    inliers = np.abs(p @ normals[best] - offsets[best]) <= tol
    if inliers.sum() < max(2, min_inliers):
        return None
    line = fit_tls(p[inliers])
    for _ in range(2):
        inliers = np.abs(line.distance(p)) <= tol
        if inliers.sum() < max(2, min_inliers):
            return None
        line = fit_tls(p[inliers])
    return line, inliers


def noise_sigma(z: np.ndarray) -> float:
    """Robust estimate of the point noise from second differences along the scan (MAD based).

    Second differences cancel the slope of straight stretches, and the median ignores the few
    corners and spatter points, so this measures the sensor noise rather than the shape.
    """
    if len(z) < 5:
        return 0.0
    d2 = z[2:] - 2 * z[1:-1] + z[:-2]
    return float(MAD_TO_SIGMA * np.median(np.abs(d2 - np.median(d2))) / np.sqrt(6.0))


def median_filter(z: np.ndarray, window: int) -> np.ndarray:
    """Running median over ``window`` points (odd), shrinking at the ends."""
    if window <= 1 or len(z) < 3:
        return z.copy()
    half = window // 2
    padded = np.pad(z, half, mode="edge")
    view = np.lib.stride_tricks.sliding_window_view(padded, 2 * half + 1)
    return np.median(view, axis=1)
