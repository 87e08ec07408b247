"""The nominal path from a dry run of a program, recordings made along it, and a recording placed in the
world from recorded or nominal sensor poses."""
import dataclasses
import math

import numpy as np
import pytest

import robots
from drives.sensors import DEFAULT_SENSOR, SensorDescription
from gateway.motion import parse_program
from gateway.recordings import SeamDescription, SeamRecordingError, make_recording, read_seam
from gateway.tracking import NominalPath, NominalPathError, SeamSetup, WorldSeamSourceError, world_seam_from_track
from shared_recordings import SHARED


PROGRAM = """
program: nominal_test
robot: weld6
defaults:
  linear:  {velocity: 250, acceleration: 2000, jerk: 20000}
  angular: {velocity: 90, acceleration: 360, jerk: 3600}
tools:
  torch22: {xyz: [56.2, 0, 389.0], rpy: [0, 22, 0]}
tool: torch22
instructions:
  - MOVJ: {pose: {xyz: [1100, -180, 405], rpy: [180, -25, 180]}}
  - MOVL: {pose: {xyz: [1100, -150, 405], rpy: [180, -25, 180]}, speed: 50}
  - ARC_ON: {current: 180, voltage: 22.5, wire_feed: 8.0}
  - MOVL: {pose: {xyz: [1100, -90, 405], rpy: [180, -25, 180]}, speed: 10}
  - MOVC: {via: [1105.858, -75.858, 405], pose: {xyz: [1120, -70, 405], rpy: [180, -25, 180]}, speed: 10}
  - ARC_OFF
  - MOVL: {pose: {xyz: [1120, -70, 450], rpy: [180, -25, 180]}, speed: 50}
"""
ARC_LENGTH = math.pi / 2 * 0.020            # the quarter circle of radius 20 mm about (1120, -90)


@pytest.fixture(scope="module")
def nominal():
    return NominalPath.from_program(parse_program(PROGRAM, "nominal_test.yaml"), robots.load("weld6"))


def test_arc_on_stretch_and_points_along_it(nominal):
    (arc,) = nominal.arc_on()
    assert arc.d0 == pytest.approx(0.030, abs=1e-9)                 # after the 30 mm approach
    assert arc.length == pytest.approx(0.060 + ARC_LENGTH, abs=2e-6)
    assert np.allclose(nominal.point(arc.d0 + 0.025), [1.1, -0.125, 0.405], atol=1e-9)
    mid = nominal.point(arc.d0 + 0.060 + ARC_LENGTH / 2)
    assert np.linalg.norm(mid - [1.12, -0.09, 0.405]) == pytest.approx(0.020, abs=1e-6)
    assert np.allclose(nominal.tangent(arc.d0 + 0.03), [0, 1, 0], atol=1e-9)
    assert np.allclose(nominal.rotation(arc.d0 + 0.03),
                       robots.Pose.from_xyz_rpy([0, 0, 0], np.radians([180, -25, 180])).R, atol=1e-9)
    assert np.allclose(nominal.tool.p, [0.0562, 0.0, 0.389])


def test_nominal_timing_follows_the_travel_speed(nominal):
    (arc,) = nominal.arc_on()
    a, b = arc.d0 + 0.015, arc.d0 + 0.045                           # the constant-speed part of the line
    assert nominal.time(b) - nominal.time(a) == pytest.approx(0.030 / 0.010, abs=0.011)
    t = nominal.time(arc.d0 + 0.02)
    assert nominal.distance_at(t) == pytest.approx(arc.d0 + 0.02, abs=1e-9)
    assert arc.t0 < nominal.time(arc.d0 + 1e-4) and arc.t1 > arc.t0 + 6.0


def test_project_back_onto_the_path(nominal):
    (arc,) = nominal.arc_on()
    d = arc.d0 + 0.031
    p = nominal.point(d) + np.array([0.003, 0.0, -0.001])           # 3 mm to the side, 1 mm down
    assert nominal.project(p, near=d + 0.01) == pytest.approx(d, abs=1e-9)
    assert nominal.project(p) == pytest.approx(d, abs=1e-9)
    # past the end of the seam: on its tangent's extension, not on the retract that follows
    end = nominal.point(arc.d1)
    out = end + 0.010 * nominal.tangent(arc.d1 - 1e-4)
    assert nominal.project(out, near=arc.d1, span=(arc.d0, arc.d1)) == pytest.approx(arc.d1 + 0.010, abs=1e-5)


