"""The report's PNG plots (matplotlib, Agg backend), decimated so a 60 000-cycle run renders in seconds.

Long signals are reduced to at most ``BINS`` bins: each bin keeps its min and max (drawn as a band, so a
one-cycle spike stays visible) and its mean (drawn as the line). Paths are thinned by stride.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from gateway.record.rundata import RunData

from . import figures

BINS = 1500
DPI = 100


def _mpl():
    import matplotlib
    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt
    return plt


def envelope(x: np.ndarray, y: np.ndarray, bins: int = BINS):
    """(x, y_min, y_max, y_mean) in at most `bins` bins of consecutive samples (all samples if fewer)."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    n = len(x)
    if n <= 2 * bins:
        return x, y, y, y
    k = int(math.ceil(n / bins))
    m = n // k * k
    xs = x[:m].reshape(-1, k)
    ys = y[:m].reshape(-1, k)
    with np.errstate(all="ignore"):
        out = (xs.mean(axis=1), np.nanmin(ys, axis=1), np.nanmax(ys, axis=1), np.nanmean(ys, axis=1))
    if m < n:
        tail = y[m:]
        out = tuple(np.append(a, v) for a, v in zip(out, (x[m:].mean(), np.nanmin(tail), np.nanmax(tail),
                                                           np.nanmean(tail))))
    return out


def _band(ax, x, y, label, color=None, scale=1.0, gap=None):
    """y over x as a line (with its min/max envelope where decimated); ``gap``: a jump in x larger than this
    separates stretches (two seams), which are drawn apart, not joined by a line."""
    x, y = np.asarray(x), np.asarray(y)
    pieces = [(x, y)]
    if gap is not None and len(x) > 1:
        cuts = np.flatnonzero(np.diff(x) > gap) + 1
        pieces = list(zip(np.split(x, cuts), np.split(y, cuts)))
    line = None
    for xs, ys in pieces:
        if not len(xs):
            continue
        xe, lo, hi, mean = envelope(xs, ys)
        kw = {"color": line.get_color()} if line is not None else {"color": color}
        line_k, = ax.plot(xe, mean * scale, lw=0.9, label=label if line is None else None, **kw)
        line = line or line_k
        if len(xe) < len(xs):
            ax.fill_between(xe, lo * scale, hi * scale, color=line.get_color(), alpha=0.25, lw=0)
    return line


def _broken(points: np.ndarray, gap: float) -> np.ndarray:
    """A polyline with NaN rows where consecutive points are further apart than ``gap`` (separate seams)."""
    if len(points) < 2:
        return points
    cuts = np.flatnonzero(np.linalg.norm(np.diff(points, axis=0), axis=1) > gap) + 1
    return np.insert(points.astype(float), cuts, np.nan, axis=0)


SEAM_GAP = 0.005     # m: seam points (or weld samples) further apart than this belong to different seams


