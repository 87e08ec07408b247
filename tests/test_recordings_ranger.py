"""The real SICK Ranger E55 profiles: reading the iCon buffer, converting to a bag, extracting the seam."""
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from gateway.recordings import (GrooveExtractor, JointType, RangerFormatError, RangerGeometry, info, read_ranger,
                                read_seam)
from shared_recordings import SHARED

RANGER = SHARED / "laser_profiles" / "sick_ranger_e55__weld_test_buff.dat"
TOOL = Path(__file__).resolve().parents[1] / "tools" / "ranger_to_bag.py"


@pytest.fixture(scope="module")
def scan():
    return read_ranger(RANGER)


@pytest.fixture(scope="module")
def bag(tmp_path_factory):
    out = tmp_path_factory.mktemp("ranger") / "weld_test"
    done = subprocess.run([sys.executable, str(TOOL), str(RANGER), str(out), "--rate", "200"],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert "512 PointCloud2 profiles" in done.stdout
    return out


def test_buffer_layout_follows_the_xml(scan):
    raw = RANGER.read_bytes()
    assert scan.range.shape == (len(raw) // 4608, 1536) == (512, 1536)
    # SUBCOMPONENT layout: all intensity lines, then all range lines (uint16 little endian)
    block = np.frombuffer(raw, "<u2", 512 * 1536, 512 * 1536).reshape(512, 1536)
    assert np.array_equal(scan.range, block)
    assert np.array_equal(scan.intensity, np.frombuffer(raw, np.uint8, 512 * 1536).reshape(512, 1536))
    # every return lies in the .xml's field of view (1..8191); read line by line instead, many do not
    assert scan.range[scan.range > 0].max() <= 8191
    per_line = np.frombuffer(raw, np.uint8).reshape(512, 4608)[:, 1536:].copy().view("<u2")
    assert (per_line > 8191).sum() > 1000


def test_sensor_rows_use_the_xml_transform(scan):
    rows = scan.sensor_rows()
    r = scan.range.astype(float)
    valid = scan.range > 0
    assert np.allclose(rows[valid], 510.875 - 0.0625 * r[valid])
    assert np.isnan(rows[~valid]).all()


def test_geometry_maps_pixels_to_metres(scan):
    geo = RangerGeometry(column_pitch=0.2e-3, row_pitch=0.05e-3, center_column=100.0, center_row=300.0)
    y, z = geo.to_frame(scan)
    assert y[0, 100] == 0.0 and y[0, 110] == pytest.approx(2e-3)
    k = np.flatnonzero(scan.range[7] > 0)[0]
    assert z[7, k] == pytest.approx((510.875 - 0.0625 * scan.range[7, k] - 300.0) * 0.05e-3)
    flipped_y, flipped_z = RangerGeometry(center_column=100.0, flip_lateral=True, flip_height=True).to_frame(scan)
    assert flipped_y[0, 110] == pytest.approx(-1e-3)
    assert flipped_z[7, k] == pytest.approx(-RangerGeometry(center_column=100.0).to_frame(scan)[1][7, k])


def test_converted_bag_holds_every_profile(bag, scan):
    i = info(bag)
    t = i.topic("/ranger/profile")
    assert t.msgtype == "sensor_msgs/msg/PointCloud2" and t.count == 512
    assert t.rate_hz == pytest.approx(200.0)
    assert t.interval_min_s == pytest.approx(0.005) and t.interval_max_s == pytest.approx(0.005)


def expected_groove_column(scan):
    """Independent of the extractor: the lowest stretch of the file's median profile between the clamps."""
    cols = np.arange(400, 1300)                       # the plates, inside the raised clamps at both ends
    median = np.nanmedian(scan.sensor_rows()[:, cols], axis=0)
    k = 31
    smooth = np.convolve(np.nan_to_num(median, nan=np.nanmedian(median)), np.ones(k) / k, "valid")
    return cols[int(np.argmin(smooth)) + k // 2]


def test_seam_from_the_real_profiles_is_stable(bag, scan):
    track = read_seam(bag)
    assert track.extractor == "groove"                # "auto" picks the groove extractor here
    assert len(track) == 512 and track.valid_fraction > 0.95
    assert set(track.joint_type) == {int(JointType.V_GROOVE)}
    assert track.pose is None and track.truth is None
    stretch = slice(100, 400)
    lat, hei = track.lateral[stretch], track.height[stretch]
    assert np.nanstd(lat) < 0.5e-3 and np.nanstd(hei) < 0.5e-3
    col = expected_groove_column(scan)
    assert np.nanmedian(lat) == pytest.approx((col - 767.5) * 0.1e-3, abs=0.5e-3)
    assert 2e-3 < np.median(track.gap[track.valid]) < 6e-3
    # the same result as running the extractor on the buffer directly: the bag loses nothing
    y, z = RangerGeometry().to_frame(scan)
    direct = GrooveExtractor()(y[250], z[250])
    assert track.lateral[250] == pytest.approx(direct.lateral, abs=1e-7)
    assert track.height[250] == pytest.approx(direct.height, abs=1e-7)
    assert track.stamp_ns[1] - track.stamp_ns[0] == 5_000_000


def test_truncated_converted_bag_is_salvaged(bag, tmp_path):
    mcap = next(bag.glob("*.mcap"))
    cut = tmp_path / "cut.mcap"
    data = mcap.read_bytes()
    cut.write_bytes(data[:int(len(data) * 0.6)])
    i = info(cut)
    n = i.topic("/ranger/profile").count
    assert 0 < n < 512                                # the chunks before the cut
    assert any("salvaged" in note and "cut inside a record" in note for note in i.notes)
    track = read_seam(cut)
    assert len(track) == n and track.valid_fraction > 0.95


def test_broken_buffers_are_refused(tmp_path):
    xml = RANGER.with_suffix(".xml").read_text()
    (tmp_path / "a.xml").write_text(xml)
    (tmp_path / "a.dat").write_bytes(RANGER.read_bytes()[:4608 * 3 + 10])
    with pytest.raises(RangerFormatError, match="not a whole number of 4608-byte lines"):
        read_ranger(tmp_path / "a.dat")
    (tmp_path / "b.dat").write_bytes(b"\x00" * 4608)
    with pytest.raises(RangerFormatError, match="b.xml: no such file"):
        read_ranger(tmp_path / "b.dat")
    (tmp_path / "c.xml").write_text(xml.replace('"size" >3072', '"size" >3070').replace(">1536</parameter>\n  </subcomponent>\n </component>", ">1535</parameter>\n  </subcomponent>\n </component>"))
    (tmp_path / "c.dat").write_bytes(b"\x00" * 4608)
    with pytest.raises(RangerFormatError, match="add up to"):
        read_ranger(tmp_path / "c.dat")


def test_tool_reports_errors_in_one_line(tmp_path):
    done = subprocess.run([sys.executable, str(TOOL), str(tmp_path / "missing.dat"), str(tmp_path / "out")],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 1
    assert done.stderr.count("\n") == 1 and "no such file" in done.stderr and "Traceback" not in done.stderr
