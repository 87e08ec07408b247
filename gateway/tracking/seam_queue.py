"""SeamQueue: measured seam offsets keyed by path distance, and the filtered offset at any distance.

Each entry is where the sensor saw the seam: its path distance d (m) and its offset from the nominal
path there, a world vector (m). The sensor looks ahead, so the queue is filled tens of mm ahead of the
torch and read at the torch; what it holds at the torch no longer changes when new frames come in.

Filtering, in order:
1. Spatter: an entry further from the running median of its ``median_width`` neighbours (by d) than
   ``spatter_k`` times the median such distance in the window (kept within ``spatter_min`` ..
   ``spatter_max``) is dropped. Spatter hits single profiles; the median of 9 is not moved by them, and
   the threshold follows the sensor's own noise (about 6 sigma).
2. A local straight-line fit over the inliers within ``window`` centred on the asked distance, weighted
   by the tricube kernel, gives the offset and its slope d(offset)/dd there. The kernel's weight goes to
   zero smoothly at the window's edges, so offset and slope change smoothly as the torch moves (a plain
   window jumps by a profile's share each time one enters or leaves, and the rate bound would turn those
   jumps into velocity spikes). The window reaches ahead of the torch as well as behind it, which only
   a look-ahead sensor allows: a step in the seam becomes an S-shaped ramp about the window's width,
   centred on the step, the best any continuous torch path can do (it cannot follow a step with an error
   below half the step), and the noise is averaged over every profile in the window.
3. Where the window lacks data on one side (a dropout, the end of what the sensor has seen):
   a gap up to ``bridge`` long between data is bridged by a straight line; beyond the last data the
   offset is held and extrapolated along its slope for up to ``bridge``; before the first data (the
   first look-ahead of a seam, which the sensor could not see from the start point) the first offset is
   held back for up to ``lead_in``. Beyond that the seam is lost and the estimate says so.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

FIT, BRIDGE, EXTRAPOLATE, LEAD_IN, LOST = "fit", "bridge", "extrapolate", "lead-in", "lost"


class TrackerError(ValueError):
    """A tracker (or its queue) set up with values that cannot work; one line."""


@dataclass(frozen=True)
class QueueOptions:
    median_width: int = 9           # entries in the running median (odd)
    spatter_k: float = 5.0          # threshold = spatter_k × median distance from the running median ...
    spatter_min: float = 0.1e-3     # m ... but at least this
    spatter_max: float = 0.5e-3     # m ... and at most this
    window: float = 6e-3            # m of path: width of the centred line fit
    min_points: int = 5             # inliers needed each side of the asked distance for a fit
    bridge: float = 10e-3           # m: longest dropout bridged, and how far the offset is extrapolated
    lead_in: float = 50e-3          # m: how far the first offset is held back towards the seam start

    def __post_init__(self):
        if self.median_width < 1 or self.median_width % 2 == 0:
            raise TrackerError(f"median_width {self.median_width} must be a positive odd number of entries")
        if not 0 < self.spatter_min <= self.spatter_max:
            raise TrackerError(f"spatter_min {self.spatter_min!r} m must be > 0 and <= spatter_max {self.spatter_max!r} m")
        if not self.window > 0 or self.min_points < 1:
            raise TrackerError(f"window {self.window!r} m must be > 0 and min_points {self.min_points!r} >= 1")
        for name in ("spatter_k", "bridge", "lead_in"):
            if not getattr(self, name) >= 0:
                raise TrackerError(f"{name} {getattr(self, name)!r} m must be >= 0")


@dataclass(frozen=True)
class Estimate:
    kind: str                       # FIT, BRIDGE, EXTRAPOLATE, LEAD_IN, or LOST
    offset: np.ndarray              # (3,) m, world (zeros when LOST)
    slope: np.ndarray               # (3,) d offset / d d
    last: float                     # m: the last inlier's d at or before the asked distance (nan if none)
    next: float                     # m: the first inlier's d after it (nan if none)


REUSE = 5e-5            # m of path over which a fit is evaluated again rather than recomputed


class SeamQueue:
    """Entries sorted by path distance; old ones pruned behind the torch."""

    def __init__(self, options: QueueOptions | None = None):
        self.options = options or QueueOptions()
        self._d = np.empty(0)
        self._v = np.empty((0, 3))
        self._r = np.empty(0)          # distance from the running median; nan until its neighbours are all in
        self._rp = np.empty(0)         # the same at the ends of the data (a partial neighbourhood); nan: not known
        self._cap = 0
        self._n = 0
        self.added = 0
        self._memo = None           # (added, at, Estimate) of the last fit, see estimate()

    def __len__(self) -> int:
        return self._n

    @property
    def d(self) -> np.ndarray:
        return self._d[:self._n]

    @property
    def values(self) -> np.ndarray:
        return self._v[:self._n]

    def add(self, d: float, offset) -> None:
        if self._n == self._cap:
            cap = max(256, 2 * self._cap)
            nd, nv, nr, nrp = np.empty(cap), np.empty((cap, 3)), np.full(cap, np.nan), np.full(cap, np.nan)
            n = self._n
            nd[:n], nv[:n], nr[:n], nrp[:n] = self._d[:n], self._v[:n], self._r[:n], self._rp[:n]
            self._d, self._v, self._r, self._rp, self._cap = nd, nv, nr, nrp, cap
        n = self._n
        h = self.options.median_width // 2
        if n == 0 or d >= self._d[n - 1]:
            i = n
        else:                                    # a frame seen slightly behind the last: keep the order
            i = int(self._d[:n].searchsorted(d, "right"))
            for a in (self._d, self._v, self._r, self._rp):
                a[i + 1:n + 1] = a[i:n].copy()
        self._d[i], self._v[i], self._r[i] = d, offset, np.nan
        self._r[max(i - h, 0):i + h + 1] = np.nan      # their running medians change
        self._rp[max(i - h, 0):i + h + 1] = np.nan
        self._n += 1
        self.added += 1

    def prune(self, before: float) -> None:
        """Drop entries with d < before."""
        k = int(self._d[:self._n].searchsorted(before, "left"))
        if k:
            for a in (self._d, self._v, self._r, self._rp):
                a[:self._n - k] = a[k:self._n].copy()
            self._n -= k
            self._rp[:self.options.median_width // 2] = np.nan    # the new first entries: fewer neighbours

    # ---- filtering ----------------------------------------------------------------------------------------
    def _residuals(self, i0: int, i1: int) -> np.ndarray:
        """Distances of entries i0..i1-1 from the median of their ``median_width`` neighbours. Kept once
        the neighbourhood is complete (entries at the torch never change); at the ends of the data the
        neighbourhood is what there is, kept until an entry comes or goes within it."""
        n, h = self._n, self.options.median_width // 2
        out = self._r[i0:i1].copy()
        todo = (np.isnan(out)).nonzero()[0]
        if not len(todo):
            return out
        todo += i0
        v = self._v
        full = todo[(todo >= h) & (todo + h < n)]
        if len(full):
            if len(full) <= 2 and not np.isnan(v[int(full[0]) - h:int(full[-1]) + h + 1]).any():
                # usually the one entry that came into a window: the median of its 2h+1 neighbours is their
                # middle value, the same as np.median's (an odd count), sorted in Python at a tenth of the cost
                med = np.array([[sorted(col)[h] for col in v[i - h:i + h + 1].T.tolist()] for i in full.tolist()])
                dist = np.linalg.norm(v[full] - med, axis=1)
            else:
                lo, hi = int(full[0]), int(full[-1]) + 1
                med = np.median(sliding_window_view(v[lo - h:hi + h], 2 * h + 1, axis=0), axis=-1)
                dist = np.linalg.norm(v[full] - med[full - lo], axis=1)
            self._r[full] = dist
            out[full - i0] = dist
        rp = self._rp
        for i in todo[(todo < h) | (todo + h >= n)].tolist():
            r = rp[i]
            if r != r:                             # nan: not known for this neighbourhood
                a, b = max(i - h, 0), min(i + h + 1, n)
                r = rp[i] = float(np.linalg.norm(v[i] - np.median(v[a:b], axis=0)))
            out[i - i0] = r
        return out

    def inliers(self, lo: float, hi: float) -> tuple[np.ndarray, np.ndarray]:
        """(d, offsets) of the entries in [lo, hi] that are not spatter."""
        n = self._n
        d, v = self._d[:n], self._v[:n]
        i0 = int(d.searchsorted(lo, "left"))
        i1 = int(d.searchsorted(hi, "right"))
        if i1 <= i0:
            return d[i0:i0], v[i0:i0]
        r = self._residuals(i0, i1)
        o = self.options
        keep = r <= min(max(o.spatter_k * _median(r), o.spatter_min), o.spatter_max)
        return d[i0:i1][keep], v[i0:i1][keep]

    def estimate(self, at: float) -> Estimate:
        """The filtered offset at path distance ``at``.

        The torch moves microns a cycle and frames come every few cycles: while no frame has come and ``at``
        stays within REUSE of the last fit, the fit's line is evaluated at ``at`` rather than fitted again
        (the line is the fit's own first-order expansion; over 50 µm of path its error is below 1e-8 m). Every
        kind but LOST is such a line in ``at`` (a bridge, an extrapolation, a held lead-in); LOST is always
        worked out afresh, so a stop is never decided on a reused estimate."""
        memo = self._memo
        if memo is not None and memo[0] == self.added and abs(at - memo[1]) <= REUSE:
            e = memo[2]
            return Estimate(e.kind, e.offset + e.slope * (at - memo[1]), e.slope, e.last, e.next)
        e = self._estimate(at)
        self._memo = (self.added, at, e) if e.kind != LOST else None
        return e

    def _estimate(self, at: float) -> Estimate:
        o = self.options
        half = o.window / 2
        d, v = self.inliers(at - half, at + half)
        left = int(d.searchsorted(at, "right"))         # d is sorted: how many are <= at
        right = len(d) - left
        if left >= o.min_points and right >= o.min_points:
            off, slope = _line(d, v, at, half)
            return Estimate(FIT, off, slope, float(d[left - 1]), float(d[left]))
        # one side short of data: find where the data around ``at`` ends and starts
        a = self._edge(at, before=True)
        b = self._edge(at, before=False)
        zero = np.zeros(3)
        if a is not None and b is not None and b - a <= o.bridge:
            va, _ = self._end_fit(a, before=True)
            vb, _ = self._end_fit(b, before=False)
            slope = (vb - va) / (b - a) if b > a else zero
            return Estimate(BRIDGE, va + slope * (at - a), slope, a, b)
        if a is not None and at - a <= o.bridge:
            va, sa = self._end_fit(a, before=True)
            return Estimate(EXTRAPOLATE, va + sa * (at - a), sa, a, np.nan if b is None else b)
        if a is None and b is not None and b - at <= o.lead_in:
            vb, _ = self._end_fit(b, before=False)
            return Estimate(LEAD_IN, vb, zero, np.nan, b)
        return Estimate(LOST, zero, zero, np.nan if a is None else a, np.nan if b is None else b)

    def _edge(self, at: float, before: bool) -> float | None:
        """The d of the nearest inlier at/before (or after) ``at``, searching outwards in steps."""
        o = self.options
        step = max(o.window, 1e-3)
        reach = o.bridge + o.lead_in + step
        lo, hi = (at - step, at) if before else (at, at + step)
        while True:
            d, _ = self.inliers(lo, hi)
            d = d[d <= at] if before else d[d > at]
            if len(d):
                return float(d[-1] if before else d[0])
            if (at - lo if before else hi - at) >= reach:
                return None
            if before:
                lo, hi = lo - step, lo
            else:
                lo, hi = hi, hi + step

    def _end_fit(self, edge: float, before: bool) -> tuple[np.ndarray, np.ndarray]:
        """Offset and slope at the end of the data: a line through the window of inliers ending at edge."""
        w = self.options.window
        d, v = self.inliers(edge - w, edge) if before else self.inliers(edge, edge + w)
        if len(d) < 2 or np.ptp(d) <= 0:
            return (v[-1] if before else v[0]).copy(), np.zeros(3)
        return _line(d, v, edge, w * (1.0 + 1e-9))


def _median(r: np.ndarray) -> float:
    """float(np.median(r)) of a 1-D array, by sorting in Python where it has no nan (a window's hundred
    residuals: np.median's own overhead is most of its cost); the same value, np.median's mean of the two
    middle values included."""
    if np.isnan(r).any():
        return float(np.median(r))
    x = sorted(r.tolist())
    n = len(x)
    if n % 2:
        return x[n // 2]
    return (x[n // 2 - 1] + x[n // 2]) / 2.0


def _line(d: np.ndarray, v: np.ndarray, at: float, half: float) -> tuple[np.ndarray, np.ndarray]:
    """Tricube-weighted least-squares line through (d, v) per component: (value, slope) at ``at``;
    points ``half`` or further from ``at`` weigh nothing."""
    x = d - at
    w = np.clip(1.0 - np.abs(x / half) ** 3, 0.0, None) ** 3
    sw = float(w.sum())
    if sw <= 0:
        return v.mean(axis=0), np.zeros(3)
    xm = float(w @ x) / sw
    vm = w @ v / sw
    sxx = float(w @ ((x - xm) ** 2))
    if sxx <= 1e-18 * sw:
        return vm, np.zeros(3)
    slope = (w * (x - xm)) @ (v - vm) / sxx
    return vm - slope * xm, slope
