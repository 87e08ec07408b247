"""make_recording -> read_seam round trip: frames, noise statistics, outliers, dropouts, latency, truth,
poses, determinism by seed; SeamDescription from YAML with line numbers; SensorPath checks."""

import numpy as np
import pytest

from gateway.recordings import (JointType, Ramp, RecordingError, SeamDescription, SeamDescriptionError,
                                SensorPath, SensorPathError, Sine, Step, info, make_recording, read_seam)

YAML = """\
# a V-groove seam drifting sideways and rising
seed: 42
joint: v_groove
gap: 0.0012
lateral:
  - {kind: sine, amplitude: 0.0015, wavelength: 0.12}
  - {kind: step, at: 0.15, delta: 0.0008}
height:
  - {kind: ramp, start: 0.05, end: 0.25, delta: 0.0006}
  - {kind: polyline, points: [[0.0, 0.0], [0.1, 0.0002], [0.3, -0.0001]]}
sensor:
  frame_id: laser
  noise: {lateral: 6.0e-5, height: 4.0e-5}
  outliers: {rate: 0.03, amplitude: 0.004}
  dropouts: {rate: 0.02, intervals: [[0.20, 0.22]]}
  latency: {mean: 0.005, jitter: 0.001}
  quality: {mean: 0.85, spread: 0.05}
"""


@pytest.fixture(scope="module")
def description(tmp_path_factory):
    p = tmp_path_factory.mktemp("desc") / "seam.yaml"
    p.write_text(YAML)
    return SeamDescription.from_yaml(p)


@pytest.fixture(scope="module")
def path():
    # 0.3 m at 10 mm/s, sensor at 250 Hz: 7,501 frames along a diagonal in the table plane
    return SensorPath.line([0.6, -0.1, 0.05], [1.0, 1.0, 0.0], speed=0.01, rate=250.0, length=0.3, t0=12.0)


@pytest.fixture(scope="module")
def made(tmp_path_factory, description, path):
    out = make_recording(tmp_path_factory.mktemp("made") / "bag", description, path)
    return out, read_seam(out)


def truth_of(s):
    """The description's seam, written out by hand."""
    lat = 0.0015 * np.sin(2 * np.pi * s / 0.12) + np.where(s >= 0.15, 0.0008, 0.0)
    hei = 0.0006 * np.clip((s - 0.05) / 0.2, 0, 1) + np.interp(s, [0.0, 0.1, 0.3], [0.0, 0.0002, -0.0001])
    return lat, hei


def test_frames_topics_and_stamps(made, path):
    out, track = made
    i = info(out)
    assert {t.topic: t.count for t in i.topics} == {"/seam/frames": len(path), "/seam/sensor_pose": len(path),
                                                   "/seam/truth": len(path), "/seam/truth_world": len(path)}
    assert i.topic("/seam/frames").msgtype == "hil_msgs/msg/SeamFrame"
    assert len(track) == len(path)
    assert track.frame_id == "laser" and track.source_type == "hil_msgs/msg/SeamFrame" and track.extractor is None
    assert np.array_equal(track.stamp_ns, np.round(path.t * 1e9).astype(np.int64))
    assert np.array_equal(track.seq, np.arange(len(path)))
    assert set(track.joint_type) == {int(JointType.V_GROOVE)}
    assert np.all(track.gap[track.valid] == np.float32(0.0012)) and np.all(track.gap[~track.valid] == 0)


def test_truth_and_poses(made, path):
    _, track = made
    lat, hei = truth_of(path.s)
    assert np.allclose(track.truth.lateral, lat, atol=1e-12) and np.allclose(track.truth.height, hei, atol=1e-12)
    assert np.array_equal(track.truth.stamp_ns, track.stamp_ns)
    assert track.pose_source == "/seam/sensor_pose" and track.pose_frame == "world"
    assert np.allclose(track.pose[:, :3], path.position) and np.allclose(track.pose[:, 3:], path.orientation)
    # the world seam point: nominal point + lateral along the sensor's y (left of travel) + height along z
    d = np.array([1.0, 1.0, 0.0]) / np.sqrt(2)
    left = np.cross([0, 0, 1.0], d)
    world = path.position + lat[:, None] * left + hei[:, None] * np.array([0, 0, 1.0])
    assert np.allclose(track.truth.world, world, atol=1e-12)


