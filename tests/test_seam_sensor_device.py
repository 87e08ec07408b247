"""The seam sensor node on the bus: EDS, frame layout, rate, latency, valid/invalid frames, its clock,
the laser switch and the open-loop playback, seen from a master's side of a lockstep virtual bus."""
import logging
import struct
import uuid
import warnings

import canopen
import numpy as np
import pytest

import robots
from drives.od import OdModel
from drives.plant import Plant
from drives.seam_sensor import SEAM_SENSOR_EDS, Playback, SeamSensor, SeamSensorError
from drives.sensors import DEFAULT_SENSOR, SensorDescription, WorldSeam
from gateway.master import Master, MasterConfig
from gateway.tracking import SeamFrameDecoder, sync_sensor_clock

NODE = 0x20
TPDO1, TPDO2 = 0x180 + NODE, 0x280 + NODE


def test_eds_loads_in_canopen_without_a_warning(caplog):
    caplog.set_level(logging.DEBUG)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        od = canopen.import_od(str(SEAM_SENSOR_EDS), NODE)
    assert not [r for r in caplog.records if r.levelno >= logging.WARNING]
    assert od[0x1000].default == 0                      # no CiA device profile for seam sensors
    assert od[0x1800][1].default == 0x40000000 + TPDO1 and od[0x1801][1].default == 0x40000000 + TPDO2
    assert od[0x1802][1].default & 0x80000000 and od[0x1400][1].default & 0x80000000
    assert od[0x1800][2].default == 254 and od[0x1801][2].default == 254


def test_eds_maps_the_frame_as_documented():
    od = OdModel.from_eds(SEAM_SENSOR_EDS)
    tpdo1 = [od.entry(0x1A00, s).default for s in range(1, od.entry(0x1A00, 0).default + 1)]
    tpdo2 = [od.entry(0x1A01, s).default for s in range(1, od.entry(0x1A01, 0).default + 1)]
    # index << 16 | sub << 8 | bits, written out
    assert tpdo1 == [0x21000110, 0x21000210, 0x21000308, 0x21000408, 0x21000510]
    assert tpdo2 == [0x21000620, 0x21000510, 0x21000710]
    types = {s: od.entry(0x2100, s).type_name for s in range(1, 8)}
    assert types == {1: "INTEGER16", 2: "INTEGER16", 3: "UNSIGNED8", 4: "UNSIGNED8", 5: "UNSIGNED16",
                     6: "UNSIGNED32", 7: "UNSIGNED16"}
    assert all(od.entry(0x2100, s).pdo_mappable and od.entry(0x2100, s).access == "ro" for s in range(1, 8))
    assert od.entry(0x1013).pdo_mappable and od.entry(0x1013).writable
    assert od.entry(0x2001).writable and not od.entry(0x2002).writable


def description(**changes) -> SensorDescription:
    d = SensorDescription.from_yaml(DEFAULT_SENSOR)
    from dataclasses import replace
    return replace(d, **changes)


class Bench:
    """One drive and the sensor in a lockstep plant; a master on the other end of the bus."""

    def __init__(self, desc, source, *, robot=None):
        self.robot = robot or robots.load("weld6")
        spec = f"virtual:seam-{uuid.uuid4().hex[:10]}"
        self.plant = Plant(spec, [1], self.robot, threaded=False).start()
        self.sensor = SeamSensor(desc, source, self.robot).attach(self.plant)
        self.master = Master(spec, MasterConfig(nodes=(1,), peripherals=(desc.node_id,)), pump=self.plant.pump)
        self.frames = []
        for cob in (0x180 + desc.node_id, 0x280 + desc.node_id):
            self.master.listen(cob, lambda m: self.frames.append((m.timestamp, m.arbitration_id, bytes(m.data))))
        self.decoder = SeamFrameDecoder(desc.node_id)
        self.master.boot()
        self.master.start()

    def cycles(self, n):
        for _ in range(n):
            self.master.cycle(None)

    def decoded(self):
        out = []
        for t, cob, data in self.frames:
            f = self.decoder.feed(cob, data, t)
            if f is not None:
                out.append(f)
        self.frames = []
        return out

    def close(self):
        self.master.close()
        self.plant.close()


