"""The human report: one document model (headings, paragraphs, tables, images) rendered as Markdown and HTML.

Numbers are shown in the units a commissioning engineer reads (mm, mrad, % of rated torque, µs);
report.json keeps SI.
"""
from __future__ import annotations

import html
import math

from .plots import PLOTS


def _f(x, scale=1.0, unit="", digits=3) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "–"
    return f"{x * scale:.{digits}f}{(' ' + unit) if unit else ''}"


def _get(d, *keys):
    for k in keys:
        if d is None:
            return None
        d = d.get(k) if isinstance(d, dict) else None
    return d


def summary_rows(report: dict) -> list[tuple[str, str]]:
    """The short summary table (also what ``hil run`` prints at the end)."""
    tot = report["totals"]
    rows = [
        ("simulated time", _f(tot["duration_sim_s"], unit="s")),
        ("wall time", _f(tot["duration_wall_s"], unit="s")),
        ("real-time factor", _f(tot["real_time_factor"], digits=2) + ("×" if tot["real_time_factor"] else "")),
        ("cycles", f"{tot['cycles']} at {_f(tot['cycle_period_s'], 1e3, 'ms', 3)}"),
    ]
    tr = tot["tracking"]
    if tr.get("error_m"):
        e = tr["error_m"]
        rows.append(("tracking error (vs truth)",
                     f"total RMS {_f(_get(e, 'total', 'rms'), 1e3, 'mm')}, max {_f(_get(e, 'total', 'max'), 1e3, 'mm')}; "
                     f"lateral RMS {_f(_get(e, 'lateral', 'rms'), 1e3, 'mm')}, height RMS {_f(_get(e, 'height', 'rms'), 1e3, 'mm')}"))
    elif tot["seam_frames"]["count"] and tr.get("correction_m"):
        rows.append(("seam correction", f"max {_f(_get(tr, 'correction_m', 'total', 'max'), 1e3, 'mm')} (no ground truth)"))
    elif not tot["seam_frames"]["count"]:
        rows.append(("seam tracking", "no seam frames received"))
    fe = [(nm, v["max"]) for nm, v in tot["following_error_rad"].items() if v]
    if fe:
        nm, worst = max(fe, key=lambda x: x[1])
        rows.append(("following error", f"max {_f(worst, 1e3, 'mrad')} ({nm})"))
    bus = tot["bus"]
    if bus.get("load_mean") is not None:
        rows.append(("bus load", f"mean {_f(bus['load_mean'], 100, '%', 1)}, max {_f(bus['load_max'], 100, '%', 1)}, "
                                 f"worst-case stuffing max {_f(bus['load_worst_max'], 100, '%', 1)}"))
    else:
        rows.append(("bus", f"{bus['frames']} frames, {_f(bus['frames_per_cycle_mean'], digits=1)} per cycle"))
    fl = tot["faults"]
    rows.append(("faults", f"{fl['count']} drive fault{'s' if fl['count'] != 1 else ''}"
                           + (f", {fl['error_events']} error event{'s' if fl['error_events'] != 1 else ''}"
                              if fl["error_events"] else "")))
    rows.append(("late frames", f"{tot['late_frames']} (TPDOs after their deadline, set-points after their SYNC)"))
    rows.append(("stop", tot["stop_reason"] or "program finished"))
    return rows


def format_summary(report: dict) -> str:
    rows = summary_rows(report)
    w = max(len(k) for k, _ in rows)
    return "\n".join(f"{k:<{w}}  {v}" for k, v in rows)


