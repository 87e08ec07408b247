"""Fillet-joint extractor: two plate surfaces meeting at an inside corner; the seam is the corner.

See ``EXTRACTORS.md`` for the algorithm, its parameters and how it fails.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .lines import angle_between, fit_tls, intersect, noise_sigma, ransac, rms
from .msgtypes import JointType
from .seampoint import SeamPoint


@dataclass(frozen=True)
class FilletParams:
    inlier_tol: float = 0.2e-3        # m: least RANSAC tolerance; raised to 3 sigma of the estimated noise
    noise_factor: float = 3.0         # tolerance = max(inlier_tol, noise_factor * sigma)
    min_points: int = 10              # per plate surface
    min_angle_deg: float = 20.0       # least angle between the plates (else the corner is ill defined)
    max_angle_deg: float = 160.0      # most angle (as seen between the two surfaces' directions)
    side_fraction: float = 0.9        # each surface's inliers on its own side of the corner, at least
    margin: float = 0.1               # the corner may lie this fraction of the profile span outside it
    iterations: int = 300             # RANSAC samples per line
    seed: int = 0                     # RANSAC is seeded: the same profile gives the same result


class FilletExtractor:
    """``FilletExtractor(params)(y, z) -> SeamPoint``; y lateral, z height, m, in the measuring frame."""

    joint_type = JointType.FILLET

    def __init__(self, params: FilletParams | None = None):
        self.params = params or FilletParams()

    def __call__(self, y: np.ndarray, z: np.ndarray) -> SeamPoint:
        prm = self.params
        ok = np.isfinite(y) & np.isfinite(z)
        p = np.column_stack([y[ok], z[ok]])
        n = len(p)
        if n < 2 * prm.min_points:
            return SeamPoint.invalid(JointType.FILLET, f"{n} points, fewer than two surfaces of {prm.min_points}")
        sigma = noise_sigma(p[:, 1])
        tol = max(prm.inlier_tol, prm.noise_factor * sigma)
        rng = np.random.default_rng(prm.seed)
        first = ransac(p, tol, rng, prm.iterations, prm.min_points)
        if first is None:
            return SeamPoint.invalid(JointType.FILLET, "no straight surface found")
        line1, in1 = first
        rest = np.flatnonzero(~in1)
        second = ransac(p[rest], tol, rng, prm.iterations, prm.min_points)
        if second is None:
            return SeamPoint.invalid(JointType.FILLET, "only one surface found")
        line2, in2_rest = second
        in2 = np.zeros(n, bool)
        in2[rest[in2_rest]] = True

        angle = np.degrees(angle_between(line1, line2))      # acute, 0..90
        if angle < prm.min_angle_deg:
            return SeamPoint.invalid(JointType.FILLET, f"surfaces {angle:.1f} deg apart: no corner")
        corner = intersect(line1, line2)
        if corner is None:
            return SeamPoint.invalid(JointType.FILLET, "surfaces parallel: no corner")

        # each surface must lie on one side of the corner, and the corner must open towards the sensor
        u = []
        for line, mask in ((line1, in1), (line2, in2)):
            t = (p[mask] - corner) @ line.direction
            side = np.sign(np.median(t))
            if side == 0 or np.mean(np.sign(t) == side) < prm.side_fraction:
                return SeamPoint.invalid(JointType.FILLET, "a surface runs across the corner: not two plates")
            u.append(side * line.direction)
        included = np.degrees(np.arccos(np.clip(u[0] @ u[1], -1.0, 1.0)))
        if included > prm.max_angle_deg:
            return SeamPoint.invalid(JointType.FILLET, f"plates {included:.1f} deg apart: nearly flat, no corner")
        if (u[0] + u[1])[1] <= 0:
            return SeamPoint.invalid(JointType.FILLET, "the corner points towards the sensor (an outside edge)")
        span = p[:, 0].max() - p[:, 0].min()
        if not (p[:, 0].min() - prm.margin * span <= corner[0] <= p[:, 0].max() + prm.margin * span):
            return SeamPoint.invalid(JointType.FILLET, "the corner lies outside the profile")

        # refit each surface on its own side of the corner only: near the corner the other surface's
        # points are within tolerance too and would tilt the line
        for _ in range(2):
            d1 = (p - corner) @ (u[0])
            d2 = (p - corner) @ (u[1])
            in1 = (np.abs(line1.distance(p)) <= tol) & (d1 > d2)
            in2 = (np.abs(line2.distance(p)) <= tol) & (d2 >= d1)
            if min(in1.sum(), in2.sum()) < prm.min_points:
                return SeamPoint.invalid(JointType.FILLET, "too few points on one side of the corner")
            line1, line2 = fit_tls(p[in1]), fit_tls(p[in2])
            corner = intersect(line1, line2)
            if corner is None:
                return SeamPoint.invalid(JointType.FILLET, "surfaces parallel: no corner")
        inliers = in1 | in2
        fit_rms = float(np.sqrt((rms(line1, p[in1]) ** 2 * in1.sum() + rms(line2, p[in2]) ** 2 * in2.sum())
                                / inliers.sum()))
        support = min(1.0, min(in1.sum(), in2.sum()) / (4.0 * prm.min_points))
        quality = float(inliers.mean() * support * max(0.0, 1.0 - fit_rms / tol))
        return SeamPoint(True, float(corner[0]), float(corner[1]), quality, JointType.FILLET, 0.0, "",
                         {"lines": (line1, line2), "included_angle_deg": float(included), "sigma": sigma,
                          "tolerance": tol, "inliers": (int(in1.sum()), int(in2.sum())), "points": n})