def measuring_frame(robot, desc):
    return robot.kinematics().fk(robot.q_home) * desc.tcp_to_measuring(robot.tool)


def straight_seam(frame, lateral, height, n=401, length=0.2, valid=None):
    """A straight seam along the measuring frame's x, offset by (lateral, height) in that frame."""
    x = np.linspace(-length / 2, length / 2, n)
    pts = frame.apply(np.column_stack([x, np.full(n, lateral), np.full(n, height)]))
    return WorldSeam(pts, np.ones(n, bool) if valid is None else valid, np.full(n, 0.8))


@pytest.fixture(scope="module")
def robot():
    return robots.load("weld6")


@pytest.fixture(scope="module")
def bench(robot):
    desc = description(noise_lateral=0.0, noise_height=0.0)
    b = Bench(desc, straight_seam(measuring_frame(robot, desc), 1.234e-3, -0.567e-3), robot=robot)
    sync_sensor_clock(b.master, NODE)
    b.t_sync = b.master.t
    b.cycles(100)
    yield b
    b.close()


def test_frames_carry_the_seam_in_the_measuring_frame(bench):
    frames = [(c, d) for _, c, d in bench.frames]
    assert {c for c, _ in frames} == {TPDO1, TPDO2} and all(len(d) == 8 for _, d in frames)
    t1 = [struct.unpack("<hhBBH", d) for c, d in frames if c == TPDO1]
    measuring = [f for f in t1 if f[3] & 0x02]
    assert measuring and all(f[:2] == (1234, -567) for f in measuring)       # µm
    assert all(f[2] == 80 for f in measuring)                                 # quality 0.8 -> 80 %
    assert all(f[3] == 0x03 for f in measuring)                               # valid | measuring, joint 0


def test_profile_rate_sequence_and_latency(bench):
    desc = bench.sensor.description
    frames = [f for f in bench.decoder.take() + bench.decoded() if f.measuring]
    t = np.array([f.t_capture for f in frames])
    assert len(frames) >= 15
    assert np.allclose(np.diff(t), 1.0 / desc.rate, atol=1e-9)                # every 5 ms of plant time
    assert np.all(np.diff([f.seq for f in frames]) == 1)
    # capture times are on the master's clock (0x1013 was set to it); the frame is on the bus latency
    # later, at the first plant step at or after that instant
    delay = np.array([f.rx_time for f in frames]) - t
    cycle = bench.master.config.cycle
    assert np.all(delay >= desc.latency - 1e-9) and np.all(delay < desc.latency + cycle + 1e-9)
    assert t[0] >= bench.t_sync


def test_the_clock_object_reads_the_capture_clock(bench):
    us = struct.unpack("<I", bench.master.sdo(NODE).upload(0x1013, 0))[0]
    assert us == pytest.approx(bench.master.t * 1e6, abs=1)


def test_laser_off_stops_the_frames_and_on_resumes_them(bench):
    sdo = bench.master.sdo(NODE)
    bench.cycles(20)
    bench.decoded()
    sdo.download(0x2004, 0, b"\x00")
    bench.cycles(5)                       # frames already captured may still come within the latency
    bench.decoded()
    bench.cycles(40)
    assert bench.decoded() == []
    sdo.download(0x2004, 0, b"\x01")
    bench.cycles(40)
    assert len([f for f in bench.decoded() if f.valid]) >= 5


