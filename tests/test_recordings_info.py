"""info(): per-topic figures checked against counts computed independently (mcap library, sqlite3, the
README of the shared recordings, full deserialization) and on a bag with known gaps and backward stamps."""
import sqlite3

import numpy as np
import pytest
from mcap.reader import make_reader
from rosbags.rosbag1 import Reader as Ros1Reader

from gateway.recordings import info, open_recording
from gateway.recordings.rosmsgs import McapBagWriter, point_stamped, pose_stamped
from shared_recordings import SHARED

R = SHARED
REF = R / "rosbag2_reference"


def expected_stats(times_ns):
    t = np.sort(np.asarray(times_ns, dtype=np.int64))
    dt = np.diff(t) * 1e-9
    med = np.median(dt)
    return {"count": len(t), "start": int(t[0]), "end": int(t[-1]), "min": dt.min(), "max": dt.max(),
            "median": med, "gaps": int((dt > 3 * med).sum()), "rate": (len(t) - 1) / ((t[-1] - t[0]) * 1e-9)}


def check(stats, exp):
    assert stats.count == exp["count"]
    assert (stats.start_ns, stats.end_ns) == (exp["start"], exp["end"])
    assert stats.interval_min_s == pytest.approx(exp["min"])
    assert stats.interval_max_s == pytest.approx(exp["max"])
    assert stats.interval_median_s == pytest.approx(exp["median"])
    assert len(stats.gaps) == exp["gaps"]
    assert stats.rate_hz == pytest.approx(exp["rate"])


def mcap_times(files):
    times = {}
    for f in files:
        with open(f, "rb") as fh:
            for _, channel, message in make_reader(fh).iter_messages():
                times.setdefault(channel.topic, []).append(message.log_time)
    return times


def test_split_mcap_bag_against_the_mcap_library():
    times = mcap_times(sorted((REF / "mcap__wbag").glob("*.mcap")))
    i = info(REF / "mcap__wbag")
    assert {t.topic for t in i.topics} == set(times)
    for topic, ts in times.items():
        check(i.topic(topic), expected_stats(ts))
    assert i.message_count == sum(len(v) for v in times.values()) == 6074
    assert i.start_ns == min(min(v) for v in times.values())
    assert i.end_ns == max(max(v) for v in times.values())


def test_sqlite_bag_against_sqlite():
    db = sqlite3.connect(next((REF / "sqlite3__cdr_test").glob("*.db3")))
    rows = db.execute("select topics.name, messages.timestamp from messages join topics "
                      "on messages.topic_id = topics.id").fetchall()
    times = {}
    for name, ts in rows:
        times.setdefault(name, []).append(ts)
    i = info(REF / "sqlite3__cdr_test")
    for topic, ts in times.items():
        check(i.topic(topic), expected_stats(ts))
    # the same bag in MCAP gives the same figures
    m = info(REF / "mcap__cdr_test")
    assert [(t.topic, t.count, t.start_ns, t.end_ns) for t in m.topics] == \
           [(t.topic, t.count, t.start_ns, t.end_ns) for t in i.topics]


def test_ros1_bag_against_the_readme_and_raw_index():
    path = R / "ros1/robot_localization__test1.bag"
    i = info(path)
    # the README of the shared recordings: 11,865 IMU at 30 Hz, 3,952 odometry at 10 Hz, 989 fixes at 2.5 Hz, 395 s
    assert {t.topic: t.count for t in i.topics} == {"/imu/data": 11865, "/husky_velocity_controller/odom": 3952,
                                                   "/fix": 989}
    assert i.topic("/imu/data").rate_hz == pytest.approx(30, rel=0.01)
    assert i.topic("/husky_velocity_controller/odom").rate_hz == pytest.approx(10, rel=0.01)
    assert i.topic("/fix").rate_hz == pytest.approx(2.5, rel=0.01)
    assert i.duration_s == pytest.approx(395, abs=1)
    times = {}
    with Ros1Reader(path) as r:
        for conn, ts, _ in r.messages():
            times.setdefault(conn.topic, []).append(ts)
    for topic, ts in times.items():
        check(i.topic(topic), expected_stats(ts))
    # "bag time runs about 25 ms behind the IMU header stamps"
    assert 0.020 < i.topic("/imu/data").stamp_lag_mean_s < 0.030
    assert all(not t.backwards for t in i.topics)


def test_header_stamps_read_fast_equal_full_decoding():
    for path, topic in ((R / "ros1/robot_localization__test1.bag", "/fix"),
                        (R / "ros1/sick_scan_xd__rms_1xxx_lms_1xx_movement_off.bag", "/radar")):
        with open_recording(path) as rec:
            for k, m in enumerate(rec.messages([topic])):
                h = rec.decode(m).header
                assert rec.header_stamp_ns(m) == h.stamp.sec * 1_000_000_000 + h.stamp.nanosec
                if k > 50:
                    break


def test_empty_topic_and_skipped_topics_are_reported():
    i = info(REF / "mcap__bag_with_topics_and_service_events")
    empty = i.topic("/events/write_split")
    assert empty.empty and empty.rate_hz is None and empty.start_ns is None
    assert len(i.skipped) == 2
    text = i.render()
    assert "0 (empty)" in text and text.count("skipped") == 2 and "service-event" in text


@pytest.fixture(scope="module")
def timing_bag(tmp_path_factory):
    """A 100 Hz pose topic with two dropouts, and stamps that go backwards at frames 30 and 70."""
    out = tmp_path_factory.mktemp("timing") / "bag"
    t0 = 1_700_000_000_000_000_000
    log = [t0 + k * 10_000_000 for k in range(100)]
    log = [x + (50_000_000 if k >= 40 else 0) + (20_000_000 if k >= 80 else 0) for k, x in enumerate(log)]
    stamps = [x - 2_000_000 for x in log]           # captured 2 ms before logging
    stamps[30] -= 15_000_000
    stamps[70] -= 30_000_000
    with McapBagWriter(out) as bag:
        bag.add("/pose", "geometry_msgs/msg/PoseStamped")
        bag.add("/point", "geometry_msgs/msg/PointStamped")
        for k in range(100):
            bag.write("/pose", log[k], pose_stamped(stamps[k], "world", (k, 0, 0), (0, 0, 0, 1)))
            if k % 10 == 0:
                bag.write("/point", log[k] + 1, point_stamped(log[k], "world", (0, 0, 0)))
    return out, log, stamps


def test_gaps_and_backward_stamps(timing_bag):
    out, log, stamps = timing_bag
    i = info(out)
    pose = i.topic("/pose")
    assert pose.count == 100
    assert [g.after_ns for g in pose.gaps] == [log[39], log[79]]
    assert [g.length_s for g in pose.gaps] == pytest.approx([0.060, 0.030])
    assert [b.index for b in pose.backwards] == [30, 70]
    assert pose.backwards[1].previous_ns - pose.backwards[1].stamp_ns == stamps[69] - stamps[70]
    lag = np.mean(np.array(log) - np.array(stamps)) * 1e-9
    assert pose.stamp_lag_mean_s == pytest.approx(lag)
    assert pose.rate_hz == pytest.approx(99 / ((log[-1] - log[0]) * 1e-9))
    point = i.topic("/point")
    assert point.count == 10 and not point.backwards
    text = i.render()
    assert "2 intervals longer than 3x the median" in text
    assert "header stamps go backwards 2 times" in text and "message 70" in text
