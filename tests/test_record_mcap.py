"""run.mcap: ROS 2 MCAP that rosbags' AnyReader and the mcap reader open, with the values the recorder was given."""
from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest
import yaml
from mcap.reader import make_reader
from rosbags.highlevel import AnyReader

import robots
from gateway.record import CYCLE_TOPICS, TOPICS, CycleSample, RecordError, RunRecorder
from gateway.record.cdr import quaternions
from gateway.record.synthetic import SyntheticSpec, record_synthetic

EPOCH = 1_700_000_000
CYCLES = 1200
SPEC = SyntheticSpec(cycles=CYCLES, movj_time=0.3, fault_node=3, fault_at=0.9)


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    folder, fed = record_synthetic(tmp_path_factory.mktemp("mcap") / "run", SPEC, bitrate=1_000_000, epoch=EPOCH,
                                   plots=False)
    with AnyReader([folder]) as reader:
        by_topic = {}
        for conn, ts, raw in reader.messages():
            by_topic.setdefault(conn.topic, []).append((ts, reader.deserialize(raw, conn.msgtype), raw, conn.msgtype))
        types = {c.topic: c.msgtype for c in reader.connections}
        counts = {c.topic: c.msgcount for c in reader.connections}
    return folder, fed, by_topic, types, counts


def _ns(t):
    return EPOCH * 1_000_000_000 + round(t * 1e9)