def test_the_profile_period_can_be_changed(bench):
    bench.master.sdo(NODE).download(0x2001, 0, struct.pack("<I", 2000))     # 500 Hz
    bench.cycles(5)
    bench.decoded()
    bench.cycles(60)
    t = np.array([f.t_capture for f in bench.decoded()])
    bench.master.sdo(NODE).download(0x2001, 0, struct.pack("<I", 5000))
    assert len(t) >= 25 and np.allclose(np.diff(t), 2e-3, atol=1e-9)


def test_invalid_stretch_and_out_of_view_give_invalid_frames(robot):
    desc = description(noise_lateral=0.0, noise_height=0.0)
    frame = measuring_frame(robot, desc)
    valid = np.ones(401, bool)
    valid[190:211] = False                       # the recording saw no seam around x = 0
    b = Bench(desc, straight_seam(frame, 1e-3, 0.0, valid=valid), robot=robot)
    try:
        b.cycles(40)
        f = [x for x in b.decoded() if x.measuring]
        assert f and not any(x.valid for x in f) and not any(x.out_of_view for x in f)
        assert all(np.isnan(x.lateral) and x.quality == 0.0 for x in f)
        assert b.sensor.log[-1].reason == "dropout"
        assert b.sensor.dev.values[(0x2010, 4)] == 1 and b.sensor.dev.values[(0x2010, 3)] >= len(f)
    finally:
        b.close()
    wide = straight_seam(frame, 20e-3, 0.0)       # 20 mm to the side: the field of view ends at 15 mm
    b = Bench(desc, wide, robot=robot)
    try:
        b.cycles(40)
        f = [x for x in b.decoded() if x.measuring]
        assert f and all(x.out_of_view and not x.valid for x in f)
        assert all(np.isnan(x.lateral) for x in f)
    finally:
        b.close()


def test_open_loop_plays_the_frames_as_recorded(robot):
    desc = description()
    n = 12
    t = 100.0 + np.arange(n) * 0.004                       # a 250 Hz recording, on its own clock
    lat = np.linspace(-2e-3, 2e-3, n)
    hei = np.full(n, 0.5e-3)
    valid = np.ones(n, bool)
    valid[5] = False
    latency = np.full(n, 0.007)
    pb = Playback(t, latency, np.where(valid, lat, np.nan), np.where(valid, hei, np.nan), np.full(n, 0.9), valid,
                  np.full(n, 3), np.full(n, 1.2e-3), seq=np.arange(40, 40 + n))
    b = Bench(desc, pb, robot=robot)
    try:
        sync_sensor_clock(b.master, NODE)
        b.sensor.begin(at=b.plant.time + 0.010)             # the recording starts 10 ms from now
        t0 = b.master.t + 0.010
        b.cycles(100)
        f = [x for x in b.decoded() if x.measuring]
        assert [x.seq for x in f] == list(range(40, 40 + n))
        assert np.allclose([x.t_capture for x in f], t0 + (t - t[0]), atol=1e-6)
        assert all(x.playback and x.joint_type == 3 for x in f)
        assert [x.valid for x in f] == valid.tolist()
        got = np.array([x.lateral for x in f])
        assert np.allclose(got[valid], np.round(lat[valid] * 1e6) * 1e-6, atol=1e-12)
        assert np.allclose([x.gap for x in f if x.valid], 1.2e-3)
        delay = np.array([x.rx_time for x in f]) - np.array([x.t_capture for x in f])
        assert np.all(delay >= 0.007 - 1e-9) and np.all(delay < 0.007 + 1e-3 + 1e-9)
        assert b.sensor.dev.values[(0x2006, 0)] == 1           # operating mode: playback
    finally:
        b.close()


def test_a_second_node_with_the_same_id_is_refused(robot):
    desc = description()
    b = Bench(desc, straight_seam(measuring_frame(robot, desc), 0.0, 0.0), robot=robot)
    try:
        with pytest.raises(SeamSensorError, match="node 32 is already on the plant's bus"):
            SeamSensor(desc, straight_seam(measuring_frame(robot, desc), 0.0, 0.0), robot).attach(b.plant)
    finally:
        b.close()
