"""The queue and its filter (spatter median, centred tricube line, bridge/extrapolate/lead-in, lost), and
the tracker around it (quality gate, pose history at capture time, rate bound, dropout stop), on a
straight nominal path with hand-made frames: no robot, no bus."""
import math
import re
from types import SimpleNamespace

import numpy as np
import pytest

import robots
from drives.sensors import DEFAULT_SENSOR, SensorDescription
from gateway.tracking import (NominalPath, QueueOptions, SeamQueue, SeamTracker, SensorFrame, TrackerConfig,
                              TrackerError)
from gateway.tracking.seam_queue import BRIDGE, EXTRAPOLATE, FIT, LEAD_IN, LOST

CYCLE = 4e-3           # s: a coarse controller cycle keeps these loops short; the tracker does not mind


def line_queue(d, value, slope, options=None, spikes=()):
    q = SeamQueue(options)
    for k, x in enumerate(d):
        v = value + slope * x
        if k in spikes:
            v = v + np.array([3e-3, 0.0, -2e-3])
        q.add(float(x), v)
    return q


def test_a_straight_seam_gives_its_value_and_slope():
    d = np.arange(0.0, 0.05, 5e-5)
    value, slope = np.array([1e-3, 0.0, -2e-4]), np.array([0.05, 0.0, -0.01])
    est = line_queue(d, value, slope).estimate(0.021)
    assert est.kind == FIT
    assert np.allclose(est.offset, value + slope * 0.021, atol=1e-12)
    assert np.allclose(est.slope, slope, atol=1e-9)


