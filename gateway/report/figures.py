"""The figures of a run (report.json), computed from RunData's arrays.

Definitions (what a test recomputes from run.mcap):
- following error per joint: the drives' following error (DriveStatus.following_error, rad); max = max |e|,
  RMS over all cycles;
- torque per joint: /joint_states effort (N·m, link side); peak = max |τ|; the motor's share in % of its
  rated torque is |τ| / gear ratio / rated torque;
- TCP deviation of a move: |p_act − p_cmd| (/tcp/actual vs /tcp/command) over the cycles of the move
  (CycleInfo.move = the move's index, t_start ≤ t ≤ t_end to 0.1 µs); MOVL line deviation: distance of p_act − correction
  from the straight line through the nominal command (p_cmd − correction) at the move's first and last
  cycle on its line segment;
- tracking error (with ground truth): over the cycles with the arc on whose nearest point on the true seam
  lies inside it, e = p_act − nearest seam point, split into lateral and height in the seam frame (x along
  the seam, z = the torch axis away from the workpiece made normal to x, y = z × x); max and p95 of |·|;
- bus load per cycle: bus bits / (bitrate · the cycle's period), nominal and with worst-case stuffing.
"""
from __future__ import annotations

import math

import numpy as np

from gateway.record.messages import SEGMENTS, STATE_FAULT, STATE_FAULT_REACTION, STATE_NAMES
from gateway.record.layout import cia402_state
from gateway.record.rundata import RunData

from .geometry import line_distances, nearest_on_polyline, rotation_angles, seam_frames

REPORT_FORMAT = "hil-gateway run report 1"


def stats(x: np.ndarray, p95: bool = False) -> dict | None:
    """max |x|, RMS (and p95 of |x|) of the finite values; None when there are none."""
    x = np.asarray(x, float).reshape(-1)
    x = x[np.isfinite(x)]
    if not len(x):
        return None
    a = np.abs(x)
    out = {"max": float(a.max()), "rms": float(np.sqrt(np.mean(x * x)))}
    if p95:
        out["p95"] = float(np.percentile(a, 95))
    return out


def _period(t: np.ndarray) -> float:
    return float(np.median(np.diff(t))) if len(t) > 1 else math.nan


def cycle_periods(t: np.ndarray) -> np.ndarray:
    """Each cycle's period: the time to the next cycle (the median for the last one)."""
    if len(t) < 2:
        return np.full(len(t), math.nan)
    dt = np.diff(t)
    return np.append(dt, np.median(dt))


def build(data: RunData, summary: dict | None = None) -> dict:
    """The report.json dict (NaN-free: missing figures are None)."""
    summary = dict(summary or {})
    c, meta = data.cycles, data.meta
    names = list(meta["joint_names"])
    t = c["t"]
    n = len(t)
    period = _period(t)
    duration = float(t[-1] - t[0]) if n > 1 else 0.0
    wall = summary.get("wall_seconds")
    if wall is None and n > 1 and np.isfinite(c["wall"][[0, -1]]).all():
        wall = float(c["wall"][-1] - c["wall"][0])     # the same span as duration_sim_s
    totals = {
        "cycles": n,
        "cycle_period_s": period,
        "duration_sim_s": duration,
        "duration_wall_s": wall,
        "real_time_factor": (duration / wall) if wall else None,
        "compute_time_s": _compute_stats(c["compute_time"], period),
        "following_error_rad": {nm: stats(c["following_error"][:, j]) for j, nm in enumerate(names)},
        "torque_Nm": _torques(c, meta, names),
        "tracking": tracking(data),
        "seam_frames": _seam_stats(data),
        "late_frames": int(c["late_frames"].sum()),     # TPDOs after their deadline, set-points after their SYNC
        "faults": faults(data),
        "stop_reason": summary.get("stop_reason"),
        "bus": bus(data),
    }
    report = {
        "format": REPORT_FORMAT,
        "run": {k: meta.get(k) for k in ("robot", "joint_names", "nodes", "channel", "bitrate", "created",
                                          "world_frame")}
               | {"epoch_s": meta.get("epoch_ns", 0) / 1e9, "t_start_s": float(t[0]) if n else None,
                  "files": data.log.get("files"), "can_frames": data.log.get("can_frames"),
                  "can_timestamps_held": data.log.get("can_clamped")},
        "summary": summary,
        "totals": totals,
        "moves": [move_figures(data, m) for m in data.moves],
        "events": data.events,
    }
    return clean(report)


