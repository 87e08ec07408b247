"""report.json's figures agree with what this test recomputes from run.mcap (read with rosbags)."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest
from rosbags.highlevel import AnyReader

import robots
from gateway.record import load_run
from gateway.record.synthetic import SyntheticSpec, record_synthetic
from gateway.report import build, format_summary
from gateway.report.figures import stats
from gateway.report.geometry import nearest_on_polyline, rotation_angles

SPEC = SyntheticSpec(cycles=2500, movj_time=0.3, fault_node=3, fault_at=2.2)
EPOCH = 1_700_000_000


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    folder, fed = record_synthetic(tmp_path_factory.mktemp("figures") / "run", SPEC, bitrate=500_000, epoch=EPOCH,
                                   plots=False, summary={"stop_reason": "drive fault", "program": "synthetic.yaml"})
    report = json.loads((folder / "report.json").read_text(),
                        parse_constant=lambda c: pytest.fail(f"report.json holds {c}"))
    rec = {}
    with AnyReader([folder]) as reader:
        for conn, ts, raw in reader.messages():
            rec.setdefault(conn.topic, []).append((ts, reader.deserialize(raw, conn.msgtype)))
    return folder, fed, report, rec


def _arr(rows, get):
    return np.array([get(m) for _, m in rows], dtype=float)


def test_following_errors_and_torques_per_joint(run):
    folder, fed, report, rec = run
    names = robots.load("weld6").joint_names
    ferr = _arr(rec["/drives/status"], lambda m: m.following_error)
    tau = _arr(rec["/joint_states"], lambda m: m.effort)
    robot = robots.load("weld6")
    tot = report["totals"]
    for j, nm in enumerate(names):
        assert tot["following_error_rad"][nm]["max"] == pytest.approx(np.max(np.abs(ferr[:, j])), rel=1e-12)
        assert tot["following_error_rad"][nm]["rms"] == pytest.approx(math.sqrt(np.mean(ferr[:, j] ** 2)), rel=1e-12)
        peak = np.max(np.abs(tau[:, j]))
        assert tot["torque_Nm"][nm]["peak"] == pytest.approx(peak, rel=1e-12)
        d = robot.drives[j]
        assert tot["torque_Nm"][nm]["motor_peak_percent_rated"] == pytest.approx(
            100 * peak / d.gear_ratio / d.motor.rated_torque, rel=1e-12)


def test_totals_duration_cycles_and_seam_frames(run):
    folder, fed, report, rec = run
    tot = report["totals"]
    t = (np.array([ts for ts, _ in rec["/joint_states"]]) - EPOCH * 10**9) * 1e-9
    assert tot["cycles"] == len(t) == SPEC.cycles
    assert tot["duration_sim_s"] == pytest.approx(t[-1] - t[0], abs=1e-9)
    assert tot["cycle_period_s"] == pytest.approx(SPEC.cycle, rel=1e-9)
    wall = _arr(rec["/run/cycle"], lambda m: m.wall_time)
    assert tot["duration_wall_s"] == pytest.approx(wall[-1] - wall[0], rel=1e-12)
    assert tot["real_time_factor"] == pytest.approx((t[-1] - t[0]) / (wall[-1] - wall[0]), rel=1e-9)
    valid = [m.valid for _, m in rec["/seam/frames"]]
    assert tot["seam_frames"]["count"] == len(valid) and tot["seam_frames"]["valid"] == sum(valid)
    assert tot["late_frames"] == sum(m.late_frames for _, m in rec["/run/cycle"])
    assert tot["stop_reason"] == "drive fault" and report["summary"]["program"] == "synthetic.yaml"
    ct = _arr(rec["/run/cycle"], lambda m: m.compute_time)
    assert tot["compute_time_s"]["max"] == pytest.approx(ct.max()) and tot["compute_time_s"]["over_period"] == 0


def _seam_axes(tangent, tool_z):
    # x along the seam, z: away from the workpiece along the torch axis, made normal to x; y = z × x
    x = tangent / np.linalg.norm(tangent)
    z = -tool_z - np.dot(-tool_z, x) * x
    z /= np.linalg.norm(z)
    return np.cross(z, x), z


def test_tracking_error_against_the_truth(run):
    folder, fed, report, rec = run
    world = np.array([[p.pose.position.x, p.pose.position.y, p.pose.position.z] for p in rec["/seam/truth"][0][1].poses])
    arc = [m.arc_on for _, m in rec["/run/cycle"]]
    lat, hgt, tot = [], [], []
    for (_, pose), on in zip(rec["/tcp/actual"], arc):
        if not on:
            continue
        p = np.array([pose.pose.position.x, pose.pose.position.y, pose.pose.position.z])
        o = pose.pose.orientation
        q = np.array([o.x, o.y, o.z, o.w])
        tool_z = np.array([2 * (q[0] * q[2] + q[1] * q[3]), 2 * (q[1] * q[2] - q[0] * q[3]), 1 - 2 * (q[0] ** 2 + q[1] ** 2)])
        # brute force over every segment of the true seam
        A, B = world[:-1], world[1:]
        uu = np.clip(np.einsum("ij,ij->i", p - A, B - A) / np.einsum("ij,ij->i", B - A, B - A), 0.0, 1.0)
        i = int(np.argmin(np.linalg.norm(p - (A + uu[:, None] * (B - A)), axis=1)))
        u = uu[i]
        if (i == 0 and u <= 0.0) or (i == len(world) - 2 and u >= 1.0):
            continue                        # beyond the ends of the seam
        e = p - (world[i] + u * (world[i + 1] - world[i]))
        y, z = _seam_axes(world[i + 1] - world[i], tool_z)
        lat.append(e @ y)
        hgt.append(e @ z)
        tot.append(np.linalg.norm(e))
    got = report["totals"]["tracking"]
    assert got["against"] == "ground truth" and got["error_m"]["cycles"] == len(tot)
    for key, v in (("lateral", lat), ("height", hgt), ("total", tot)):
        v = np.abs(np.array(v))
        assert got["error_m"][key]["rms"] == pytest.approx(math.sqrt(np.mean(v ** 2)), rel=1e-9)
        assert got["error_m"][key]["max"] == pytest.approx(v.max(), rel=1e-9)
        assert got["error_m"][key]["p95"] == pytest.approx(np.percentile(v, 95), rel=1e-9)
    # the made-up correction trails the truth by 2 mm on a 1.5 mm, 40 mm sine: ~0.47 mm of lateral error
    assert 0.35e-3 < got["error_m"]["lateral"]["max"] < 0.5e-3


def test_sensor_error_against_the_truth_frames(run):
    folder, fed, report, rec = run
    truth = {m.header.stamp.sec * 10**9 + m.header.stamp.nanosec: m for _, m in rec["/seam/truth_frames"]}
    dl = []
    for _, m in rec["/seam/frames"]:
        key = m.header.stamp.sec * 10**9 + m.header.stamp.nanosec
        if m.valid and key in truth:
            dl.append(m.lateral - truth[key].lateral)
    se = report["totals"]["seam_frames"]["sensor_error_m"]
    assert se["matched"] == len(dl) > 100
    assert se["lateral"]["rms"] == pytest.approx(math.sqrt(np.mean(np.square(dl))), rel=1e-9)


def test_move_deviation_figures(run):
    folder, fed, report, rec = run
    moves = report["moves"]
    assert [m["kind"] for m in moves] == ["MOVJ", "MOVL"]
    cyc = [m for _, m in rec["/run/cycle"]]
    t = (np.array([ts for ts, _ in rec["/run/cycle"]]) - EPOCH * 10**9) * 1e-9
    pa = np.array([[m.pose.position.x, m.pose.position.y, m.pose.position.z] for _, m in rec["/tcp/actual"]])
    pc = np.array([[m.pose.position.x, m.pose.position.y, m.pose.position.z] for _, m in rec["/tcp/command"]])
    corr = np.array([[m.vector.x, m.vector.y, m.vector.z] for _, m in rec["/seam/correction"]])
    for m in moves:
        # a move's cycles: its index, t_start ≤ t ≤ t_end (to 0.1 µs: the record keeps ns)
        rows = [k for k, c in enumerate(cyc) if c.move == m["index"] and m["t_start"] - 1e-7 <= t[k] <= m["t_end"] + 1e-7]
        assert m["cycles"] == len(rows) > 0
        dev = np.linalg.norm(pa[rows] - pc[rows], axis=1)
        assert m["tcp_deviation_m"]["max"] == pytest.approx(dev.max(), rel=1e-12)
        assert m["tcp_deviation_m"]["rms"] == pytest.approx(math.sqrt(np.mean(dev ** 2)), rel=1e-12)
        assert m["duration_s"] == pytest.approx(m["t_end"] - m["t_start"])
    movl = moves[1]
    rows = [k for k, c in enumerate(cyc) if c.move == 1 and movl["t_start"] - 1e-7 <= t[k] <= movl["t_end"] + 1e-7]
    a, b = pc[rows[0]] - corr[rows[0]], pc[rows[-1]] - corr[rows[-1]]
    d = []
    for k in rows:
        r = pa[k] - corr[k] - a
        d.append(np.linalg.norm(r - np.dot(r, b - a) / np.dot(b - a, b - a) * (b - a)))
    assert movl["line_deviation_m"]["max"] == pytest.approx(max(d), rel=1e-9)
    assert movl["line_deviation_m"]["rms"] == pytest.approx(math.sqrt(np.mean(np.square(d))), rel=1e-9)
    assert movl["length"] == pytest.approx(fed["move"][1].length)


def test_bus_load_from_the_can_log(run):
    import can
    folder, fed, report, rec = run
    bits = np.zeros(SPEC.cycles)
    worst = np.zeros(SPEC.cycles)
    for msg in can.LogReader(folder / "can.log"):
        k = int(round((msg.timestamp - EPOCH) * 1e6)) // 1000     # frames of cycle k lie in [k, k + 1) ms
        bits[k] += 47 + 8 * msg.dlc
        worst[k] += 55 + 10 * msg.dlc
    load = bits / (500_000 * SPEC.cycle)
    bus = report["totals"]["bus"]
    assert bus["load_mean"] == pytest.approx(load.mean(), rel=1e-6)
    assert bus["load_max"] == pytest.approx(load.max(), rel=1e-6)
    assert bus["load_worst_max"] == pytest.approx((worst / (500_000 * SPEC.cycle)).max(), rel=1e-6)
    assert bus["cycles_over_capacity"] == int(np.count_nonzero(load > 1.0))
    assert bus["frames"] == len(fed["frame"])


def test_faults_and_events(run):
    folder, fed, report, rec = run
    f = report["totals"]["faults"]
    assert f["count"] == 1 and f["drives"][0]["node"] == 3 and f["drives"][0]["error_code"] == "0x8611"
    assert f["drives"][0]["t"] == pytest.approx(SPEC.fault_at)
    faulted = sum(any(s == 0x0218 for s in m.statusword) for _, m in rec["/drives/status"])
    assert f["cycles_in_fault"] == faulted > 0
    assert report["events"] == [{"t": pytest.approx(SPEC.fault_at), "level": "error",
                                 "text": "EMCY 0x8611 from node 3: following error"}]


def test_the_report_made_again_from_the_record_alone_is_the_same(run):
    folder, fed, report, rec = run
    again = build(load_run(folder), report["summary"])
    # the record keeps times in ns: figures agree to rounding
    _same(again["totals"], report["totals"], "totals")
    _same(again["moves"], report["moves"], "moves")


def _same(a, b, where):
    if isinstance(a, dict):
        assert set(a) == set(b), where
        for k in a:
            _same(a[k], b[k], f"{where}.{k}")
    elif isinstance(a, list):
        assert len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b)):
            _same(x, y, f"{where}[{i}]")
    elif isinstance(a, float) and isinstance(b, float):
        assert a == pytest.approx(b, rel=1e-9, abs=1e-12), where
    else:
        assert a == b, where


def test_summary_text_names_the_main_figures(run):
    folder, fed, report, rec = run
    text = format_summary(report)
    for word in ("simulated time", "real-time factor", "tracking error", "following error", "bus load", "faults",
                 "drive fault"):
        assert word in text
    rms = report["totals"]["tracking"]["error_m"]["total"]["rms"]
    assert f"{rms * 1e3:.3f} mm" in text


def test_stats_and_geometry_helpers():
    s = stats(np.array([3.0, -4.0, np.nan]), p95=True)
    assert s["max"] == 4.0 and s["rms"] == pytest.approx(math.sqrt(12.5))
    assert stats(np.array([np.nan])) is None
    rng = np.random.default_rng(5)
    # a wiggly polyline and points that advance along it
    sp = np.linspace(0, 1, 300)
    poly = np.stack([sp, 0.05 * np.sin(12 * sp), 0.02 * sp ** 2], axis=1)
    pts = poly[::3] + rng.normal(0, 0.004, (100, 3))
    foot, seg, u = nearest_on_polyline(pts, poly, window=8, block=16)
    for p, f in zip(pts, foot):
        A, B = poly[:-1], poly[1:]
        uu = np.clip(np.einsum("ij,ij->i", p - A, B - A) / np.einsum("ij,ij->i", B - A, B - A), 0, 1)
        best = np.min(np.linalg.norm(p - (A + uu[:, None] * (B - A)), axis=1))
        assert np.linalg.norm(p - f) == pytest.approx(best, abs=1e-12)
    kin = robots.load("weld6").kinematics()
    q = np.array(robots.load("weld6").q_home)
    P = [kin.fk(q + rng.normal(0, 0.2, 6)) for _ in range(20)]
    ang = rotation_angles(np.array([a.R for a in P[:10]]), np.array([b.R for b in P[10:]]))
    np.testing.assert_allclose(ang, [a.distance(b)[1] for a, b in zip(P[:10], P[10:])], atol=1e-12)
