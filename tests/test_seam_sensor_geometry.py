"""The sensor's geometry: the laser plane cut with the world seam polyline, the measuring frame from the
mounting, and the sensor description file with its one-line errors."""
import math

import numpy as np
import pytest

from drives.sensors import DEFAULT_SENSOR, FieldOfView, SensorDescription, SensorDescriptionError, WorldSeam, WorldSeamError
from robots import Pose
from robots.pose import rot_z

FOV = FieldOfView((-0.015, 0.015), (-0.02, 0.02))


def test_cut_of_one_segment_by_hand():
    # the plane x = 0 of an identity frame cuts (-1, 2, 3) -> (1, 4, 5) mm at its middle (0, 3, 4) mm
    seam = WorldSeam(np.array([[-1e-3, 2e-3, 3e-3], [1e-3, 4e-3, 5e-3]]), [True, True], [0.6, 1.0])
    c = seam.cut(Pose.identity(), FOV)
    assert c.valid and c.reason == ""
    assert c.lateral == pytest.approx(3e-3) and c.height == pytest.approx(4e-3)
    assert c.quality == pytest.approx(0.8)              # interpolated like the point


def test_cut_in_a_moved_and_turned_frame():
    # frame at (0.5, 0.2, 0.1) m turned 90° about z: its x (the plane's normal) is world y
    frame = Pose([0.5, 0.2, 0.1], rot_z(math.pi / 2))
    # a seam along world y through x = 0.5 - 0.004, z = 0.1 + 0.001: the frame's y is world -x
    y = np.linspace(0.1, 0.3, 21)
    pts = np.column_stack([np.full(21, 0.496), y, np.full(21, 0.101)])
    c = WorldSeam(pts, np.ones(21, bool), np.ones(21)).cut(frame, FOV)
    assert c.valid
    assert c.lateral == pytest.approx(0.004, abs=1e-12)     # 4 mm towards world -x = the frame's +y
    assert c.height == pytest.approx(0.001, abs=1e-12)


def test_of_several_cuts_the_nearest_to_the_origin_is_taken():
    # a zig-zag crossing x = 0 three times, at y = -6, 1 and 8 mm
    pts = np.array([[-1, -6, 0], [1, -6, 0], [1, 1, 0], [-1, 1, 0], [-1, 8, 0], [1, 8, 0]], float) * 1e-3
    seam = WorldSeam(pts, np.ones(6, bool), np.ones(6))
    c = seam.cut(Pose.identity(), FOV)
    assert c.lateral == pytest.approx(1e-3)


def test_invalid_points_make_a_dropout_out_of_view_and_beyond_the_ends():
    x = np.linspace(-0.01, 0.01, 21)                   # 1 mm apart along x, 2 mm to the side
    pts = np.column_stack([x, np.full(21, 2e-3), np.zeros(21)])
    valid = np.ones(21, bool)
    valid[9:12] = False                                # no seam seen from -1 to +1 mm
    seam = WorldSeam(pts, valid, np.ones(21))
    assert seam.cut(Pose.identity(), FOV).reason == "dropout"
    assert seam.cut(Pose([0.005, 0, 0], np.eye(3)), FOV).valid                # past the dropout
    assert seam.cut(Pose([0.005, 0, 0], np.eye(3)), FieldOfView((-1e-3, 1e-3), (-1e-3, 1e-3))).reason == "out of view"
    assert seam.cut(Pose([0.02, 0, 0], np.eye(3)), FOV).reason == "no seam in the laser plane"
    assert not seam.cut(Pose([0.02, 0, 0], np.eye(3)), FOV).valid


def test_the_search_near_the_last_cut_finds_what_the_full_search_does():
    rng = np.random.default_rng(1)
    x = np.linspace(0, 0.5, 5001)
    pts = np.column_stack([x, 1e-3 * np.sin(40 * x) + 5e-5 * rng.normal(size=x.size), np.zeros(x.size)])
    seam = WorldSeam(pts, np.ones(x.size, bool), np.ones(x.size))
    hint = -1
    for xo in np.linspace(0.01, 0.49, 97):
        frame = Pose([xo, 0, 0], np.eye(3))
        a, b = seam.cut(frame, FOV, hint), seam.cut(frame, FOV)
        assert (a.lateral, a.index) == (b.lateral, b.index)
        hint = a.index
    far = seam.cut(Pose([0.02, 0, 0], np.eye(3)), FOV, hint)          # jumped back: found all the same
    assert far.valid and far.lateral == pytest.approx(1e-3 * np.sin(0.8), abs=3e-4)


