"""read_seam: which topic, the refusals of bags without seam data, sanity limits, poses from tf,
SeamFrame in ROS 1, LaserScan profiles through an extractor."""

import numpy as np
import pytest
from rosbags.rosbag1 import Writer as Ros1Writer

from gateway.recordings import (SEAM_FRAME, FilletExtractor, JointType, ProfileGeometry, RecordingError,
                                SeamRecordingError, read_seam, seam_frame_definition, typestore)
from gateway.recordings.rosmsgs import McapBagWriter, header, pose_stamped
from shared_recordings import SHARED

R = SHARED
REF = R / "rosbag2_reference"
T0 = 1_700_000_000_000_000_000


@pytest.mark.parametrize("path,topic,words", [
    (R / "ros1/robot_localization__test1.bag", None,
     ["not a seam recording", "/imu/data (sensor_msgs/msg/Imu, 11865)", "nav_msgs/msg/Odometry"]),
    (R / "ros1/sick_scan_xd__rms_1xxx_lms_1xx_movement_off.bag", None,
     ["several laser-profile topics", "/sick_lms_1xx/scan LaserScan", "/cloud PointCloud2", "topic="]),
    (R / "ros1/sick_scan_xd__rms_1xxx_lms_1xx_movement_off.bag", "/sick_lms_1xx/scan",
     ["LaserScan profiles span", "not a seam-sensor profile"]),
    (R / "ros1/sick_scan_xd__rms_1xxx_lms_1xx_movement_off.bag", "/cloud", ["leave the laser plane"]),
    (R / "ros1/sick_scan_xd__rms_1xxx_lms_1xx_movement_off.bag", "/radar",
     ["/radar is sick_scan/msg/RadarScan", "not seam frames or laser profiles"]),
    (R / "ros1/embag__test.bag", "/luminar_pointcloud", ["leave the laser plane", "3-D cloud"]),
    (R / "ros1/embag__test.bag", "/base_scan", ["LaserScan profiles span"]),
    (REF / "mcap__bag_with_topics_and_service_events", None, ["not a seam recording", "test_msgs/msg/Strings"]),
    (REF / "mcap__bag_with_topics_and_service_events", "/test_service1/_service_event",
     ["cannot be read", "service-event"]),
    (REF / "mcap__cdr_test", None, ["not a seam recording", "test_msgs/msg/BasicTypes"]),
    (REF / "sqlite3__cdr_test", "/nope", ["no topic /nope", "/array_topic"]),
    (REF / "mcap__wbag", None, ["not a seam recording", "std_msgs/msg/String"]),
    (REF / "mcap__reindex_test_bags__multiple_files", None, ["not a seam recording", "/chatter"]),
])
def test_recordings_without_seam_data_say_what_they_hold(path, topic, words):
    with pytest.raises(SeamRecordingError) as err:
        read_seam(path, topic)
    text = str(err.value)
    assert "\n" not in text and str(path) in text
    for w in words:
        assert w in text


def frame(store_version, ns, frame_id="sensor", **kw):
    store = typestore(store_version)
    Frame = store.types[SEAM_FRAME]
    h = store.types["std_msgs/msg/Header"]
    t = store.types["builtin_interfaces/msg/Time"](sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)
    hdr = h(seq=kw.pop("hseq", 0), stamp=t, frame_id=frame_id) if store_version == 1 else h(stamp=t, frame_id=frame_id)
    values = dict(seq=0, lateral=0.0, height=0.0, quality=0.9, valid=True, joint_type=1, gap=0.0)
    values.update(kw)
    return Frame(header=hdr, **values)


def seam_bag(path, frames, extra=()):
    with McapBagWriter(path) as bag:
        bag.add("/seam/frames", SEAM_FRAME)
        for topic, msgtype, _ in extra:
            bag.add(topic, msgtype)
        # logged in list order, 1 us after the captures (so a stamp out of order stays out of order)
        stamps = sorted(f.header.stamp.sec * 1_000_000_000 + f.header.stamp.nanosec for f in frames)
        rows = [(ns + 1000, "/seam/frames", f) for ns, f in zip(stamps, frames)]
        rows += [(ns, topic, msg) for topic, _, msgs in extra for ns, msg in msgs]
        for ns, topic, msg in sorted(rows, key=lambda r: r[0]):
            bag.write(topic, ns, msg)
    return path