def _thin(a: np.ndarray, n: int = 4000) -> np.ndarray:
    step = max(1, len(a) // n)
    return a[::step]


def _save(fig, path: Path) -> Path:
    # fixed margins: tight_layout costs more than drawing the plot
    w, h = fig.get_size_inches()
    fig.subplots_adjust(left=0.9 / w, right=1 - 0.25 / w, bottom=0.55 / h, top=1 - 0.4 / h, hspace=0.35)
    fig.savefig(path, dpi=DPI)
    _mpl().close(fig)
    return path


def plot_path(data: RunData, path: Path) -> Path:
    """TCP path against the seam, top view (x–y) and side view (x–z), world frame, mm."""
    plt = _mpl()
    c = data.cycles
    fig, axes = plt.subplots(2, 1, figsize=(10, 8))
    arc = c["arc_on"].astype(bool)
    truth = data.truth["world"] if data.truth and data.truth.get("world") is not None else None
    if truth is not None:
        truth = _broken(truth, SEAM_GAP)
    for ax, (i, j, title) in zip(axes, ((0, 1, "top view (x–y)"), (0, 2, "side view (x–z)"))):
        if truth is not None:
            ax.plot(truth[:, i] * 1e3, truth[:, j] * 1e3, color="0.6", lw=5, alpha=0.5, label="seam (truth)")
        nominal = c["p_cmd"] - c["correction"]
        ax.plot(_thin(nominal[:, i]) * 1e3, _thin(nominal[:, j]) * 1e3, color="C2", lw=0.8, ls=":",
                label="program path (nominal)")
        ax.plot(_thin(c["p_cmd"][:, i]) * 1e3, _thin(c["p_cmd"][:, j]) * 1e3, color="C0", lw=1.0,
                label="TCP commanded")
        ax.plot(_thin(c["p_act"][:, i]) * 1e3, _thin(c["p_act"][:, j]) * 1e3, color="C3", lw=1.0, ls="--",
                label="TCP actual")
        if arc.any():
            pa = c["p_act"][arc]
            ax.plot(_thin(pa[:, i]) * 1e3, _thin(pa[:, j]) * 1e3, ".", ms=1.5, color="C1", label="arc on")
        ax.set_xlabel("x (mm)")
        ax.set_ylabel(("y" if j == 1 else "z") + " (mm)")
        ax.set_title(f"TCP path, {title}")
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(True, lw=0.3)
    axes[0].legend(fontsize=8, loc="best")
    return _save(fig, path)


def plot_tracking(data: RunData, path: Path) -> Path:
    """Tracking error along the weld (with truth), else the correction applied, vs path distance."""
    plt = _mpl()
    fig, axes = plt.subplots(2, 1, figsize=(10, 6), sharex=True)
    e = figures.tracking_errors(data) if data.truth and data.truth.get("world") is not None else None
    what = "tracking error (TCP − true seam)"
    if e is None:
        e = figures.correction_components(data)
        what = "seam correction applied (no ground truth)"
    if e is None:
        for ax in axes:
            ax.text(0.5, 0.5, "no arc-on cycles", ha="center", va="center", transform=ax.transAxes)
    else:
        s = e["s"] * 1e3 if np.isfinite(e["s"]).any() else data.cycles["t"][e["rows"]]
        xlabel = "path distance (mm)" if np.isfinite(e["s"]).any() else "time (s)"
        for ax, key in zip(axes, ("lateral", "height")):
            _band(ax, s, e[key], key, scale=1e3, gap=SEAM_GAP * 1e3 if np.isfinite(e["s"]).any() else None)
            ax.set_ylabel(f"{key} (mm)")
            ax.axhline(0.0, color="0.5", lw=0.5)
            ax.grid(True, lw=0.3)
        axes[-1].set_xlabel(xlabel)
    axes[0].set_title(what)
    return _save(fig, path)


def plot_joints(data: RunData, path: Path, key: str) -> Path:
    """Per joint over time: following error (mrad) or motor torque (% of rated, from link torque)."""
    plt = _mpl()
    c, meta = data.cycles, data.meta
    names = meta["joint_names"]
    n = len(names)
    fig, axes = plt.subplots(n, 1, figsize=(10, 1.6 * n + 1), sharex=True)
    axes = np.atleast_1d(axes)
    t = c["t"]
    gear, rated = meta.get("gear_ratio"), meta.get("rated_torque_motor")
    for j, ax in enumerate(axes):
        if key == "following_error":
            _band(ax, t, c["following_error"][:, j], names[j], scale=1e3)
            ax.set_ylabel("mrad")
        elif gear and rated:
            _band(ax, t, c["tau_act"][:, j] / gear[j] / rated[j], names[j], scale=100.0)
            ax.set_ylabel("% rated")
        else:
            _band(ax, t, c["tau_act"][:, j], names[j])
            ax.set_ylabel("N·m (link)")
        ax.text(0.01, 0.85, names[j], transform=ax.transAxes, fontsize=8)
        ax.grid(True, lw=0.3)
    axes[-1].set_xlabel("time (s)")
    axes[0].set_title("joint following error" if key == "following_error"
                      else ("motor torque (link torque / gear ratio, % of rated)" if gear and rated
                            else "joint torque (link side)"))
    return _save(fig, path)


def plot_bus(data: RunData, path: Path) -> Path:
    plt = _mpl()
    c = data.cycles
    fig, ax = plt.subplots(figsize=(10, 3.5))
    loads = figures.bus_loads(data)
    if loads is None:
        _band(ax, c["t"], c["bus_bits"].astype(float), "bits per cycle (nominal)")
        ax.set_ylabel("bits per cycle")
        ax.set_title("bus use per cycle (no bitrate given)")
    else:
        _band(ax, c["t"], loads[1], "worst-case stuffing", color="C1", scale=100.0)
        _band(ax, c["t"], loads[0], "nominal", color="C0", scale=100.0)
        ax.axhline(100.0, color="C3", lw=0.8, ls="--", label="capacity")
        ax.set_ylabel("bus load (%)")
        ax.set_title(f"bus load per cycle at {data.meta['bitrate'] / 1e3:g} kbit/s")
    ax.set_xlabel("time (s)")
    ax.grid(True, lw=0.3)
    ax.legend(fontsize=8)
    return _save(fig, path)


def plot_cycle_time(data: RunData, path: Path) -> Path:
    plt = _mpl()
    c = data.cycles
    ct = c["compute_time"][np.isfinite(c["compute_time"])] * 1e6
    fig, ax = plt.subplots(figsize=(8, 3.5))
    if len(ct):
        ax.hist(ct, bins=100, color="C0")
        ax.set_yscale("log")
        per = figures._period(c["t"]) * 1e6
        if math.isfinite(per):
            ax.axvline(per, color="C3", ls="--", lw=0.8, label=f"cycle period {per:g} µs")
            ax.legend(fontsize=8)
    else:
        ax.text(0.5, 0.5, "no compute times recorded", ha="center", va="center", transform=ax.transAxes)
    ax.set_xlabel("controller compute time per cycle (µs)")
    ax.set_ylabel("cycles")
    ax.set_title("cycle time")
    ax.grid(True, lw=0.3)
    return _save(fig, path)


PLOTS = {
    "tcp_path": ("tcp_path.png", plot_path, "TCP path against the seam (top and side view)"),
    "tracking": ("tracking.png", plot_tracking, "tracking error along the weld"),
    "following_error": ("following_error.png", lambda d, p: plot_joints(d, p, "following_error"),
                        "joint following errors over time"),
    "torque": ("torque.png", lambda d, p: plot_joints(d, p, "torque"), "motor torques over time"),
    "bus_load": ("bus_load.png", plot_bus, "bus load per cycle"),
    "cycle_time": ("cycle_time.png", plot_cycle_time, "cycle-time histogram"),
}


def write_plots(data: RunData, folder: Path) -> dict[str, str]:
    """All plots into folder/plots/; returns name → path relative to folder."""
    out = Path(folder) / "plots"
    out.mkdir(exist_ok=True)
    done = {}
    if data.n_cycles == 0:
        return done
    for name, (fname, fn, _) in PLOTS.items():
        fn(data, out / fname)
        done[name] = f"plots/{fname}"
    return done