def document(report: dict, plots: dict[str, str]) -> list[tuple]:
    run, tot = report["run"], report["totals"]
    doc: list[tuple] = [("h1", f"Run report: {run.get('robot')}")]
    prog = report["summary"].get("program")
    doc.append(("p", (f"Program {prog}; " if prog else "") + f"robot {run.get('robot')}, nodes "
               f"{', '.join(str(n) for n in run.get('nodes') or [])} on {run.get('channel')}"
               + (f" at {run['bitrate'] / 1e3:g} kbit/s" if run.get("bitrate") else "") + "."))
    doc += [("h2", "Summary"), ("table", ("", ""), summary_rows(report))]

    doc += [("h2", "Joints"), ("table", ("joint", "following error max", "following error RMS", "torque peak (link)",
                                         "motor peak (% rated)"),
                               [(nm, _f(_get(tot, "following_error_rad", nm, "max"), 1e3, "mrad"),
                                 _f(_get(tot, "following_error_rad", nm, "rms"), 1e3, "mrad"),
                                 _f(_get(tot, "torque_Nm", nm, "peak"), unit="N·m", digits=1),
                                 _f(_get(tot, "torque_Nm", nm, "motor_peak_percent_rated"), unit="%", digits=1))
                                for nm in run.get("joint_names") or []])]

    tr = tot["tracking"]
    doc.append(("h2", "Tracking"))
    rows = []
    for label, block in (("error vs truth", tr.get("error_m")), ("correction applied", tr.get("correction_m")),
                         ("sensor error (measured − true)", _get(tot, "seam_frames", "sensor_error_m"))):
        if not block:
            continue
        for comp in ("lateral", "height", "total"):
            s = block.get(comp)
            if s:
                rows.append((label, comp, _f(s["rms"], 1e3, "mm"), _f(s["max"], 1e3, "mm"), _f(s.get("p95"), 1e3, "mm")))
    if rows:
        doc.append(("table", ("what", "component", "RMS", "max", "p95"), rows))
    if tr.get("note"):
        doc.append(("p", tr["note"] + "."))
    sf = tot["seam_frames"]
    doc.append(("p", f"Seam frames: {sf['count']} ({sf['valid']} valid, {sf['invalid']} invalid); "
                     f"arc on for {tr['arc_on_cycles']} cycles."))

    doc.append(("h2", "Moves"))
    mrows = []
    for m in report["moves"]:
        mrows.append((str(m["index"]), m["kind"], str(m["line"] if m["line"] is not None else "–"),
                      _f(m["t_start"], unit="s"), _f(m["duration_s"], unit="s"), _f(m["length"], 1e3, "mm", 1),
                      _f(_get(m, "tcp_deviation_m", "max"), 1e3, "mm"), _f(_get(m, "tcp_deviation_m", "rms"), 1e3, "mm"),
                      _f(_get(m, "line_deviation_m", "max"), 1e3, "mm"), m.get("binding") or "–"))
    if mrows:
        doc.append(("table", ("#", "kind", "line", "start", "duration", "length", "TCP dev. max", "TCP dev. RMS",
                              "line dev. max", "speed bound by"), mrows))
    else:
        doc.append(("p", "No moves were recorded."))

    doc.append(("h2", "Faults and events"))
    fl = tot["faults"]
    items = [f"{e['t']:.3f} s: node {e['node']} ({e['joint']}) {e['state']}, statusword {e['statusword']}, "
             f"error {e['error_code']}" for e in fl["drives"]]
    items += [f"{e['t']:.3f} s [{e['level']}] {e['text']}" for e in report["events"]]
    doc.append(("list", items) if items else ("p", "None."))

    ct, bus = tot["compute_time_s"], tot["bus"]
    doc.append(("h2", "Timing and bus"))
    if ct:
        doc.append(("p", f"Controller compute time per cycle: mean {_f(ct['mean'], 1e6, 'µs', 1)}, p99 "
                         f"{_f(ct['p99'], 1e6, 'µs', 1)}, max {_f(ct['max'], 1e6, 'µs', 1)}; "
                         f"{ct['over_period']} cycles over the period."))
    doc.append(("p", f"{bus['frames']} frames on the bus ({_f(bus['frames_per_cycle_mean'], digits=1)} per cycle)"
                     + (f", {bus['cycles_over_capacity']} cycles over the bus capacity (nominal), "
                        f"{bus['cycles_over_capacity_worst']} with worst-case stuffing." if "load_mean" in bus else ".")))

    if plots:
        doc.append(("h2", "Plots"))
        for name, rel in plots.items():
            doc.append(("img", rel, PLOTS[name][2]))
    return doc


def markdown(doc) -> str:
    out = []
    for block in doc:
        kind = block[0]
        if kind == "h1":
            out.append(f"# {block[1]}\n")
        elif kind == "h2":
            out.append(f"## {block[1]}\n")
        elif kind == "p":
            out.append(block[1] + "\n")
        elif kind == "list":
            out.append("\n".join(f"- {x}" for x in block[1]) + "\n")
        elif kind == "img":
            out.append(f"![{block[2]}]({block[1]})\n")
        elif kind == "table":
            head, rows = block[1], block[2]
            if not any(head):
                head = ("figure", "value")
            cell = lambda x: str(x).replace("|", "\\|")
            lines = ["| " + " | ".join(cell(h) for h in head) + " |", "|" + "---|" * len(head)]
            lines += ["| " + " | ".join(cell(x) for x in r) + " |" for r in rows]
            out.append("\n".join(lines) + "\n")
    return "\n".join(out)


_CSS = ("body{font-family:sans-serif;max-width:1100px;margin:2em auto;color:#222}"
        "table{border-collapse:collapse;margin:0.5em 0}td,th{border:1px solid #ccc;padding:3px 8px;"
        "text-align:left;font-size:90%}th{background:#f3f3f3}img{max-width:100%;display:block;margin:1em 0}")


def html_page(doc) -> str:
    e = html.escape
    out = ["<!DOCTYPE html>", "<html><head><meta charset='utf-8'>",
           f"<title>{e(doc[0][1]) if doc else 'run report'}</title><style>{_CSS}</style></head><body>"]
    for block in doc:
        kind = block[0]
        if kind in ("h1", "h2"):
            out.append(f"<{kind}>{e(block[1])}</{kind}>")
        elif kind == "p":
            out.append(f"<p>{e(block[1])}</p>")
        elif kind == "list":
            out.append("<ul>" + "".join(f"<li>{e(x)}</li>" for x in block[1]) + "</ul>")
        elif kind == "img":
            out.append(f"<figure><img src='{e(block[1])}' alt='{e(block[2])}'><figcaption>{e(block[2])}"
                       "</figcaption></figure>")
        elif kind == "table":
            head, rows = block[1], block[2]
            t = ["<table>"]
            if any(head):
                t.append("<tr>" + "".join(f"<th>{e(str(h))}</th>" for h in head) + "</tr>")
            t += ["<tr>" + "".join(f"<td>{e(str(x))}</td>" for x in r) + "</tr>" for r in rows]
            t.append("</table>")
            out.append("".join(t))
    out.append("</body></html>")
    return "\n".join(out)