def test_sensor_path_measures_a_look_ahead_in_front_of_the_torch(nominal):
    sensor = SensorDescription.from_yaml(DEFAULT_SENSOR)
    m = sensor.tcp_to_measuring(nominal.tool)
    (arc,) = nominal.arc_on()
    # the measured point stays on the straight line (60 mm): s is then the torch's d plus the look-ahead
    path = nominal.sensor_path(m, sensor.rate, torch=(arc.d0, arc.d0 + 0.015))
    assert np.allclose(np.diff(path.t), 1 / sensor.rate)
    assert path.s[0] == pytest.approx(sensor.look_ahead, abs=1e-6)   # the torch at the start sees 40 mm ahead
    k = len(path) // 2
    d = nominal.distance_at(path.t[k])
    assert np.allclose(path.position[k], (nominal.pose(d) * m).p, atol=1e-12)
    assert path.s[k] == pytest.approx(d - arc.d0 + sensor.look_ahead, abs=1e-6)


def test_a_program_that_does_not_run_dry_says_why():
    bad = PROGRAM.replace("[1120, -70, 450]", "[3120, -70, 450]")
    with pytest.raises(NominalPathError, match="nominal_test.yaml: the dry run stopped at .*unreachable"):
        NominalPath.from_program(parse_program(bad, "nominal_test.yaml"), robots.load("weld6"))


@pytest.fixture(scope="module")
def made(nominal, tmp_path_factory):
    sensor = SensorDescription.from_yaml(DEFAULT_SENSOR)
    m = sensor.tcp_to_measuring(nominal.tool)
    (arc,) = nominal.arc_on()
    path = nominal.sensor_path(m, sensor.rate, torch=(arc.d0, arc.d0 + 0.04))
    desc = SeamDescription.from_text("seed: 1\nlateral: [{kind: sine, amplitude: 0.002, wavelength: 0.1}]\n"
                                     "sensor: {noise: {lateral: 2.0e-5, height: 2.0e-5}}\n")
    track = read_seam(make_recording(tmp_path_factory.mktemp("nominal") / "bag", desc, path))
    return track, path, m


def test_a_recording_with_sensor_poses_lands_on_its_truth(made):
    track, _, _ = made
    ws = world_seam_from_track(track)
    assert len(ws) == len(track) and ws.valid.all()
    err = np.linalg.norm(ws.points - track.truth.world, axis=1)
    assert err.max() < 1e-4 and err.mean() == pytest.approx(2e-5 * math.sqrt(math.pi / 2), rel=0.2)   # noise only


def test_a_recording_without_poses_is_put_on_the_nominal_path(made, nominal):
    track, path, m = made
    bare = dataclasses.replace(track, pose=None)
    ws = world_seam_from_track(bare, nominal, m, start=path.t[0])
    assert np.allclose(ws.points, world_seam_from_track(track).points, atol=1e-9)
    with pytest.raises(WorldSeamSourceError, match="no sensor poses; give the nominal path"):
        world_seam_from_track(bare)


def test_seam_setup_from_program_and_recording(made, nominal):
    track, path, _ = made
    setup = SeamSetup.prepare(None, None, track.path, nominal=nominal)
    assert setup.sensor.node_id == 0x20 and setup.truth is not None
    assert np.allclose(setup.world.points, world_seam_from_track(track).points)
    tracker = setup.tracker(cycle=2e-3)
    assert tracker.cycle == 2e-3 and tracker.nominal is nominal
    t = np.arange(3.0)
    f = setup.figures(t, track.truth.world[[10, 20, 30]] + [0.0, 0.0, 1e-4], np.ones(3, bool))
    assert f["height"]["max"] == pytest.approx(0.1) and f["lateral"]["max"] == pytest.approx(0.0, abs=1e-9)


def test_seam_setup_refuses_a_bag_that_is_not_a_seam_recording(nominal):
    with pytest.raises(SeamRecordingError, match="robot_localization__test1.bag: not a seam recording"):
        SeamSetup.prepare(None, None, SHARED / "ros1" / "robot_localization__test1.bag", nominal=nominal)