def test_ros1_seam_frames_read(tmp_path):
    store = typestore(1)
    path = tmp_path / "seam.bag"
    lat = np.linspace(-0.002, 0.002, 50)
    with Ros1Writer(path) as w:
        conn = w.add_connection("/sensor/seam", SEAM_FRAME, typestore=store)
        for k in range(50):
            ns = T0 + k * 4_000_000
            msg = frame(1, ns, seq=k, lateral=float(lat[k]), height=0.001, hseq=k, joint_type=int(JointType.LAP))
            w.write(conn, ns + 2_000_000, store.serialize_ros1(msg, SEAM_FRAME))
    track = read_seam(path)
    assert track.topic == "/sensor/seam" and len(track) == 50
    assert np.allclose(track.lateral, lat) and np.all(track.height == 0.001)
    assert np.all(track.latency == pytest.approx(0.002))
    assert set(track.joint_type) == {int(JointType.LAP)}
    assert any("no sensor pose" in n for n in track.notes)
    # the definition in the bag is ours
    assert "float64 lateral" in seam_frame_definition()


def test_implausible_frames_are_refused(tmp_path):
    ok = [frame(2, T0 + k * 1_000_000, seq=k, lateral=0.001) for k in range(20)]
    mm = ok[:5] + [frame(2, T0 + 5_000_000, seq=5, lateral=5.0)] + ok[6:]
    with pytest.raises(RecordingError, match=r"frame 5: lateral 5 m is beyond the sanity limit \+-0.1 m.*millimetres"):
        read_seam(seam_bag(tmp_path / "mm", mm))
    back = ok[:10] + [frame(2, T0 + 3_000_000, seq=10)] + ok[11:]
    with pytest.raises(RecordingError, match="capture stamps go backwards at frame 10 of 20"):
        read_seam(seam_bag(tmp_path / "back", back))
    nan = ok[:3] + [frame(2, T0 + 3_000_000, seq=3, height=float("nan"))] + ok[4:]
    with pytest.raises(RecordingError, match="frame 3 is valid but its height is nan"):
        read_seam(seam_bag(tmp_path / "nan", nan))
    q = ok[:7] + [frame(2, T0 + 7_000_000, seq=7, quality=1.5)] + ok[8:]
    with pytest.raises(RecordingError, match="frame 7: quality 1.5 outside 0..1"):
        read_seam(seam_bag(tmp_path / "q", q))
    joint = ok[:2] + [frame(2, T0 + 2_000_000, seq=2, joint_type=9)] + ok[3:]
    with pytest.raises(RecordingError, match="unknown joint_type 9"):
        read_seam(seam_bag(tmp_path / "joint", joint))
    ids = ok[:2] + [frame(2, T0 + 2_000_000, "other")] + ok[3:]
    with pytest.raises(RecordingError, match="2 different frame_ids"):
        read_seam(seam_bag(tmp_path / "ids", ids))
    # an invalid frame may carry anything: it is not used
    fine = ok[:4] + [frame(2, T0 + 4_000_000, seq=4, valid=False, lateral=float("nan"), quality=0.0)] + ok[5:]
    assert read_seam(seam_bag(tmp_path / "fine", fine)).valid.sum() == 19


def test_empty_seam_topic(tmp_path):
    with pytest.raises(SeamRecordingError, match="/seam/frames: the topic is empty"):
        read_seam(seam_bag(tmp_path / "empty", []))


def rot_z(a):
    return np.array([0.0, 0.0, np.sin(a / 2), np.cos(a / 2)])


def tf_message(transforms):
    store = typestore(2)
    T = store.types
    out = []
    for ns, parent, child, xyz, q in transforms:
        tr = T["geometry_msgs/msg/Transform"](
            translation=T["geometry_msgs/msg/Vector3"](x=float(xyz[0]), y=float(xyz[1]), z=float(xyz[2])),
            rotation=T["geometry_msgs/msg/Quaternion"](x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3])))
        out.append(T["geometry_msgs/msg/TransformStamped"](header=header(ns, parent), child_frame_id=child,
                                                          transform=tr))
    return T["tf2_msgs/msg/TFMessage"](transforms=out)