def test_world_points_of_a_noiseless_recording_are_the_truth(tmp_path, path):
    d = SeamDescription(lateral=(Sine(0.002, 0.1),), height=(Ramp(0.0, 0.3, 0.001),))
    track = read_seam(make_recording(tmp_path / "clean", d, path))
    assert np.allclose(track.world_points(), track.truth.world, atol=1e-12)
    # the nominal poses given instead give the same here, as the recording was made on them
    nominal = np.column_stack([path.position, path.orientation])
    assert np.allclose(track.world_points(nominal), track.truth.world, atol=1e-12)


def test_noise_outliers_dropouts_latency(made, path, description):
    _, track = made
    lat, hei = truth_of(path.s)
    m = description.sensor
    v = track.valid
    err_l, err_h = track.lateral[v] - lat[v], track.height[v] - hei[v]
    spat = (np.abs(err_l) > 0.25 * m.outlier_amplitude) | (np.abs(err_h) > 0.25 * m.outlier_amplitude)
    n = v.sum()
    assert spat.mean() == pytest.approx(m.outlier_rate, abs=4 * np.sqrt(m.outlier_rate / n))
    # spatter offsets are 0.5..1 x the amplitude on both axes
    assert np.all((np.abs(err_l[spat]) >= 0.5 * m.outlier_amplitude - 5 * m.noise_lateral)
                  & (np.abs(err_l[spat]) <= m.outlier_amplitude + 5 * m.noise_lateral))
    clean_l, clean_h = err_l[~spat], err_h[~spat]
    assert np.std(clean_l) == pytest.approx(m.noise_lateral, rel=0.05)
    assert np.std(clean_h) == pytest.approx(m.noise_height, rel=0.05)
    assert abs(np.mean(clean_l)) < 4 * m.noise_lateral / np.sqrt(len(clean_l))
    # dropouts: the interval entirely, and about the rate elsewhere
    inside = (path.s >= 0.20) & (path.s <= 0.22)
    assert not v[inside].any()
    assert (~v[~inside]).mean() == pytest.approx(m.dropout_rate, abs=4 * np.sqrt(m.dropout_rate / (~inside).sum()))
    assert np.isnan(track.lateral[~v]).all() and np.all(track.quality[~v] == 0)
    # quality: clipped normal around its mean
    assert np.mean(track.quality[v]) == pytest.approx(m.quality_mean, abs=0.005)
    assert np.all((track.quality >= 0) & (track.quality <= 1))
    # latency: mean + jitter * |N(0, 1)|, and log times never go back
    assert np.mean(track.latency) == pytest.approx(m.latency + m.latency_jitter * np.sqrt(2 / np.pi), rel=0.03)
    assert np.all(track.latency >= m.latency - 1e-9)
    assert np.all(np.diff(track.log_ns) >= 0)


def test_same_seed_same_recording_other_seed_other_noise(tmp_path, description, path):
    a = read_seam(make_recording(tmp_path / "a", description, path))
    b = read_seam(make_recording(tmp_path / "b", description, path))
    for name in ("lateral", "height", "quality", "valid", "log_ns"):
        assert np.array_equal(getattr(a, name), getattr(b, name), equal_nan=True), name
    other = SeamDescription(**{**description.__dict__, "seed": 43})
    c = read_seam(make_recording(tmp_path / "c", other, path))
    assert np.array_equal(c.truth.lateral, a.truth.lateral)
    assert not np.array_equal(c.lateral, a.lateral, equal_nan=True)


def test_description_round_trips_through_the_bag(made, description):
    out, _ = made
    meta = (out / "metadata.yaml").read_text()
    assert "hil.description" in meta and "hil.seed" in meta
    again = SeamDescription.from_text(description.to_yaml())
    assert again.lateral == description.lateral and again.sensor == description.sensor


def test_description_in_code():
    d = SeamDescription(lateral=(Sine(0.001, 0.1, start=0.05, end=0.25),), height=(Step(0.1, 0.0005), Ramp(0, 1, 0.001)))
    s = np.array([0.0, 0.075, 0.1, 0.3, 0.5])
    assert np.allclose(d.lateral_at(s), [0.0, 0.001 * np.sin(2 * np.pi * 0.75), 0.001 * np.sin(2 * np.pi), 0.0, 0.0])
    assert np.allclose(d.height_at(s), [0.0, 0.000075, 0.0006, 0.0008, 0.001])


