"""The human report: PNG plots that show something, report.md and report.html that point at them."""
from __future__ import annotations

import json
import struct
from html.parser import HTMLParser

import numpy as np
import pytest

from gateway.record.synthetic import SyntheticSpec, record_synthetic
from gateway.report.plots import PLOTS, envelope

PNG = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    folder, fed = record_synthetic(tmp_path_factory.mktemp("plots") / "run", SyntheticSpec(cycles=1500, movj_time=0.3),
                                   bitrate=1_000_000, summary={"stop_reason": None})
    return folder, json.loads((folder / "report.json").read_text())


def _png_size(path):
    data = path.read_bytes()
    assert data[:8] == PNG
    w, h = struct.unpack(">II", data[16:24])
    return w, h


def test_every_plot_is_a_png_with_content(run):
    import matplotlib.image as mpimg
    folder, report = run
    assert set(report["plots"]) == set(PLOTS)
    for name, rel in report["plots"].items():
        path = folder / rel
        w, h = _png_size(path)
        assert w >= 600 and h >= 300, name
        img = mpimg.imread(path)[..., :3]
        # not blank: many distinct colours, and a fair share of the canvas drawn on
        rgb = (img.reshape(-1, 3) * 255).astype(np.uint32)
        colours = np.unique(rgb[:, 0] << 16 | rgb[:, 1] << 8 | rgb[:, 2])
        assert len(colours) > 50, name
        assert np.mean(img.min(axis=2) < 0.9) > 0.02, name


def test_markdown_report_has_the_tables_and_links_its_plots(run):
    folder, report = run
    md = (folder / "report.md").read_text()
    for heading in ("## Summary", "## Joints", "## Tracking", "## Moves", "## Plots"):
        assert heading in md
    for rel in report["plots"].values():
        assert f"]({rel})" in md and (folder / rel).exists()
    for name in report["run"]["joint_names"]:
        assert f"| {name} |" in md
    assert "| 1 | MOVL | 5 |" in md


def test_html_report_parses_and_its_images_exist(run):
    folder, report = run

    class Collect(HTMLParser):
        def __init__(self):
            super().__init__()
            self.imgs, self.tables, self.open = [], 0, []

        def handle_starttag(self, tag, attrs):
            if tag == "img":
                self.imgs.append(dict(attrs)["src"])
            if tag == "table":
                self.tables += 1
            if tag in ("table", "tr", "ul", "figure", "body", "html"):
                self.open.append(tag)

        def handle_endtag(self, tag):
            if tag in ("table", "tr", "ul", "figure", "body", "html"):
                assert self.open.pop() == tag

    p = Collect()
    p.feed((folder / "report.html").read_text())
    assert p.open == []
    assert sorted(p.imgs) == sorted(report["plots"].values())
    assert p.tables >= 4


def test_envelope_keeps_the_extremes_of_every_bin():
    x = np.arange(60_000, dtype=float)
    y = np.sin(x / 5000.0)
    y[12_345] = 7.0              # a one-cycle spike
    y[40_000] = -9.0
    xe, lo, hi, mean = envelope(x, y, bins=1000)
    assert len(xe) <= 1001
    assert hi.max() == 7.0 and lo.min() == -9.0
    assert np.all(lo <= mean) and np.all(mean <= hi)
    # short signals are drawn as they are
    xs, lo2, hi2, m2 = envelope(x[:100], y[:100], bins=1000)
    np.testing.assert_array_equal(m2, y[:100])