def test_sensor_pose_from_a_tf_chain(tmp_path):
    # world -> tool moves along x at 0.1 m/s and turns about z at 0.5 rad/s, sampled at 20 Hz on /tf;
    # tool -> sensor is a fixed look-ahead of 30 mm along the tool's x, on /tf_static
    tf = []
    for k in range(21):
        ns = T0 + k * 50_000_000
        t = k * 0.05
        tf.append((ns, tf_message([(ns, "world", "tool", (0.1 * t, 0.0, 0.2), rot_z(0.5 * t))])))
    static = [(T0, tf_message([(T0, "tool", "sensor", (0.03, 0.0, 0.0), (0, 0, 0, 1))]))]
    stamps = T0 + np.arange(0, 1_000_000_001, 7_000_000)             # 7 ms: between the tf samples
    frames = [frame(2, int(ns), seq=k) for k, ns in enumerate(stamps)]
    path = seam_bag(tmp_path / "tf", frames, [("/tf", "tf2_msgs/msg/TFMessage", tf),
                                              ("/tf_static", "tf2_msgs/msg/TFMessage", static)])
    track = read_seam(path)
    assert track.pose_frame == "world" and track.pose_source == "tf world -> sensor"
    t = (stamps - T0) * 1e-9
    yaw = 0.5 * t                                                   # slerp about one axis is linear in angle
    expect = np.column_stack([0.1 * t + 0.03 * np.cos(yaw), 0.03 * np.sin(yaw), np.full_like(t, 0.2)])
    assert np.allclose(track.pose[:, :3], expect, atol=1e-9)
    q = track.pose[:, 3:]
    assert np.allclose(np.abs(q[:, 3]), np.cos(yaw / 2), atol=1e-9) and np.allclose(q[:, :2], 0, atol=1e-12)


def test_captures_outside_the_poses_get_nan_and_a_note(tmp_path):
    poses = [(T0 + k * 10_000_000, pose_stamped(T0 + k * 10_000_000, "world", (k * 1e-3, 0, 0), (0, 0, 0, 1)))
             for k in range(10)]
    frames = [frame(2, T0 + k * 10_000_000, seq=k) for k in range(15)]
    track = read_seam(seam_bag(tmp_path / "p", frames, [("/robot/sensor_pose", "geometry_msgs/msg/PoseStamped",
                                                         poses)]))
    assert track.pose_source == "/robot/sensor_pose"
    assert np.allclose(track.pose[:10, 0], np.arange(10) * 1e-3)
    assert np.isnan(track.pose[10:]).all()
    assert any("5 of 15 captures lie outside" in n for n in track.notes)


def laser_scan(ns, ranges, angle_min, increment):
    T = typestore(2).types
    return T["sensor_msgs/msg/LaserScan"](header=header(ns, "scanner"), angle_min=float(angle_min),
                                          angle_max=float(angle_min + increment * (len(ranges) - 1)),
                                          angle_increment=float(increment), time_increment=0.0, scan_time=0.01,
                                          range_min=0.02, range_max=0.5, ranges=np.asarray(ranges, np.float32),
                                          intensities=np.zeros(0, np.float32))


def test_laser_scan_profiles_through_the_fillet_extractor(tmp_path):
    # a virtual profile scanner 100 mm above a 90 degree fillet whose corner wanders sideways
    standoff = 0.1
    a = np.linspace(-0.2, 0.2, 600)
    corners = 0.002 * np.sin(np.arange(30) / 5.0)
    scans = []
    for k, y0 in enumerate(corners):
        # ray (sin a, standoff - cos a * r) meets z = |y - y0| (plates at 45 deg): solve for r on each side
        r = np.empty_like(a)
        for side in (1, -1):
            # standoff - r cos a = side * (r sin a - y0)  ->  r = (standoff + side * y0) / (cos a + side * sin a)
            rs = (standoff + side * y0) / (np.cos(a) + side * np.sin(a))
            ys = rs * np.sin(a)
            mine = (ys - y0) * side >= 0
            r[mine] = rs[mine]
        scans.append((T0 + k * 10_000_000, laser_scan(T0 + k * 10_000_000, r, a[0], a[1] - a[0])))
    with McapBagWriter(tmp_path / "scan") as bag:
        bag.add("/profile", "sensor_msgs/msg/LaserScan")
        for ns, msg in scans:
            bag.write("/profile", ns, msg)
    track = read_seam(tmp_path / "scan", extractor="fillet", geometry=ProfileGeometry(scan_standoff=standoff))
    assert track.valid.all() and track.extractor == "fillet" and track.frame_id == "scanner"
    assert np.allclose(track.lateral, corners, atol=2e-6)
    assert np.allclose(track.height, 0.0, atol=2e-6)        # float32 ranges: micrometres
    auto = read_seam(tmp_path / "scan")                       # auto picks the fillet, tares the standoff
    assert auto.extractor == "fillet" and any("standoff taken from the first profile" in n for n in auto.notes)
    # a callable works as an extractor too
    custom = read_seam(tmp_path / "scan", extractor=FilletExtractor(), geometry=ProfileGeometry(scan_standoff=standoff))
    assert np.allclose(custom.lateral, track.lateral)
    with pytest.raises(SeamRecordingError, match="unknown extractor 'tee'"):
        read_seam(tmp_path / "scan", extractor="tee")
    with pytest.raises(SeamRecordingError, match="none of its 30 profiles gives a seam with the groove extractor"):
        read_seam(tmp_path / "scan", extractor="groove", geometry=ProfileGeometry(scan_standoff=standoff))