@pytest.mark.parametrize("edit,message", [
    (("amplitude: 0.0015", "amplitude: 1.5"), "seam.yaml:6: lateral[0].amplitude: 1.5 m outside -0.1..0.1 m: millimetres"),
    (("kind: step", "kind: stair"), "seam.yaml:7: lateral[1].kind: unknown component kind 'stair'"),
    (("wavelength: 0.12", "wavelength: 0"), "seam.yaml:6: lateral[0].wavelength: 0 m must be positive"),
    (("  frame_id: laser", "  frame: laser"), "seam.yaml:12: sensor: unknown key 'frame'"),
    (("[[0.20, 0.22]]", "[[0.22, 0.20]]"), "seam.yaml:15: sensor.dropouts.intervals[0]: interval end 0.2 m"),
    (("joint: v_groove", "joint: tee"), "seam.yaml:3: joint: unknown joint 'tee'"),
    (("rate: 0.03", "rate: 3"), "seam.yaml:14: sensor.outliers.rate: 3 outside 0..1"),
    (("[0.1, 0.0002]", "[0.0, 0.0002]"), "seam.yaml:10: height[1].points[1]: s 0 m does not increase"),
    (("gap: 0.0012", "gap: 1.2"), "seam.yaml:4: gap: 1.2 m outside 0..0.05 m: millimetres"),
    (("seed: 42", "seed: forty-two"), "seam.yaml:2: seed: expected an integer"),
    (("{kind: ramp, start: 0.05,", "{kind: ramp, begin: 0.05,"), "seam.yaml:9: height[0]: unknown key 'begin'"),
    (("height: 4.0e-5}", "height: 4.0e-5"), "seam.yaml:14: not valid YAML: expected ',' or '}', but got ':' "
                                             "(while parsing a flow mapping started on line 13)"),
])
def test_description_errors_name_file_and_line(tmp_path, edit, message):
    p = tmp_path / "seam.yaml"
    p.write_text(YAML.replace(*edit))
    with pytest.raises(SeamDescriptionError) as err:
        SeamDescription.from_yaml(p)
    text = str(err.value)
    assert "\n" not in text
    assert text.startswith(str(tmp_path)) and message in text


def test_description_that_sums_beyond_the_sensor_range(tmp_path, path):
    d = SeamDescription(lateral=(Step(0.0, 0.07), Step(0.1, 0.05)))
    with pytest.raises(SeamDescriptionError, match="true lateral deviation reaches 0.12 m"):
        make_recording(tmp_path / "x", d, path)
    assert not (tmp_path / "x").exists()


def test_make_recording_refuses_an_existing_folder(tmp_path, description, path):
    (tmp_path / "there").mkdir()
    with pytest.raises(RecordingError, match="exists already"):
        make_recording(tmp_path / "there", description, path)


@pytest.mark.parametrize("change,message", [
    (lambda t, p, q, s: (t[::-1], p, q, s), "times do not increase at row 1"),
    (lambda t, p, q, s: (t, p[:-1], q, s), "position has shape"),
    (lambda t, p, q, s: (t, p, q * 2, s), "not a unit quaternion"),
    (lambda t, p, q, s: (t, p, q, s[::-1]), "path position s goes back"),
    (lambda t, p, q, s: (t, np.where(np.arange(len(t))[:, None] == 3, np.nan, p), q, s), "position is not finite at row 3"),
])
def test_sensor_path_checks(change, message):
    n = 10
    t, p = np.arange(n) * 0.01, np.column_stack([np.arange(n) * 1e-3, np.zeros(n), np.zeros(n)])
    q, s = np.tile([0, 0, 0, 1.0], (n, 1)), np.arange(n) * 1e-3
    SensorPath(t, p, q, s)
    with pytest.raises(SensorPathError, match=message):
        SensorPath(*change(t, p, q, s))


def test_sensor_path_line_orientation():
    sp = SensorPath.line([0, 0, 0], [0, 1, 0], speed=0.02, rate=100, length=0.1)
    assert len(sp) == 501 and sp.s[-1] == pytest.approx(0.1)
    # x along travel (+y world), z up, so y (left) is -x world: a 90 degree turn about z
    assert np.allclose(sp.orientation[0], [0, 0, np.sin(np.pi / 4), np.cos(np.pi / 4)])