def clean(x):
    """JSON-safe copy: numpy scalars to Python, NaN/inf to None."""
    if isinstance(x, dict):
        return {str(k): clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [clean(v) for v in x]
    if isinstance(x, np.ndarray):
        return clean(x.tolist())
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        v = float(x)
        return v if math.isfinite(v) else None
    if isinstance(x, (np.bool_,)):
        return bool(x)
    return x


def _compute_stats(ct: np.ndarray, period: float) -> dict | None:
    ct = ct[np.isfinite(ct)]
    if not len(ct):
        return None
    return {"mean": float(ct.mean()), "p50": float(np.percentile(ct, 50)), "p99": float(np.percentile(ct, 99)),
            "max": float(ct.max()),
            "over_period": int(np.count_nonzero(ct > period)) if math.isfinite(period) else None}


def _torques(c, meta, names) -> dict:
    out = {}
    gear, rated = meta.get("gear_ratio"), meta.get("rated_torque_motor")
    for j, nm in enumerate(names):
        tau = c["tau_act"][:, j]
        s = stats(tau)
        if s is None:
            out[nm] = None
            continue
        d = {"peak": s["max"], "rms": s["rms"]}
        if gear and rated:
            d["motor_peak_percent_rated"] = 100.0 * s["max"] / gear[j] / rated[j]
        out[nm] = d
    return out


def _seam_stats(data: RunData) -> dict:
    s = data.seam
    valid = s["valid"].astype(bool)
    return {"count": int(len(valid)), "valid": int(valid.sum()), "invalid": int((~valid).sum()),
            "latency_s": stats(s["t"] - s["t_capture"]) if len(valid) else None,
            "sensor_error_m": sensor_error(data)}


def sensor_error(data: RunData) -> dict | None:
    """Measured minus true deviation per frame, where the truth has the frame's capture time."""
    tr = data.truth
    if not tr or tr.get("t") is None or not len(data.seam["t"]):
        return None
    ft, tt = data.seam["t_capture"], tr["t"]
    order = np.argsort(tt)
    tt_s = tt[order]
    i = np.clip(np.searchsorted(tt_s, ft), 0, len(tt_s) - 1)
    j = np.clip(i - 1, 0, len(tt_s) - 1)
    pick = np.where(np.abs(tt_s[j] - ft) < np.abs(tt_s[i] - ft), j, i)
    ok = (np.abs(tt_s[pick] - ft) <= 1e-6) & data.seam["valid"].astype(bool)
    if not ok.any():
        return None
    k = order[pick[ok]]
    return {"matched": int(ok.sum()),
            "lateral": stats(data.seam["lateral"][ok] - tr["lateral"][k], p95=True),
            "height": stats(data.seam["height"][ok] - tr["height"][k], p95=True)}


def tracking(data: RunData) -> dict:
    """Tracking figures: against ground truth where given, and the corrections applied."""
    c = data.cycles
    arc = c["arc_on"].astype(bool)
    out: dict = {"arc_on_cycles": int(arc.sum()), "against": None, "error_m": None,
                 "correction_m": correction_stats(data)}
    tr = data.truth
    if tr and tr.get("world") is not None and arc.any():
        e = tracking_errors(data)
        if e is not None:
            out["against"] = "ground truth"
            out["error_m"] = {"lateral": stats(e["lateral"], True), "height": stats(e["height"], True),
                              "total": stats(e["total"], True), "cycles": int(len(e["rows"]))}
    if out["against"] is None:
        out["note"] = "no ground truth given: only the corrections applied are reported"
    return out


def tracking_errors(data: RunData) -> dict | None:
    """Per arc-on cycle on the seam: rows, path distance, lateral/height/total error (m)."""
    c = data.cycles
    rows = np.flatnonzero(c["arc_on"].astype(bool))
    if not len(rows):
        return None
    W = data.truth["world"]
    P = c["p_act"][rows]
    foot, seg, u = nearest_on_polyline(P, W)
    inside = ~(((seg == 0) & (u <= 0.0)) | ((seg == len(W) - 2) & (u >= 1.0)))
    if not inside.any():
        return None
    rows, P, foot, seg = rows[inside], P[inside], foot[inside], seg[inside]
    tangent = W[seg + 1] - W[seg]
    _, y, z = seam_frames(tangent, c["R_act"][rows][:, :, 2])
    e = P - foot
    return {"rows": rows, "s": c["path_distance"][rows], "lateral": np.einsum("ij,ij->i", e, y),
            "height": np.einsum("ij,ij->i", e, z), "total": np.linalg.norm(e, axis=1)}


def correction_components(data: RunData) -> dict | None:
    """The correction of each arc-on cycle split into lateral and height along the nominal path."""
    c = data.cycles
    rows = np.flatnonzero(c["arc_on"].astype(bool))
    if len(rows) < 2:
        return None
    nominal = c["p_cmd"] - c["correction"]
    tangent = np.gradient(nominal, axis=0)[rows]
    moving = np.linalg.norm(tangent, axis=1) > 1e-12
    rows, tangent = rows[moving], tangent[moving]
    if not len(rows):
        return None
    _, y, z = seam_frames(tangent, c["R_cmd"][rows][:, :, 2])
    corr = c["correction"][rows]
    return {"rows": rows, "s": c["path_distance"][rows], "lateral": np.einsum("ij,ij->i", corr, y),
            "height": np.einsum("ij,ij->i", corr, z), "total": np.linalg.norm(corr, axis=1)}


def correction_stats(data: RunData) -> dict | None:
    k = correction_components(data)
    if k is None:
        return None
    return {"lateral": stats(k["lateral"], True), "height": stats(k["height"], True),
            "total": stats(k["total"], True)}


def faults(data: RunData) -> dict:
    """Drive faults (entries into fault reaction / fault, from the statuswords) and error events."""
    c = data.cycles
    state = cia402_state(c["statusword"])
    bad = (state == STATE_FAULT) | (state == STATE_FAULT_REACTION)
    entries = []
    nodes, names = data.meta["nodes"], data.meta["joint_names"]
    for j in range(bad.shape[1] if bad.ndim == 2 else 0):
        col = bad[:, j]
        starts = np.flatnonzero(col & ~np.concatenate([[False], col[:-1]]))
        for k in starts:
            entries.append({"t": float(c["t"][k]), "node": int(nodes[j]), "joint": names[j],
                            "state": STATE_NAMES[int(state[k, j])],
                            "statusword": f"0x{int(c['statusword'][k, j]):04X}",
                            "error_code": f"0x{int(c['error_code'][k, j]):04X}"})
    entries.sort(key=lambda e: e["t"])
    errors = [e for e in data.events if e.get("level") == "error"]
    return {"count": len(entries), "drives": entries, "error_events": len(errors),
            "cycles_in_fault": int(bad.any(axis=1).sum()) if bad.ndim == 2 else 0}


def bus_loads(data: RunData) -> tuple[np.ndarray, np.ndarray] | None:
    """Per-cycle bus load (fraction), nominal and worst-case stuffing; None without a bitrate."""
    br = data.meta.get("bitrate")
    if not br:
        return None
    per = cycle_periods(data.cycles["t"])
    return data.cycles["bus_bits"] / (br * per), data.cycles["bus_bits_worst"] / (br * per)


def bus(data: RunData) -> dict:
    c = data.cycles
    out = {"bitrate": data.meta.get("bitrate"), "frames": int(c["frames"].sum()),
           "boot_frames": data.log.get("boot_frames"),
           "frames_per_cycle_mean": float(c["frames"].mean()) if len(c["frames"]) else None,
           "bits_per_cycle_mean": float(c["bus_bits"].mean()) if len(c["frames"]) else None}
    loads = bus_loads(data)
    if loads is not None and len(loads[0]):
        nom, worst = loads
        out.update(load_mean=float(np.nanmean(nom)), load_max=float(np.nanmax(nom)),
                   load_worst_mean=float(np.nanmean(worst)), load_worst_max=float(np.nanmax(worst)),
                   cycles_over_capacity=int(np.count_nonzero(nom > 1.0)),
                   cycles_over_capacity_worst=int(np.count_nonzero(worst > 1.0)))
    else:
        out["note"] = "no bitrate given: bus load not computed"
    return out


TIME_SLACK = 1e-7        # s: times read back from a record are whole ns


def move_rows(data: RunData, m: dict) -> np.ndarray:
    """The cycles of a move: its index, and t_start ≤ t ≤ t_end (to TIME_SLACK)."""
    c = data.cycles
    t_end = m["t_end"] if m["t_end"] is not None and math.isfinite(m["t_end"]) else math.inf
    return np.flatnonzero((c["move"] == m["index"]) & (c["t"] >= m["t_start"] - TIME_SLACK)
                          & (c["t"] <= t_end + TIME_SLACK))


def move_figures(data: RunData, m: dict) -> dict:
    c = data.cycles
    rows = move_rows(data, m)
    d = dict(m)
    t_end = m["t_end"]
    d["duration_s"] = (t_end - m["t_start"]) if t_end is not None and math.isfinite(t_end) else None
    d["cycles"] = int(len(rows))
    d["tcp_deviation_m"] = stats(np.linalg.norm(c["p_act"][rows] - c["p_cmd"][rows], axis=1)) if len(rows) else None
    d["orientation_deviation_rad"] = stats(rotation_angles(c["R_act"][rows], c["R_cmd"][rows])) if len(rows) else None
    d["following_error_max_rad"] = float(np.abs(c["following_error"][rows]).max()) if len(rows) else None
    d["line_deviation_m"] = None
    if m["kind"] == "MOVL" and len(rows):
        seg = c["segment"][rows]
        on_line = rows[seg == SEGMENTS["line"]] if (seg == SEGMENTS["line"]).any() else rows
        nominal = c["p_cmd"][on_line] - c["correction"][on_line]
        actual = c["p_act"][on_line] - c["correction"][on_line]
        d["line_deviation_m"] = stats(line_distances(actual, nominal[0], nominal[-1]))
        d["line_deviation_cycles"] = int(len(on_line))
    d["command_line_deviation_max_m"] = m.get("max_line_deviation") if m["kind"] == "MOVL" else None
    return d
