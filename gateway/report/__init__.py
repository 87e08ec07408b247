"""The run report: report.json (figures), report.md and report.html (tables and PNG plots).

    from gateway.report import write_report, build, format_summary
    path = write_report(folder, run_data, summary)     # folder/report.json, report.md, report.html, plots/
    print(format_summary(json.loads(path.read_text())))

``build`` computes the figures from a RunData (gateway.record); ``figures`` says how each is defined.
``rebuild_report(folder)`` makes the report again from the run's record alone (after a crash and
``hil log repair``, or with a newer version of these figures).
"""
from __future__ import annotations

import json
import time
from pathlib import Path

from gateway.record.rundata import RunData

from .figures import REPORT_FORMAT, build
from .render import document, format_summary, html_page, markdown, summary_rows

__all__ = ["REPORT_FORMAT", "build", "format_summary", "rebuild_report", "summary_rows", "write_report"]


def write_report(folder: Path, data: RunData, summary: dict | None = None, *, plots: bool = True) -> Path:
    """Write report.json, the plots, report.md and report.html into folder; returns report.json's path."""
    folder = Path(folder)
    t0 = time.perf_counter()
    report = build(data, summary)
    made = {}
    if plots:
        from .plots import write_plots
        made = write_plots(data, folder)
    report["plots"] = made
    report["report_seconds"] = time.perf_counter() - t0
    out = folder / "report.json"
    out.write_text(json.dumps(report, indent=1, allow_nan=False) + "\n")
    doc = document(report, made)
    (folder / "report.md").write_text(markdown(doc))
    (folder / "report.html").write_text(html_page(doc))
    return out


def rebuild_report(folder: Path, summary: dict | None = None, *, plots: bool = True) -> Path:
    """The report of a run folder made again from its MCAP record; returns report.json's path.

    summary: the run's summary; None keeps the one of an existing report.json, else notes that the
    recorder was not closed (the state a crash leaves)."""
    from gateway.record import RecordError, load_run
    folder = Path(folder)
    if summary is None:
        old = folder / "report.json"
        try:
            summary = json.loads(old.read_text()).get("summary", {}) if old.exists() else None
        except (OSError, ValueError) as err:
            raise RecordError(f"{old}: cannot read the old report: {err}") from None
        if summary is None:
            summary = {"stop_reason": "the recorder was not closed (crash?); report made from the record"}
    return write_report(folder, load_run(folder), summary, plots=plots)