def test_world_seam_checks_its_input():
    with pytest.raises(WorldSeamError, match="points have shape"):
        WorldSeam(np.zeros((4, 2)), np.ones(4, bool), np.ones(4))
    with pytest.raises(WorldSeamError, match="quality has 3 rows for 4 points"):
        WorldSeam(np.zeros((4, 3)), np.ones(4, bool), np.ones(3))
    with pytest.raises(WorldSeamError, match="fewer than 2 valid seam points"):
        WorldSeam(np.full((4, 3), np.nan), np.ones(4, bool), np.ones(4))


def test_the_default_description():
    d = SensorDescription.from_yaml(DEFAULT_SENSOR)
    assert (d.name, d.node_id, d.rate, d.period_us, d.latency_us) == ("laser_seam", 0x20, 200.0, 5000, 10000)
    assert d.look_ahead == pytest.approx(0.040)
    assert d.field_of_view.lateral == pytest.approx((-0.015, 0.015))
    assert d.noise_lateral == pytest.approx(1e-5)


def test_measuring_frame_from_a_tcp_mounting_and_from_a_flange_mounting():
    text = """
node_id: 33
rate: 100
latency: 5
look_ahead: 30
mounting: {relative_to: tcp, xyz: [0, 0, 10], rpy: [0, 0, 90]}
field_of_view: {lateral: [-10, 10], height: [-10, 10]}
"""
    d = SensorDescription.from_text(text, "s.yaml")
    m = d.tcp_to_measuring(Pose.identity())
    # the mounting turned 90° about z: 30 mm along its x is 30 mm along the TCP's y, 10 mm up its z
    assert np.allclose(m.p, [0.0, 0.030, 0.010]) and np.allclose(m.R, rot_z(math.pi / 2))
    tool = Pose([0.1, 0.0, 0.3], np.eye(3))
    flange = SensorDescription.from_text(text.replace("relative_to: tcp", "relative_to: flange"), "s.yaml")
    m2 = flange.tcp_to_measuring(tool)
    # the same frame fixed to the flange, seen from a TCP 0.1 m along x and 0.3 m along z of the flange
    assert np.allclose(m2.p, [-0.1, 0.030, 0.010 - 0.3])


@pytest.mark.parametrize("text,message", [
    ("node_id: 200\nrate: 100\nlatency: 5\nlook_ahead: 30\nmounting: {relative_to: tcp}\n"
     "field_of_view: {lateral: [-10, 10], height: [-10, 10]}\n", "s.yaml:1: node_id: expected an integer 1..127, not 200"),
    ("node_id: 3\nrate: 100\nlatency: 5\nlook_ahead: -4\nmounting: {relative_to: tcp}\n"
     "field_of_view: {lateral: [-10, 10], height: [-10, 10]}\n", "s.yaml:4: look_ahead: -4 mm must be > 0"),
    ("node_id: 3\nrate: 100\nlatency: 5\nlook_ahead: 30\nmounting: {relative_to: wrist}\n"
     "field_of_view: {lateral: [-10, 10], height: [-10, 10]}\n", "s.yaml:5: mounting.relative_to: 'wrist': expected one of tcp, flange"),
    ("node_id: 3\nrate: 100\nlatency: 5\nlook_ahead: 30\nmounting: {relative_to: tcp}\n"
     "field_of_view: {lateral: [-40, 40], height: [-10, 10]}\n", "s.yaml:6: field_of_view.lateral: .*beyond \\+-32.767 mm"),
    ("node_id: 3\nrate: 100\nlatency: 5\nlook_ahead: 30\nmounting: {relative_to: tcp}\n"
     "field_of_view: {lateral: [5, 10], height: [-10, 10]}\n", "s.yaml:6: field_of_view.lateral: .*from below 0 to above 0"),
    ("node_id: 3\nrate: 100\nlatency: 5\nlook_ahead: 30\nmounting: {relative_to: tcp}\n"
     "field_of_view: {lateral: [-10, 10], height: [-10, 10]}\nlookahead: 3\n", "s.yaml:7: unknown key 'lookahead'"),
    ("node_id: 3\nrate: 100\nlook_ahead: 30\nmounting: {relative_to: tcp}\n"
     "field_of_view: {lateral: [-10, 10], height: [-10, 10]}\n", "s.yaml:1: missing key 'latency'"),
    ("node_id: 3\nrate: [100\n", "s.yaml:3: not valid YAML"),
    ("node_id: 3\nrate: 100\nlatency: 5\nlook_ahead: 30\nmounting: {relative_to: tcp, rpy: [0, 0]}\n"
     "field_of_view: {lateral: [-10, 10], height: [-10, 10]}\n", "s.yaml:5: mounting.rpy: expected a list of 3 numbers in deg"),
])
def test_description_errors_name_file_and_line(text, message):
    with pytest.raises(SensorDescriptionError, match=message):
        SensorDescription.from_text(text, "s.yaml")


def test_an_unreadable_description_file(tmp_path):
    with pytest.raises(SensorDescriptionError, match="cannot read"):
        SensorDescription.from_yaml(tmp_path / "missing.yaml")
