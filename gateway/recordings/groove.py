"""Butt and V-groove extractor: the groove between two plate surfaces; the seam is its root or centre.

See ``EXTRACTORS.md`` for the algorithm, its parameters and how it fails.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .lines import MAD_TO_SIGMA, Line, angle_between, fit_tls, intersect, median_filter, noise_sigma, ransac, rms
from .msgtypes import JointType
from .seampoint import SeamPoint


@dataclass(frozen=True)
class GrooveParams:
    window: float | None = None       # m: look for the groove only within |y| <= window (None: whole profile)
    smooth: int = 9                   # points of the running median that suppresses spatter and speckle
    inlier_tol: float = 0.2e-3        # m: least plate-surface tolerance; raised to noise_factor * sigma
    noise_factor: float = 3.0
    min_depth: float = 0.3e-3         # m: least depth below the plate surfaces that counts as groove
    min_width: float = 0.5e-3         # m: narrower dips are texture or spatter
    max_width: float = 30e-3          # m: wider is not a groove (a step, a missing plate)
    plate_span: float = 10e-3         # m: how much plate beside each edge is used to fit its surface
    plate_min_points: int = 10        # per side
    max_plate_tilt_deg: float = 30.0  # plate surfaces more inclined than this to y are not plates
    max_plate_angle_deg: float = 10.0 # the two plates are this parallel, at most
    gap_factor: float = 3.0           # a spacing this many times the median spacing is missing data
    missing_butt: float = 0.5         # a groove with this fraction of its points missing is a butt gap
    flank_contrast: float = 10.0      # a V flank's height extent over its rms scatter, at least, to use its line
    iterations: int = 300
    seed: int = 0


class GrooveExtractor:
    """``GrooveExtractor(params)(y, z) -> SeamPoint`` for butt (gap) and V-groove joints."""

    joint_type = JointType.V_GROOVE

    def __init__(self, params: GrooveParams | None = None):
        self.params = params or GrooveParams()

    def __call__(self, y: np.ndarray, z: np.ndarray) -> SeamPoint:
        prm = self.params
        ok = np.isfinite(y) & np.isfinite(z)
        if prm.window is not None:
            ok &= np.abs(y) <= prm.window
        order = np.argsort(y[ok], kind="stable")
        ys, zr = y[ok][order], z[ok][order]
        n = len(ys)
        if n < 3 * prm.plate_min_points:
            return SeamPoint.invalid(JointType.V_GROOVE, f"{n} points: too few for two plates and a groove")
        sigma = noise_sigma(zr)
        self._sigma = sigma
        zs = median_filter(zr, prm.smooth)
        tol = max(prm.inlier_tol, prm.noise_factor * sigma)
        p = np.column_stack([ys, zs])

        plates = self._plates(p, tol)
        if not plates:
            return SeamPoint.invalid(JointType.V_GROOVE, "no plate surface found")
        # depth below every plate surface: a point on either plate is ~0 there, a groove point is below both
        residual = np.array([line.z_at(ys) - zs for line in plates])
        depth = residual.min(axis=0)
        nearest = np.abs(residual).min(axis=0)
        # the smoothed profile is quieter than the raw points: measure its scatter about the plates and
        # set the groove threshold from that, else a shallow groove in noisy data is only found in part
        sigma_s = MAD_TO_SIGMA * float(np.median(nearest[nearest <= tol])) if (nearest <= tol).any() else sigma
        tol_s = max(prm.inlier_tol, prm.noise_factor * sigma_s)
        on_plate = nearest <= tol_s
        thr = max(prm.min_depth, tol_s)

        candidates = self._candidates(ys, depth, thr)
        if not candidates:
            return SeamPoint.invalid(JointType.V_GROOVE, "no groove below the plate surfaces")
        best = max(candidates, key=lambda c: c["score"])
        y_l, y_r = best["y_l"], best["y_r"]
        width = y_r - y_l
        if width < prm.min_width:
            return SeamPoint.invalid(JointType.V_GROOVE, f"groove {width * 1e3:.2f} mm wide: narrower than "
                                     f"{prm.min_width * 1e3:.2f} mm")
        if width > prm.max_width:
            return SeamPoint.invalid(JointType.V_GROOVE, f"groove {width * 1e3:.1f} mm wide: wider than "
                                     f"{prm.max_width * 1e3:.1f} mm")

        left = on_plate & (ys < y_l) & (ys >= y_l - prm.plate_span)
        right = on_plate & (ys > y_r) & (ys <= y_r + prm.plate_span)
        n_l, n_r = int(left.sum()), int(right.sum())
        if min(n_l, n_r) < prm.plate_min_points:
            return SeamPoint.invalid(JointType.V_GROOVE, f"plate beside the groove too short ({n_l} left, "
                                     f"{n_r} right points; {prm.plate_min_points} needed)")
        plate_l, plate_r = fit_tls(p[left]), fit_tls(p[right])

        inside = (ys > y_l) & (ys < y_r)
        spacing = float(np.median(np.diff(ys)))
        expected = max(1.0, width / spacing)
        missing = float(np.clip(1.0 - inside.sum() / expected, 0.0, 1.0))
        if missing >= prm.missing_butt or inside.sum() < 5:
            joint = JointType.BUTT
            lateral = 0.5 * (y_l + y_r)
            height = 0.5 * float(plate_l.z_at(lateral) + plate_r.z_at(lateral))
            contrast = 1.0
            root_detail = None
        else:
            joint = JointType.V_GROOVE
            raw = np.column_stack([ys, zr])
            lateral, height, y_l, y_r, root_detail = self._root(raw, inside, depth, y_l, y_r,
                                                                  (plate_l, plate_r), tol)
            width = y_r - y_l
            contrast = float(1.0 - np.exp(-max(0.0, best["depth"] - thr) / max(tol_s, 1e-12)))

        fit = float(np.sqrt(np.mean(np.concatenate([plate_l.distance(p[left]), plate_r.distance(p[right])]) ** 2)))
        support = min(1.0, min(n_l, n_r) / (2.0 * prm.plate_min_points))
        quality = float(support * contrast * max(0.0, 1.0 - fit / tol_s))
        return SeamPoint(True, float(lateral), float(height), quality, joint, float(width), "",
                         {"plates": (plate_l, plate_r), "edges": (y_l, y_r), "depth": best["depth"],
                          "missing": missing, "sigma": sigma, "sigma_smoothed": sigma_s, "tolerance": tol_s, "root": root_detail,
                          "candidates": len(candidates), "points": n})

    def _plates(self, p: np.ndarray, tol: float) -> list[Line]:
        """Up to two near-parallel, near-horizontal plate surfaces (two when the plates are offset)."""
        prm = self.params
        rng = np.random.default_rng(prm.seed)
        max_tilt = np.radians(prm.max_plate_tilt_deg)
        plates: list[Line] = []
        remaining = np.arange(len(p))
        for _ in range(4):                     # a few tries: a steep flank or clamp may win a round
            if len(remaining) < prm.plate_min_points:
                break
            found = ransac(p[remaining], tol, rng, prm.iterations, prm.plate_min_points)
            if found is None:
                break
            line, inl = found
            remaining = remaining[~inl]
            if line.tilt() > max_tilt:
                continue
            if plates and np.degrees(angle_between(plates[0], line)) > prm.max_plate_angle_deg:
                continue
            plates.append(line)
            if len(plates) == 2:
                break
        return plates

    def _candidates(self, ys: np.ndarray, depth: np.ndarray, thr: float) -> list[dict]:
        """What lies between two consecutive plate points: groove points below the plates, or a hole.

        Stretches before the first or after the last plate point are not between two plates and are
        not candidates.
        """
        prm = self.params
        below = depth > thr
        dy = np.diff(ys)
        spacing = float(np.median(dy))
        hole = dy > prm.gap_factor * max(spacing, 1e-12)      # hole[i]: no data between points i and i+1
        plate = np.flatnonzero(~below)
        holes_before = np.concatenate([[0], np.cumsum(hole)])   # holes among pairs 0..k-1
        pa, pb = plate[:-1], plate[1:]
        n_holes = holes_before[pb] - holes_before[pa]
        out = []
        for a, b in zip(pa[(pb - pa > 1) | (n_holes > 0)], pb[(pb - pa > 1) | (n_holes > 0)]):
            groove = np.arange(a + 1, b)
            y_l = ys[a] if hole[a] else 0.5 * (ys[a] + ys[a + 1])
            y_r = ys[b] if hole[b - 1] else 0.5 * (ys[b - 1] + ys[b])
            hole_width = float(dy[a:b][hole[a:b]].sum())
            area = float(depth[groove].sum() * spacing)
            # a hole's depth is unknown; count it as deep as it is wide (a square butt gap)
            out.append({"y_l": float(y_l), "y_r": float(y_r), "score": area + hole_width ** 2,
                        "depth": float(depth[groove].max()) if len(groove) else float("nan")})
        return out

    def _root(self, raw, inside, depth, y_l, y_r, plates, tol):
        """Root of a V where its two flank lines meet, and the edges where the flanks meet the plates.

        The flanks are fitted (RANSAC) on the raw points, as the running median rounds the V's tip and
        edges. Falls back to the deepest point, and the coarse edges, when the flanks do not fit.
        """
        prm = self.params
        idx = np.flatnonzero(inside)
        k = idx[int(np.argmax(depth[idx]))]
        # the tip itself is rounded by the sensor's spot and belongs to both flanks: leave it out
        tip = max(2, prm.smooth // 2)
        left, right = idx[idx <= k - tip], idx[idx >= k + tip]
        rng = np.random.default_rng(prm.seed + 1)
        if len(left) >= 5 and len(right) >= 5:
            # tighter than the plates' tolerance: near the tip the other flank is within a plate tolerance
            ftol = max(1e-5, prm.noise_factor * self._sigma)
            fl = ransac(raw[left], ftol, rng, prm.iterations, 3)
            fr = ransac(raw[right], ftol, rng, prm.iterations, 3)
            if (fl is not None and fr is not None and np.degrees(angle_between(fl[0], fr[0])) >= 10.0
                    and self._flank_ok(fl, raw[left], prm) and self._flank_ok(fr, raw[right], prm)):
                root = intersect(fl[0], fr[0])
                if root is not None and y_l <= root[0] <= y_r:
                    edges = [intersect(plates[0], fl[0]), intersect(plates[1], fr[0])]
                    width = y_r - y_l
                    e_l = edges[0][0] if edges[0] is not None and abs(edges[0][0] - y_l) < width / 2 else y_l
                    e_r = edges[1][0] if edges[1] is not None and abs(edges[1][0] - y_r) < width / 2 else y_r
                    return float(root[0]), float(root[1]), float(e_l), float(e_r), (fl[0], fr[0])
        # flanks too short or too noisy to extrapolate to their intersection: the depth-weighted centre,
        # and the median height of the deeper half of the groove
        w = np.clip(depth[idx], 0.0, None)
        centre = float(np.sum(w * raw[idx, 0]) / np.sum(w)) if w.sum() > 0 else float(raw[k, 0])
        deep = idx[depth[idx] >= 0.5 * depth[k]]
        return centre, float(np.median(raw[deep, 1])), y_l, y_r, None

    @staticmethod
    def _flank_ok(fit, pts, prm) -> bool:
        """A flank good enough to extrapolate: enough inliers, and a height extent well above its scatter."""
        line, inl = fit
        if inl.sum() < 5:
            return False
        extent = float(np.ptp(pts[inl] @ line.direction))
        return extent * np.sin(line.tilt()) >= prm.flank_contrast * max(rms(line, pts[inl]), 1e-9)
