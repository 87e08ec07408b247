"""The loop closed without the rig: six simulated drives + the CANopen master in lockstep + the motion runner
on a straight weld + the seam sensor on the bus + the tracker, on a recording made along the program.

The seam (the issue's acceptance case, on a 100 mm weld): ±5 mm lateral and ±2 mm height sines plus a
0.3 mm lateral and a 0.2 mm height step; 0.05 mm sensor noise, 2 % spatter of 1.5..3 mm, 40 mm look-ahead,
10 mm/s travel, 10 ms latency. The torch-to-seam error is measured from the drives' TRUE link angles through
FK against the recording's ground truth. A step of Δ cannot be followed better than Δ/2 by a continuous
torch path; the steps here (0.3 and 0.2 mm) leave that inside the 0.3 mm bound.

The test's controller does what a real one does with the robot model (as the rig's feed-forward does):
rigid-body torque feed-forward, gear-deflection compensation, and (here in addition) Coulomb + viscous
friction feed-forward; without the last the drives' stick-slip at the big joints' velocity reversals
adds up to ~0.35 mm on its own (plant physics, not tracking). Its pose estimate for the tracker is FK of
the encoder angles less the model torque's gear wind-up.
"""
import math
import uuid

import numpy as np
import pytest

import robots
from drives.plant import Plant
from drives.seam_sensor import SeamSensor
from drives.sensors import DEFAULT_SENSOR, SensorDescription
from gateway.master import Master, MasterConfig
from gateway.motion import MotionRunner, parse_program
from gateway.recordings import SeamDescription, make_recording, read_seam
from gateway.tracking import (NominalPath, SeamFrameDecoder, SeamTracker, TrackerConfig, TrueSeam,
                              sync_sensor_clock, tcp_from_encoders, world_seam_from_track)

START, SEAM_START, SEAM_END = -200.0, -150.0, -50.0      # mm of y, at x = 1100, z = 405
PROGRAM = f"""
program: straight_weld
robot: weld6
defaults:
  linear:  {{velocity: 250, acceleration: 2000, jerk: 20000}}
  angular: {{velocity: 90, acceleration: 360, jerk: 3600}}
tools:
  torch22: {{xyz: [56.2, 0, 389.0], rpy: [0, 22, 0]}}
tool: torch22
instructions:
  - MOVL: {{pose: {{xyz: [1100, {SEAM_START}, 405], rpy: [180, -25, 180]}}, speed: 25}}   # approach along the seam
  - ARC_ON: {{current: 180, voltage: 22.5, wire_feed: 8.0}}
  - MOVL: {{pose: {{xyz: [1100, {SEAM_END}, 405], rpy: [180, -25, 180]}}, speed: 10}}
  - ARC_OFF
"""
SEAM = """
seed: 11
joint: fillet
lateral:
  - {kind: sine, amplitude: 0.005, wavelength: 0.1}
  - {kind: step, at: 0.06, delta: 0.0003}
height:
  - {kind: sine, amplitude: 0.002, wavelength: 0.08}
  - {kind: step, at: 0.085, delta: -0.0002}
sensor:
  noise: {lateral: 5.0e-5, height: 5.0e-5}
  outliers: {rate: 0.02, amplitude: 0.003}
  latency: 0.01
  quality: {mean: 0.9, spread: 0.03}
"""
EPS_FRICTION = 0.01       # rad/s, motor side: the width of the Coulomb feed-forward's sign change


class Controller:
    """Feed-forward and pose estimate from the robot model (what the test's controller knows)."""

    def __init__(self, robot, kin):
        self.dyn = robot.dynamics()
        self.kin = kin
        self.k = np.array([d.gear_stiffness for d in robot.drives])
        self.gear = np.array([d.gear_ratio for d in robot.drives])
        self.coulomb = np.array([d.friction.coulomb for d in robot.drives])
        self.viscous = np.array([d.friction.viscous for d in robot.drives])
        self.tau = np.zeros(robot.n)

    def setpoints(self, cmd):
        self.tau = self.dyn.rnea(cmd.q, cmd.qd, cmd.qdd)
        vm = cmd.qd * self.gear
        friction = self.gear * (self.coulomb * np.tanh(vm / EPS_FRICTION) + self.viscous * vm)
        return cmd.q + self.tau / self.k, self.tau + friction

    def tcp_estimate(self, fb):
        return tcp_from_encoders(self.kin, fb.position, self.tau, self.k)


@pytest.fixture(scope="module")
def scenario(tmp_path_factory):
    robot = robots.load("weld6")
    program = parse_program(PROGRAM, "straight_weld.yaml")
    tool = robots.Pose(program.tool.frame.p, program.tool.frame.R)
    kin = robot.with_tool(tool).kinematics()
    start = robots.Pose.from_xyz_rpy([1.1, START * 1e-3, 0.405], np.radians([180, -25, 180]))
    q0 = kin.ik(start, robot.q_home)
    nominal = NominalPath.from_program(program, robot, q_start=q0)
    sensor = SensorDescription.from_yaml(DEFAULT_SENSOR)
    seam = SeamDescription.from_text(SEAM, "seam.yaml")
    arc = nominal.arc_on()[0]
    # captures from the approach on, so the sensor has seen the seam's start before the arc goes on
    path = nominal.sensor_path(sensor.tcp_to_measuring(tool), sensor.rate, torch=(nominal.d_range[0], arc.d1))
    track = read_seam(make_recording(tmp_path_factory.mktemp("seam") / "bag", seam, path))
    return dict(robot=robot, program=program, tool=tool, kin=kin, q0=q0, nominal=nominal, sensor=sensor,
                seam=seam, arc=arc, track=track, world=world_seam_from_track(track), truth=TrueSeam.from_track(track))