def test_the_median_rejects_spatter_a_plain_fit_would_follow():
    rng = np.random.default_rng(4)
    d = np.arange(0.0, 0.05, 5e-5)
    spikes = set(rng.choice(len(d), size=len(d) // 25, replace=False).tolist())      # 4 % spatter
    value = np.array([0.5e-3, 0.0, 0.2e-3])
    q = line_queue(d, value, np.zeros(3), spikes=spikes)
    at = 0.025
    est = q.estimate(at)
    assert np.allclose(est.offset, value, atol=1e-7)           # the spikes are gone
    # what a window mean without the median would give: spikes inside the window pull it by mm/100s
    w = np.abs(d - at) < q.options.window / 2
    hits = sum(1 for k in spikes if w[k])
    assert hits > 0
    mean = np.mean([value + (np.array([3e-3, 0, -2e-3]) if k in spikes else 0) for k in np.flatnonzero(w)], axis=0)
    assert abs(mean[0] - value[0]) > 20 * abs(est.offset[0] - value[0]) + 5e-5


def test_a_step_is_centred_on_itself():
    d = np.arange(0.0, 0.05, 5e-5)
    q = SeamQueue()
    for x in d:
        q.add(float(x), np.array([0.4e-3 if x >= 0.025 else 0.0, 0.0, 0.0]))
    half = q.options.window / 2
    mid = q.estimate(0.025 - 2.5e-5)                    # halfway between the last low and the first high
    assert mid.offset[0] == pytest.approx(0.2e-3, abs=1e-9)    # Δ/2: symmetric samples, symmetric kernel
    assert q.estimate(0.025 - half - 1e-4).offset[0] == pytest.approx(0.0, abs=1e-12)
    assert q.estimate(0.025 + half + 1e-4).offset[0] == pytest.approx(0.4e-3, abs=1e-12)
    e = [q.estimate(0.025 + x).offset[0] for x in np.linspace(-half, half, 41)]
    assert np.all(np.diff(e) >= -1e-12)                # a monotone ramp, about the window wide


def test_dropout_bridged_extrapolated_then_lost():
    o = QueueOptions()
    value, slope = np.array([1e-3, 0.0, 0.0]), np.array([0.02, 0.0, 0.0])
    d = np.concatenate([np.arange(0.0, 0.030, 5e-5), np.arange(0.038, 0.060, 5e-5)])   # 8 mm gap
    q = line_queue(d, value, slope)
    inside = q.estimate(0.034)
    assert inside.kind == BRIDGE
    assert np.allclose(inside.offset, value + slope * 0.034, atol=1e-9)     # a straight line across
    # data ends at 30 mm and nothing comes back
    q2 = line_queue(np.arange(0.0, 0.030, 5e-5), value, slope)
    held = q2.estimate(0.030 + o.bridge - 1e-4)
    assert held.kind == EXTRAPOLATE
    assert np.allclose(held.offset, value + slope * (0.030 + o.bridge - 1e-4), atol=1e-7)
    lost = q2.estimate(0.030 + o.bridge + 1e-3)
    assert lost.kind == LOST and lost.last == pytest.approx(0.030 - 5e-5, abs=1e-9)
    # a gap longer than the bridge is not bridged even though data comes back
    q3 = line_queue(np.concatenate([np.arange(0.0, 0.030, 5e-5), np.arange(0.045, 0.06, 5e-5)]), value, slope)
    assert q3.estimate(0.042).kind == LOST and q3.estimate(0.035).kind == EXTRAPOLATE


def test_lead_in_holds_the_first_offset_back():
    q = line_queue(np.arange(0.040, 0.08, 5e-5), np.array([0.3e-3, 0.0, 0.1e-3]), np.zeros(3))
    est = q.estimate(0.0)
    assert est.kind == LEAD_IN and np.allclose(est.offset, [0.3e-3, 0.0, 0.1e-3], atol=1e-12)
    assert np.allclose(est.slope, 0.0)
    assert q.estimate(0.040 - q.options.lead_in - 1e-3).kind == LOST


def test_prune_keeps_the_order_and_what_is_ahead():
    q = line_queue(np.arange(0.0, 0.02, 1e-4), np.zeros(3), np.array([0.1, 0, 0]))
    q.add(0.00505, np.array([0.1 * 0.00505, 0, 0]))          # one seen a little behind the last
    assert np.all(np.diff(q.d) >= 0)
    q.prune(0.01)
    assert q.d[0] >= 0.01 and len(q) == 100
    assert q.estimate(0.015).kind == FIT


# ---- the tracker --------------------------------------------------------------------------------------------

def straight_path(length=0.3, speed=0.01, arc=(0.05, 0.25)):
    """A straight nominal path along +y at z = 0.4, TCP turned like the demo's weld pose."""
    R = robots.Pose.from_xyz_rpy([0, 0, 0], np.radians([180, -25, 180])).R
    rows = []
    n = int(length / speed / 0.01) + 1
    for k in range(n):
        d = k * 0.01 * speed
        rows.append((k * 0.01, d, np.array([1.1, -0.15 + d, 0.4]), R, arc[0] < d <= arc[1], True))
    return NominalPath.from_samples(rows, robots.Pose.identity(), "straight")


class Feed:
    """Drives a tracker the way the rig does: one observe per cycle, frames from a seam function."""

    def __init__(self, tracker, seam, cycle=CYCLE, speed=0.01):
        self.tr, self.seam, self.cycle, self.speed = tracker, seam, cycle, speed
        self.t, self.d, self.c = 0.0, 0.0, np.zeros(3)
        self.seq = 0
        self.c_hist = []
        self.next_capture = cycle            # the first pose comes with the first cycle
        self.pending = []

    def tcp(self, d, c):
        p = self.tr.nominal.point(d) + c
        return robots.Pose._trusted(p, self.tr.nominal.rotation(d))

    def step(self, arc=True, quality=0.9, valid=True):
        out = self.tr.correction()
        if out is not None:
            self.c = out[0]
        self.t += self.cycle
        self.d += self.speed * self.cycle
        pose = self.tcp(self.d, self.c)
        cmd = SimpleNamespace(path_distance=self.d, correction=self.c, arc_on=arc, kind="MOVL", done=False, move=1,
                              pose=pose)
        self.tr.observe(self.t, pose, cmd)
        self.c_hist.append((self.t, self.c.copy()))
        lat = self.tr.sensor.latency
        while self.next_capture <= self.t:
            tc = self.next_capture
            d_c = tc * self.speed
            th = np.array([t for t, _ in self.c_hist[-4:]])
            ch = np.array([c for _, c in self.c_hist[-4:]])
            c_at = np.array([np.interp(tc, th, ch[:, i]) for i in range(3)])     # where the arm was then
            meas = self.tcp(d_c, c_at) * self.tr._tcp_to_meas
            # where the seam is, seen from the measuring frame (the seam's offset is along the frame's y, z)
            w = self.tr.nominal.point(d_c + self.tr.sensor.look_ahead) + self.seam(d_c + self.tr.sensor.look_ahead)
            local = meas.inverse().apply(w)
            ok = valid(d_c + self.tr.sensor.look_ahead) if callable(valid) else valid
            self.pending.append((tc + lat, SensorFrame(self.seq, tc, tc + lat, local[1] if ok else math.nan,
                                                       local[2] if ok else math.nan, quality, ok, True, False,
                                                       False, 1, 0.0)))
            self.seq += 1
            self.next_capture += 1.0 / self.tr.sensor.rate
        due = [f for t, f in self.pending if t <= self.t]
        self.pending = [(t, f) for t, f in self.pending if t > self.t]
        self.tr.add_frames(due)
        return out


@pytest.fixture()
def sensor():
    return SensorDescription.from_yaml(DEFAULT_SENSOR)


def lateral_seam(amplitude=2e-3):
    # a lateral offset in world x (the demo pose's lateral axis), as a function of path distance
    return lambda d: np.array([amplitude * math.sin(2 * math.pi * d / 0.2), 0.0, 0.0])


def test_the_tracker_puts_the_offset_at_the_torch(sensor):
    tr = SeamTracker(straight_path(), sensor, TrackerConfig(), cycle=CYCLE)
    seam = lateral_seam()
    feed = Feed(tr, seam)
    errors = []
    for _ in range(4000):                         # 160 mm of travel
        out = feed.step(arc=feed.d > 0.05)
        if out is not None and 0.1 < feed.d < 0.15:
            errors.append(out[0] - seam(feed.d))      # feed.d: where that command put the torch
    errors = np.array(errors)
    assert len(errors) > 1000
    # noiseless frames: what is left is the local line's bias on a curve, f''/2 × the kernel's second
    # moment (tricube: 0.1440 h² for half-width h), here 1.3 µm at the sine's crests
    h = tr.config.queue.window / 2
    bias = 0.5 * 2e-3 * (2 * math.pi / 0.2) ** 2 * (1 / 12) / (81 / 140) * h * h
    assert np.abs(errors).max() < bias + 1e-6
    assert tr.stats.no_pose == 0 and tr.stats.valid > 0 and tr.stop_reason is None


def test_naive_applies_the_offset_seen_ahead_at_once(sensor):
    tr = SeamTracker(straight_path(), sensor, TrackerConfig(mode="naive"), cycle=CYCLE)
    seam = lateral_seam()
    feed = Feed(tr, seam)
    for _ in range(3000):
        out = feed.step(arc=feed.d > 0.05)
    # the naive correction is the seam one look-ahead further on (less what changes over the latency)
    ahead = seam(feed.d + sensor.look_ahead - feed.speed * sensor.latency)
    assert out[0][0] == pytest.approx(ahead[0], abs=3e-5)
    assert abs(out[0][0] - seam(feed.d)[0]) > 0.5e-3          # and so not where the torch is


def test_off_gives_no_correction(sensor):
    tr = SeamTracker(straight_path(), sensor, TrackerConfig(mode="off"))
    feed = Feed(tr, lateral_seam())
    assert all(feed.step() is None for _ in range(50))


def test_the_quality_gate(sensor):
    tr = SeamTracker(straight_path(), sensor, TrackerConfig(quality_min=0.6), cycle=CYCLE)
    feed = Feed(tr, lateral_seam())
    for _ in range(125):
        feed.step(quality=0.55)
    assert tr.stats.valid == 0 and tr.stats.low_quality > 50 and len(tr.queue) == 0


def test_the_rate_bound_holds(sensor):
    cfg = TrackerConfig(max_rate=2e-3)
    tr = SeamTracker(straight_path(), sensor, cfg, cycle=CYCLE)
    jump = lambda d: np.array([3e-3 if d > 0.12 else 0.0, 0.0, 0.0])     # noqa: E731: a 3 mm jump
    feed = Feed(tr, jump)
    offsets, velocities = [], []
    for _ in range(3750):
        out = feed.step(arc=feed.d > 0.05)
        if out is not None:
            offsets.append(out[0])
            velocities.append(out[1])
    steps = np.linalg.norm(np.diff(np.array(offsets), axis=0), axis=1)
    assert steps.max() <= cfg.max_rate * CYCLE * (1 + 1e-9)
    assert np.linalg.norm(np.array(velocities), axis=1).max() <= cfg.max_rate * (1 + 1e-9)
    assert tr.stats.rate_limited > 0
    assert offsets[-1][0] == pytest.approx(3e-3, abs=1e-6)            # it gets there


def test_dropout_is_held_then_stops_with_the_reason(sensor):
    tr = SeamTracker(straight_path(), sensor, TrackerConfig(), cycle=CYCLE)
    gone = 0.12
    feed = Feed(tr, lateral_seam(), speed=0.01)
    kinds = []
    for _ in range(3000):                          # to 120 mm: the sensor stopped seeing at 120 mm ahead
        feed.step(arc=feed.d > 0.05, valid=lambda d: d < gone)
    assert tr.stop_reason is None
    while tr.stop_reason is None and feed.d < 0.2:
        feed.step(arc=True, valid=lambda d: d < gone)
        kinds.append(tr.last.kind)
    # fitted up to the data's end, extrapolated over the bridge, then the stop
    assert "extrapolate" in kinds and kinds[-1] == "lost"
    bridge = tr.config.queue.bridge
    assert feed.d == pytest.approx(gone + bridge, abs=1e-3)
    assert re.match(r"seam lost: no valid seam frame from 1(19\.9|20\.0) mm of the path on; the torch at 13\d\.\d mm "
                    r"is past the 10 mm the tracker bridges", tr.stop_reason), tr.stop_reason
    reason = tr.stop_reason
    feed.step(arc=True, valid=False)
    assert tr.stop_reason == reason                 # said once


def test_frames_outside_the_pose_history_are_counted_not_used(sensor):
    tr = SeamTracker(straight_path(), sensor, TrackerConfig(), cycle=CYCLE)
    feed = Feed(tr, lateral_seam())
    for _ in range(25):
        feed.step()
    tr.add_frame(SensorFrame(999, 1e6, 1e6, 1e-3, 0.0, 0.9, True, True, False, False, 1, 0.0))   # clock not synced
    assert tr.stats.no_pose == 1


def test_config_errors():
    with pytest.raises(TrackerError, match="tracking mode 'fast'"):
        TrackerConfig(mode="fast")
    with pytest.raises(TrackerError, match="max_rate"):
        TrackerConfig(max_rate=0.0)
    with pytest.raises(TrackerError, match="median_width 8 must be a positive odd number"):
        QueueOptions(median_width=8)
    with pytest.raises(TrackerError, match="bridge -0.01 m must be >= 0"):
        QueueOptions(bridge=-0.01)
    with pytest.raises(TrackerError, match="shorter than the sensor latency"):
        SeamTracker(straight_path(), SensorDescription.from_yaml(DEFAULT_SENSOR), TrackerConfig(history=0.005))