def test_anyreader_opens_the_folder_with_the_topics_and_types(run):
    folder, fed, by_topic, types, counts = run
    assert types == TOPICS
    for topic in CYCLE_TOPICS:
        assert counts[topic] == len(by_topic[topic]) == CYCLES
    assert counts["/seam/frames"] == len(fed["seam"]) > 100
    assert counts["/run/moves"] == 2
    assert counts["/seam/truth"] == 1
    assert counts["/seam/truth_frames"] == len(fed["truth"][0]["t"])
    meta = yaml.safe_load((folder / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["relative_file_paths"] == ["run.mcap"]
    assert meta["message_count"] == sum(counts.values())


def test_the_mcap_reader_reads_the_same_file(run):
    folder, fed, by_topic, types, counts = run
    with (folder / "run.mcap").open("rb") as f:
        reader = make_reader(f)
        header = reader.get_header()
        summary = reader.get_summary()
        seen = {}
        last = -1
        for schema, channel, message in reader.iter_messages(log_time_order=True):
            seen[channel.topic] = seen.get(channel.topic, 0) + 1
            assert message.log_time >= last
            last = message.log_time
            assert schema.encoding == "ros2msg" and channel.message_encoding == "cdr"
    assert header.profile == "ros2"
    assert seen == counts
    assert summary.statistics.message_count == sum(counts.values())
    assert len(summary.chunk_indexes) >= CYCLES // 100


def test_payloads_are_the_bytes_rosbags_itself_would_serialize(run):
    from gateway.record.messages import typestore
    folder, fed, by_topic, types, counts = run
    store = typestore()
    for topic, rows in by_topic.items():
        for ts, msg, raw, msgtype in rows[:5] + rows[-5:]:
            assert bytes(store.serialize_cdr(msg, msgtype)) == bytes(raw), topic


def test_joint_states_and_commands_round_trip(run):
    folder, fed, by_topic, types, counts = run
    names = list(robots.load("weld6").joint_names)
    for (ts, js, _, _), (_, jc, _, _), s in zip(by_topic["/joint_states"], by_topic["/joint_command"], fed["cycle"]):
        assert ts == _ns(s.t)
        assert js.header.stamp.sec * 1_000_000_000 + js.header.stamp.nanosec == ts
        assert list(js.name) == names == list(jc.name)
        np.testing.assert_array_equal(js.position, s.q_act)
        np.testing.assert_array_equal(js.velocity, s.qd_act)
        np.testing.assert_array_equal(js.effort, s.tau_act)
        np.testing.assert_array_equal(jc.position, s.q_cmd)
        assert len(jc.velocity) == 0 and len(jc.effort) == 0      # the synthetic run gives no feed-forward


def test_tcp_poses_and_corrections_round_trip(run):
    folder, fed, by_topic, types, counts = run
    for (_, act, _, _), (_, cmd, _, _), (_, corr, _, _), s in zip(
            by_topic["/tcp/actual"], by_topic["/tcp/command"], by_topic["/seam/correction"], fed["cycle"]):
        for msg, pose in ((act, s.tcp_act), (cmd, s.tcp_cmd)):
            assert msg.header.frame_id == "world"
            p, o = msg.pose.position, msg.pose.orientation
            np.testing.assert_array_equal([p.x, p.y, p.z], pose.p)
            # independent conversion: pinocchio's quaternion of the rotation matrix
            R = pin.Quaternion(o.w, o.x, o.y, o.z).toRotationMatrix()
            np.testing.assert_allclose(R, pose.R, atol=1e-12)
        np.testing.assert_array_equal([corr.vector.x, corr.vector.y, corr.vector.z], s.correction)


def test_drive_status_and_cycle_info_round_trip(run):
    folder, fed, by_topic, types, counts = run
    fault_seen = False
    for (_, ds, _, _), (_, ci, _, _), s in zip(by_topic["/drives/status"], by_topic["/run/cycle"], fed["cycle"]):
        assert list(ds.node_id) == [1, 2, 3, 4, 5, 6]
        assert list(ds.statusword) == list(s.statusword)
        assert list(ds.mode) == list(s.mode)
        np.testing.assert_array_equal(ds.following_error, s.following_error)
        assert list(ds.error_code) == list(s.error_code)
        # CiA-402 states: 0x1237 operation enabled (4), 0x0218 fault (7)
        assert list(ds.state) == [4 if w == 0x1237 else 7 for w in s.statusword]
        fault_seen |= 7 in list(ds.state)
        assert ci.move == s.move and ci.arc_on == s.arc_on
        assert ci.kind == (1 if s.kind == "MOVJ" else 2)
        assert ci.path_distance == s.path_distance and ci.compute_time == s.compute_time
        assert ci.late_frames == s.late_frames
    assert fault_seen


def test_bus_bits_per_cycle_count_the_frames_of_that_cycle(run):
    folder, fed, by_topic, types, counts = run
    # independently: every frame of cycle k is stamped in [t_k, t_k + 1 ms); bits 47 + 8n (11-bit id)
    t0 = [s.t for s in fed["cycle"]]
    bits = np.zeros(len(t0), int)
    worst = np.zeros(len(t0), int)
    frames = np.zeros(len(t0), int)
    for msg, _ in fed["frame"]:
        k = int(math.floor(msg.timestamp / 1e-3 + 1e-9))
        bits[k] += 47 + 8 * msg.dlc
        worst[k] += 55 + 10 * msg.dlc          # worst-case stuffing (DESIGN.md §2)
        frames[k] += 1
    got_bits = [ci.bus_bits for _, ci, _, _ in by_topic["/run/cycle"]]
    got_worst = [ci.bus_bits_worst for _, ci, _, _ in by_topic["/run/cycle"]]
    got_frames = [ci.frames for _, ci, _, _ in by_topic["/run/cycle"]]
    assert got_bits == bits.tolist()
    assert got_frames == frames.tolist()
    assert got_worst == worst.tolist()


def test_seam_frames_keep_capture_stamp_and_arrival_time(run):
    folder, fed, by_topic, types, counts = run
    for (ts, m, _, _), (t, f) in zip(by_topic["/seam/frames"], fed["seam"]):
        assert ts == _ns(t)
        assert m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec == _ns(f.t_capture)
        assert m.header.frame_id == "seam_sensor"
        assert m.seq == f.seq and m.valid == f.valid and m.joint_type == f.joint_type
        if f.valid:
            assert m.lateral == f.lateral and m.height == f.height
        else:
            assert math.isnan(m.lateral) and math.isnan(m.height)
        assert m.quality == pytest.approx(f.quality, abs=1e-7)


def test_moves_and_diagnostics(run):
    folder, fed, by_topic, types, counts = run
    moves = [m for _, m, _, _ in by_topic["/run/moves"]]
    assert [m.kind for m in moves] == ["MOVJ", "MOVL"]
    assert [m.line for m in moves] == [3, 5]
    given = fed["move"][1]
    assert moves[1].length == given.length
    assert moves[1].start.position.x == given.start.p[0]
    # the drive that faulted shows in /diagnostics as an ERROR entry, and the EMCY event as well
    statuses = [(ts, st) for ts, m, _, _ in by_topic["/diagnostics"] for st in m.status]
    fault = [(ts, st) for ts, st in statuses if st.hardware_id == "node 3" and st.level == 2]
    assert fault and fault[0][0] == _ns(SPEC.fault_at)
    assert any(kv.key == "statusword" and kv.value == "0x0218" for kv in fault[0][1].values)
    assert any(st.name == "hil run" and "EMCY 0x8611" in st.message for _, st in statuses)


def test_rolling_segments_are_each_complete(tmp_path):
    folder, fed = record_synthetic(tmp_path / "run", SyntheticSpec(cycles=700, movj_time=0.2), segment_seconds=0.25,
                                   report=False)
    files = sorted(p.name for p in folder.glob("run_*.mcap"))
    assert files == ["run_000.mcap", "run_001.mcap", "run_002.mcap"]
    for name in files:
        with (folder / name).open("rb") as f:
            assert make_reader(f).get_summary().statistics.message_count > 0
    with AnyReader([folder]) as reader:
        n = {c.topic: 0 for c in reader.connections}
        for conn, _, _ in reader.messages():
            n[conn.topic] += 1
    assert n["/joint_states"] == 700 and n["/seam/frames"] == len(fed["seam"])


def _sample(t, robot):
    q = np.array(robot.q_home)
    pose = robot.kinematics().fk(q)
    return CycleSample(t=t, q_cmd=q, q_act=q, qd_act=q * 0, tau_act=q * 0, statusword=[0x1237] * 6, mode=[8] * 6,
                       following_error=q * 0, tcp_cmd=pose, tcp_act=pose)


def test_bad_inputs_are_one_line_record_errors(tmp_path):
    robot = robots.load("weld6")
    with pytest.raises(RecordError, match="node ids"):
        RunRecorder(tmp_path / "a", robot=robot, nodes=[1, 2, 3])
    rec = RunRecorder(tmp_path / "b", robot=robot, nodes=range(1, 7), report=False)
    rec.cycle(_sample(0.0, robot))
    with pytest.raises(RecordError, match="not after the previous cycle"):
        rec.cycle(_sample(0.0, robot))
    bad = _sample(0.001, robot)
    bad.q_act = np.zeros(4)
    with pytest.raises(RecordError, match="cycle sample at t=0.001"):
        rec.cycle(bad)
    with pytest.raises(RecordError, match="level"):
        rec.event(0.0, "x", "loud")
    with pytest.raises(RecordError, match="seam truth"):
        rec.seam_truth(np.zeros((1, 3)))
    rec.close()
    with pytest.raises(RecordError, match="holds a run already"):
        RunRecorder(tmp_path / "b", robot=robot, nodes=range(1, 7))
    with pytest.raises(RecordError, match="chunk_seconds"):
        RunRecorder(tmp_path / "c", robot=robot, nodes=range(1, 7), chunk_seconds=0)


def test_quaternions_match_pinocchio_for_every_branch():
    rng = np.random.default_rng(3)
    Rs = [pin.exp3(rng.normal(size=3) * s) for s in (0.1, 1.0, 3.0) for _ in range(50)]
    Rs += [np.diag([1.0, -1.0, -1.0]), np.diag([-1.0, 1.0, -1.0]), np.diag([-1.0, -1.0, 1.0]), np.eye(3)]
    q = quaternions(np.array(Rs))
    for R, (x, y, z, w) in zip(Rs, q):
        ref = pin.Quaternion(R)
        sign = 1.0 if ref.w >= 0 else -1.0
        assert w >= 0.0
        np.testing.assert_allclose([x, y, z, w], sign * np.array([ref.x, ref.y, ref.z, ref.w]), atol=1e-12)


def test_boot_traffic_is_counted_apart_from_the_first_cycle(tmp_path):
    import can
    robot = robots.load("weld6")
    rec = RunRecorder(tmp_path / "r", robot=robot, nodes=range(1, 7), bitrate=1_000_000, report=False)
    sdo = can.Message(timestamp=0.0, arbitration_id=0x601, is_extended_id=False, data=bytes(8))
    for _ in range(40):
        rec.can_frame(sdo, False)
    rec.boot_done()
    assert (tmp_path / "r" / "can.log").read_text().count("\n") == 40     # on disk before the first cycle
    sync = can.Message(timestamp=0.001, arbitration_id=0x080, is_extended_id=False, data=b"")
    rec.can_frame(sync, False)
    rec.cycle(_sample(0.001, robot))
    data = rec.run_data()
    assert data.cycles["frames"].tolist() == [1] and data.cycles["bus_bits"].tolist() == [47]
    assert data.log["boot_frames"] == 40
    rec.close()


def test_columns_grow_in_blocks_without_losing_rows(tmp_path, monkeypatch):
    import gateway.record.recorder as recorder_module
    from gateway.record.columns import Columns
    cols = Columns({"a": ("<f8", (2,)), "b": ("<i4", ())}, block=16)
    for i in range(50):
        k = cols.next_row()
        cols.a[k] = (i, -i)
        cols.b[k] = i
        cols.commit()
    assert cols.slice(10, 40).b.tolist() == list(range(10, 40))       # across two block boundaries
    assert cols.view()["a"][:, 1].tolist() == [-i for i in range(50)]
    assert cols.last("b") == 49
    # a whole run with blocks smaller than a chunk: the record and the report see every row
    monkeypatch.setattr(recorder_module, "ROWS_PER_BLOCK", 64)
    folder, fed = record_synthetic(tmp_path / "run", SyntheticSpec(cycles=450, movj_time=0.1), plots=False)
    with AnyReader([folder]) as reader:
        conns = [c for c in reader.connections if c.topic in ("/joint_states", "/seam/frames")]
        rows = {"/joint_states": [], "/seam/frames": []}
        for conn, _, raw in reader.messages(connections=conns):
            rows[conn.topic].append(reader.deserialize(raw, conn.msgtype))
    assert [list(m.position) for m in rows["/joint_states"]] == [list(s.q_act) for s in fed["cycle"]]
    assert [m.seq for m in rows["/seam/frames"]] == [f.seq for _, f in fed["seam"]]
    report = __import__("json").loads((folder / "report.json").read_text())
    assert report["totals"]["cycles"] == 450
    assert report["totals"]["following_error_rad"]["joint_2_l"]["max"] == max(abs(s.following_error[1]) for s in fed["cycle"])