def run(sc, mode):
    robot, kin, sensor_desc = sc["robot"], sc["kin"], sc["sensor"]
    spec = f"virtual:tracking-{uuid.uuid4().hex[:10]}"
    plant = Plant(spec, range(1, 7), robot, threaded=False, q_start=sc["q0"]).start()
    master = None
    try:
        sensor = SeamSensor(sensor_desc, sc["world"], robot, tool=sc["tool"]).attach(plant)
        master = Master(spec, MasterConfig(peripherals=(sensor_desc.node_id,)), pump=plant.pump)
        decoder = SeamFrameDecoder(sensor_desc.node_id).listen(master)
        master.boot()
        master.start()
        sync_sensor_clock(master, sensor_desc.node_id)
        master.enable()
        ctl = Controller(robot, kin)
        runner = MotionRunner(robot, sc["program"], 1e-3)
        q_enc = master.feedback_positions
        runner.start(q_enc - ctl.dyn.gravity(q_enc) / ctl.k)
        tracker = SeamTracker(sc["nominal"], sensor_desc, TrackerConfig(mode=mode), cycle=1e-3, tool=sc["tool"])
        t, d, actual, commanded, welding = [], [], [], [], []
        while True:
            cmd = runner.step(tracker.correction())
            fb = master.cycle(*ctl.setpoints(cmd))
            tracker.observe(fb.t, ctl.tcp_estimate(fb), cmd)
            tracker.add_frames(decoder.take())
            if tracker.stop_reason:
                runner.stop(tracker.stop_reason)
            t.append(fb.t)
            d.append(cmd.path_distance)
            actual.append(kin.fk(plant.q).p)           # the truth: the drives' link angles
            commanded.append(cmd.pose.p)
            welding.append(cmd.arc_on and cmd.kind == "MOVL")
            if cmd.done or master.stopping:
                break
        t, welding = np.array(t), np.array(welding)
        return dict(errors=sc["truth"].errors(t, np.array(actual), welding),
                    commanded=sc["truth"].errors(t, np.array(commanded), welding),
                    d=np.array(d), stop=cmd.stop_reason or master.stop_reason, tracker=tracker, sensor=sensor,
                    decoder=decoder)
    finally:
        if master is not None:
            master.close()
        plant.close()


@pytest.fixture(scope="module")
def queue(scenario):
    return run(scenario, "queue")


@pytest.fixture(scope="module")
def naive(scenario):
    return run(scenario, "naive")


@pytest.fixture(scope="module")
def off(scenario):
    return run(scenario, "off")


def test_queue_tracking_meets_the_acceptance(queue):
    assert queue["stop"] is None
    f = queue["errors"].figures()
    assert queue["errors"].coverage > 0.99
    for axis in ("lateral", "height"):
        assert f[axis].rms <= 0.1e-3, (axis, f[axis])
        assert f[axis].max <= 0.3e-3, (axis, f[axis])
    # what the tracker commanded is closer still: the rest is the drives following it
    c = queue["commanded"].figures()
    assert c["lateral"].rms <= 0.05e-3 and c["height"].rms <= 0.05e-3


def test_steps_are_centred_not_followed_late(scenario, queue):
    """At a step of Δ no continuous torch path does better than Δ/2: the tracker's command passes the
    step's middle at the step (it saw it ahead), rather than jumping after it."""
    e = queue["commanded"]
    d = queue["d"][e.index] - scenario["arc"].d0            # torch position along the weld, m
    step = 0.06
    near = np.abs(d - step) < 1e-3
    assert near.any()
    assert 0.1e-3 <= np.abs(e.lateral[near]).max() <= 0.2e-3          # about Δ/2 = 0.15 mm, not Δ
    before = e.lateral[(d > step - 2e-3) & (d < step - 0.3e-3)]
    after = e.lateral[(d > step + 0.3e-3) & (d < step + 2e-3)]
    assert np.mean(before) > 0.03e-3 and np.mean(after) < -0.03e-3     # ramping across it, centred


def test_without_tracking_the_weld_is_off_by_the_full_deviation(scenario, off):
    f = off["errors"].figures()
    s = np.linspace(0.0, 0.1, 2001)
    seam = scenario["seam"]
    assert f["lateral"].max == pytest.approx(np.abs(seam.lateral_at(s)).max(), rel=0.05)
    assert f["height"].max == pytest.approx(np.abs(seam.height_at(s)).max(), rel=0.05)


def test_naive_tracking_is_off_by_what_the_seam_does_over_the_look_ahead(scenario, naive, queue):
    look = scenario["sensor"].look_ahead
    s = np.linspace(0.0, 0.1 - look, 2001)
    seam = scenario["seam"]
    expected = np.abs(seam.lateral_at(s + look) - seam.lateral_at(s)).max()
    f, q = naive["errors"].figures(), queue["errors"].figures()
    assert f["lateral"].max == pytest.approx(expected, rel=0.15)
    assert f["lateral"].rms > 10 * q["lateral"].rms
    assert f["height"].rms > 10 * q["height"].rms


def test_every_frame_was_placed_at_its_capture_pose(queue):
    st = queue["tracker"].stats
    assert st.no_pose == 0 and st.frames == queue["decoder"].count and not queue["decoder"].errors
    assert st.valid > 0.9 * st.measuring - st.invalid
    assert queue["tracker"].stats.kinds.get("lost", 0) == 0
