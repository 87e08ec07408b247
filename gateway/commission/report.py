"""The commissioning report: text for people (stdout), JSON for machines, PNG plots and CSV traces.

``write_report(result, folder)`` writes ``commission.json``, ``velocity_step.png``, ``position_step.png`` and
one CSV per test (``<test>.csv``: time, command, position, velocity, torque, statusword, motor side, SI).
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from gateway.commission import analysis as an
from gateway.commission.session import CommissionResult, PositionTest, VelocityTest

TESTS = ("velocity_before", "position_before", "velocity_after", "position_after")


class ReportError(OSError):
    """A report folder that cannot be written; one line."""


# ---- text ------------------------------------------------------------------------------------------------

def _f(x, fmt: str, unit: str = "", scale: float = 1.0) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "—"
    return f"{x * scale:{fmt}}{(' ' + unit) if unit else ''}"


def _ms(t: float) -> str:
    return _f(t, ".1f", "ms", 1e3) if math.isfinite(t) else "not settled"


def _row(label: str, *cells: str, width: int = 38, col: int = 24) -> str:
    return f"  {label:<{width}}" + "".join(f"{c:<{col}}" for c in cells).rstrip()


def text_report(r: CommissionResult, bus: str = "") -> str:
    out = []
    ident = r.identity
    out.append(f"Commissioning of node {r.node}{' on ' + bus if bus else ''}: {r.robot} {r.joint or '?'}")
    if ident is not None:
        s, t = ident.scaling, ident.drive_train
        out += ["", "Identity",
                _row("device type", f"0x{ident.device_type:08X} (CiA {ident.profile})"),
                _row("vendor, product, revision", f"0x{ident.vendor_id:08X}, 0x{ident.product_code:08X}, "
                                                  f"0x{ident.revision:08X}"),
                _row("serial number", f"0x{ident.serial:08X}"),
                _row("device name", ident.device_name),
                _row("hardware, firmware", f"{ident.hardware_version}, {ident.software_version}"),
                _row("axis name", ident.axis_name),
                _row("factor group", f"{s.increments_per_motor_turn:.0f} increments/turn, gear {s.gear_ratio:g}:1, "
                                     f"rated {s.rated_torque:.4g} N·m, {s.rated_current:.4g} A"),
                _row("drive train (0x2010)", f"gear {t.gear_stiffness:.4g} N·m/rad, {t.gear_damping:.4g} N·m·s/rad; "
                                             f"motor {t.motor_inertia:.4g} kg·m², {t.torque_constant:g} N·m/A, "
                                             f"{t.rated_current:.4g}/{t.peak_current:.4g} A; friction "
                                             f"{t.coulomb_friction:g} N·m + {t.viscous_friction:g} N·m·s/rad")]
    if r.limits:
        out += ["", f"Limits from {r.robot} (written, read back)"]
        for s in r.limits:
            si = math.degrees(s.si) if s.unit.startswith("rad") and "/s" not in s.unit else s.si
            shown = f"{si:.6g}°" if s.unit == "rad" else f"{si:.6g} {s.unit}"
            out.append(_row(f"{s.key} {s.name}", f"{s.value}", shown, width=56, col=14))
    if math.isfinite(r.start_position):
        out += ["", f"Axis enabled at {math.degrees(r.start_position):.3f}°: left its position by "
                    f"{math.degrees(r.sag):.4f}° when the brake opened, back in its position window after "
                    f"{r.sag_recovery * 1e3:.0f} ms"]
    tuned = r.velocity_after is not None
    head = ("before", f"after (target {r.tuning.target:g} Hz)") if tuned else ("measured",)
    vb, va = r.velocity_before, r.velocity_after
    if vb is not None:
        out += ["", _row("Velocity step (CSV), motor side", *head)]
        out += _velocity_rows(vb, va)
    pb, pa = r.position_before, r.position_after
    if pb is not None:
        out += ["", _row("Position step (CSP, feed-forward off)", *head)]
        out += _position_rows(pb, pa)
    if r.settings_before is not None:
        out += ["", _row("Loop settings", *(("before", "after") if tuned else ("",)))]
        b, a = r.settings_before, r.settings_after
        rows = (("0x2000 position loop gain", "pos_kp", ".4g", "1/s", 1.0),
                ("0x2001 velocity loop gain", "vel_kp", ".4g", "N·m·s/rad", 1.0),
                ("0x2002 velocity integral time", "vel_ti", ".4g", "ms", 1e3),
                ("0x2003 current loop bandwidth", "current_bw", ".4g", "Hz", 1.0),
                ("0x2004 velocity feed-forward", "vel_ff_gain", ".3g", "", 1.0),
                ("0x2006 velocity filter", "vel_filter_tc", ".3g", "ms", 1e3))
        for label, name, fmt, unit, scale in rows:
            cells = [_f(getattr(b, name), fmt, unit, scale)]
            if tuned and a is not None:
                cells.append(_f(getattr(a, name), fmt, unit, scale))
            out.append(_row(label, *cells))
    if r.tuning is not None:
        t = r.tuning
        m = t.model.train
        out += ["", f"Tuning for {t.target:g} Hz ± {t.tolerance:.0%} (-3 dB of the velocity loop)",
                f"  model: PI on two masses, J = {m.inertia:.4g} kg·m² identified (link load {m.load_inertia_link:.4g} "
                f"kg·m²), gear anti-resonance {m.antiresonance:.1f} Hz",
                f"  reachable: crossover at most {t.max_crossover:.2f} Hz ({t.limited_by}), {t.max_bandwidth:.2f} Hz"]
        for i, a in enumerate(t.attempts, 1):
            out.append(f"  attempt {i}: crossover {a.crossover:.3f} Hz, model {a.predicted:.2f} Hz, "
                       f"measured {a.measured:.2f} Hz ({a.measured / t.target - 1:+.1%})")
        if t.attempts:
            out.append(f"  {'met' if t.met else 'NOT met'}: {t.measured:.2f} Hz measured for {t.target:g} Hz")
    stored = 'yes (0x1010:01 = "save")' if r.stored else "no (run with --store to keep them)"
    out += ["", f"Stored in the node: {stored}"]
    if r.dcf is not None:
        out.append(f"DCF: {r.dcf}")
    out.append(f"Session: {r.sim_time:.2f} s of SYNC time, {r.wall_time:.2f} s wall")
    return "\n".join(out)


def _velocity_rows(b: VelocityTest, a: VelocityTest | None) -> list[str]:
    tests = [b] + ([a] if a is not None else [])

    def row(label, fn):
        return _row(label, *(fn(t) for t in tests))
    return [
        row("step", lambda t: f"{t.plan.amplitude:.3g} rad/s"),
        row("rise time 10-90 %", lambda t: _ms(t.figures.rise_time)),
        row("overshoot", lambda t: f"{t.figures.overshoot:.1%}"),
        row("settling time 2 %", lambda t: _ms(t.figures.settling_time)),
        row("bandwidth -3 dB", lambda t: _f(t.bandwidth, ".2f", "Hz")),
        row("peaking", lambda t: f"{20 * math.log10(t.peak[1]):+.1f} dB at {t.peak[0]:.1f} Hz"),
        row("anti-resonance seen", lambda t: _f(t.notch, ".1f", "Hz")),
        row("inertia (torque / accel.)", lambda t: f"{t.inertia:.4g} kg·m²"),
        row("  spread over the 4 steps", lambda t: f"±{(max(t.inertias) - min(t.inertias)) / 2 / t.inertia:.1%}"),
    ]


def _position_rows(b: PositionTest, a: PositionTest | None) -> list[str]:
    tests = [b] + ([a] if a is not None else [])

    def row(label, fn):
        return _row(label, *(fn(t) for t in tests))
    rows = [
        row("step", lambda t: f"{t.step_increments} inc"),
        row("rise time 10-90 %", lambda t: _ms(t.figures.rise_time)),
        row("overshoot", lambda t: f"{t.figures.overshoot:.1%}"),
        row("settling time 2 %", lambda t: _ms(t.figures.settling_time)),
        row("steady-state error", lambda t: f"{t.steady_state_error_increments:.0f} inc"),
        row("bandwidth -3 dB", lambda t: _f(t.bandwidth, ".2f", "Hz")),
        row("loop torque / friction", lambda t: f"{t.plan.friction_ratio:.1f}"),
    ]
    if any(t.plan.friction_ratio < 2.0 for t in tests):
        rows.append("  (below 2 the step is close to the breakaway friction: part of what it shows is stick-slip)")
    return rows


# ---- JSON ------------------------------------------------------------------------------------------------

def _velocity_dict(t: VelocityTest) -> dict:
    return {"plan": {"amplitude_rad_s": t.plan.amplitude, "dwell_s": t.plan.dwell, "direction": t.plan.direction},
            "figures": t.figures.as_dict(), "bandwidth_hz": _num(t.bandwidth),
            "peak": {"frequency_hz": t.peak[0], "magnitude": t.peak[1]}, "antiresonance_seen_hz": _num(t.notch),
            "inertia_kg_m2": t.inertia, "inertia_per_step_kg_m2": list(t.inertias),
            "settings": t.settings.as_dict()}


def _position_dict(t: PositionTest) -> dict:
    return {"plan": {"amplitude_rad": t.plan.amplitude, "amplitude_increments": t.step_increments,
                     "dwell_s": t.plan.dwell, "direction": t.plan.direction,
                     "friction_ratio": _num(t.plan.friction_ratio), "velocity_feed_forward": "off"},
            "figures": t.figures.as_dict(), "steady_state_error_increments": t.steady_state_error_increments,
            "bandwidth_hz": _num(t.bandwidth), "settings": t.settings.as_dict()}


def report_dict(r: CommissionResult) -> dict:
    d = {"node": r.node, "robot": r.robot, "joint": r.joint,
         "identity": r.identity.as_dict() if r.identity is not None else None,
         "limits": [s.as_dict() for s in r.limits],
         "start_position_rad": _num(r.start_position), "sag_rad": _num(r.sag), "sag_recovery_s": _num(r.sag_recovery),
         "settings_before": r.settings_before.as_dict() if r.settings_before else None,
         "settings_after": r.settings_after.as_dict() if r.settings_after else None,
         "velocity_before": _velocity_dict(r.velocity_before) if r.velocity_before else None,
         "position_before": _position_dict(r.position_before) if r.position_before else None,
         "velocity_after": _velocity_dict(r.velocity_after) if r.velocity_after else None,
         "position_after": _position_dict(r.position_after) if r.position_after else None,
         "tuning": None, "stored": r.stored, "dcf": str(r.dcf) if r.dcf else None,
         "sim_time_s": r.sim_time, "wall_time_s": r.wall_time,
         "units": "SI, motor side (rad, rad/s, N·m, kg·m²) unless a key says link or increments"}
    if r.tuning is not None:
        t = r.tuning
        m = t.model.train
        d["tuning"] = {
            "target_hz": t.target, "tolerance": t.tolerance, "met": t.met, "measured_hz": _num(t.measured),
            "max_crossover_hz": t.max_crossover, "max_bandwidth_hz": t.max_bandwidth, "limited_by": t.limited_by,
            "model": {"inertia_kg_m2": m.inertia, "motor_inertia_kg_m2": m.motor_inertia, "gear_ratio": m.gear_ratio,
                      "gear_stiffness_nm_rad": m.stiffness, "gear_damping_nms_rad": m.damping,
                      "load_inertia_link_kg_m2": m.load_inertia_link, "antiresonance_hz": m.antiresonance,
                      "current_bw_hz": t.model.current_bw, "vel_filter_tc_s": t.model.vel_filter_tc,
                      "torque_filter_tc_s": t.model.torque_filter_tc, "cycle_s": t.model.cycle},
            "attempts": [{"crossover_hz": a.crossover, "predicted_hz": a.predicted, "measured_hz": a.measured,
                          "settings": a.settings.as_dict()} for a in t.attempts]}
    return d


def _num(x):
    return None if x is None or not math.isfinite(x) else float(x)


# ---- files -----------------------------------------------------------------------------------------------

def write_report(r: CommissionResult, folder) -> list[Path]:
    """JSON, plots and traces into ``folder`` (made if needed); returns the files written."""
    folder = Path(folder)
    try:
        folder.mkdir(parents=True, exist_ok=True)
        written = [folder / "commission.json"]
        written[0].write_text(json.dumps(report_dict(r), indent=2, ensure_ascii=False) + "\n", encoding="utf-8")
        for name in TESTS:
            test = getattr(r, name)
            if test is not None:
                path = folder / f"{name}.csv"
                test.trace.write_csv(path, "command_rad_s" if name.startswith("velocity") else "command_rad")
                written.append(path)
        if r.velocity_before is not None:
            written.append(_velocity_plot(r, folder / "velocity_step.png"))
        if r.position_before is not None:
            written.append(_position_plot(r, folder / "position_step.png"))
    except OSError as exc:
        raise ReportError(f"report folder {folder}: {exc.strerror or exc}") from None
    return written


def _figure(rows: int, cols: int, size):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt, *plt.subplots(rows, cols, figsize=size)


def _finish(plt, fig, axes, title: str, path: Path) -> Path:
    """Grid on every axis, the title, and the figure saved to path and closed."""
    for a_ in axes:
        a_.grid(True, alpha=0.3)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def _velocity_plot(r: CommissionResult, path: Path) -> Path:
    plt, fig, ax = _figure(2, 2, (13, 8.5))
    tests = [("before", r.velocity_before, "tab:blue")]
    if r.velocity_after is not None:
        tests.append((f"after ({r.tuning.target:g} Hz)", r.velocity_after, "tab:orange"))
    b = r.velocity_before
    ax[0, 0].plot(b.trace.time, b.trace.command, color="0.5", lw=1, label="command")
    ax[0, 0].plot(b.trace.time, b.trace.velocity, color="tab:blue", lw=1, label="velocity actual (TPDO2)")
    ax[0, 0].set(title="Velocity steps before tuning", xlabel="s", ylabel="rad/s (motor)")
    ax[0, 0].legend(loc="best", fontsize=8)
    ax[1, 0].plot(b.trace.time, b.trace.torque, color="tab:red", lw=1)
    ax[1, 0].set(title="Torque actual (TPDO2) before tuning", xlabel="s", ylabel="N·m (motor)")
    for label, t, color in tests:
        n = an.mean_normalised(t.trace.velocity, t.windows)
        ax[0, 1].plot(np.arange(len(n)) * t.trace.cycle * 1e3, n, color=color,
                      label=f"{label}: {t.bandwidth:.2f} Hz, overshoot {t.figures.overshoot:.0%}")
        f = t.response.frequency
        ax[1, 1].semilogx(f, 20 * np.log10(np.maximum(t.response.magnitude, 1e-6)), color=color, label=label)
    if r.tuning is not None and r.tuning.attempts:
        m, a = r.tuning.model, r.tuning.attempts[-1]
        f = r.velocity_after.response.frequency
        ax[1, 1].semilogx(f, 20 * np.log10(np.abs(m.response(a.settings.gains, f))), "--", color="tab:orange",
                          lw=1, label="design model, after")
        ax[1, 1].axvline(r.tuning.target, color="k", lw=0.8, ls=":", label=f"target {r.tuning.target:g} Hz")
    for level in (1 - an.SETTLING_BAND, 1 + an.SETTLING_BAND):
        ax[0, 1].axhline(level, color="0.7", lw=0.8)
    ax[0, 1].set(title="Average normalised step (4 steps)", xlabel="ms after the step", ylabel="of the change")
    ax[0, 1].legend(loc="lower right", fontsize=8)
    ax[1, 1].axhline(-3.0, color="0.6", lw=0.8)
    ax[1, 1].set(title="Frequency response from the steps", xlabel="Hz", ylabel="dB", ylim=(-30, 10))
    ax[1, 1].legend(loc="lower left", fontsize=8)
    return _finish(plt, fig, ax.flat, f"node {r.node} {r.joint}: velocity loop", path)


def _position_plot(r: CommissionResult, path: Path) -> Path:
    plt, fig, ax = _figure(1, 2, (13, 4.8))
    tests = [("before", r.position_before, "tab:blue")]
    if r.position_after is not None:
        tests.append(("after", r.position_after, "tab:orange"))
    for label, t, color in tests:
        k = t.increments_per_rad
        ax[0].plot(t.trace.time, t.trace.command * k, color=color, lw=0.8, ls="--")
        ax[0].plot(t.trace.time, t.trace.position * k, color=color, lw=1.2, label=f"{label}: actual (TPDO1)")
        n = an.mean_normalised(t.trace.position, t.windows)
        ax[1].plot(np.arange(len(n)) * t.trace.cycle * 1e3, n, color=color,
                   label=f"{label}: rise {t.figures.rise_time * 1e3:.0f} ms, settling "
                         f"{_ms(t.figures.settling_time)}")
    ax[0].set(title="Position steps (dashed: command)", xlabel="s", ylabel="increments from the start")
    ax[0].legend(loc="best", fontsize=8)
    for level in (1 - an.SETTLING_BAND, 1 + an.SETTLING_BAND):
        ax[1].axhline(level, color="0.7", lw=0.8)
    ax[1].set(title="Average normalised step (2 steps)", xlabel="ms after the step", ylabel="of the change")
    ax[1].legend(loc="lower right", fontsize=8)
    return _finish(plt, fig, ax, f"node {r.node} {r.joint}: position loop (velocity feed-forward off)", path)
