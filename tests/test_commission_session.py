"""``hil commission`` on the simulated drive: a whole session from the command line (identify, limits, step
tests, tuning, store), the plant restarted on its storage and the tuned gains read back by SDO; the refusals
(silent node, unreachable target, joint near its end, a fault during a test), each one line."""
from __future__ import annotations

import argparse
import csv
import json
import math
import uuid

import numpy as np
import pytest

import drives
import robots
from drives.od import OdModel
from drives.plant import Plant
from gateway import commission
from gateway.bus import open_bus
from gateway.commission.errors import DriveFault
from gateway.commission.session import CommissionOptions, Session
from gateway.dcf import read_dcf
from gateway.protocol import emcy
from gateway.protocol.cia402 import State
from gateway.sdo_client import BusFrameIO, SdoClient

CYCLE = 1e-3
WELD6 = robots.load("weld6")


def parse(*argv):
    p = argparse.ArgumentParser(prog="hil")
    commission.add_parser(p.add_subparsers(dest="command"))
    return p.parse_args(["commission", *argv])


def channel() -> str:
    return f"virtual:commission-{uuid.uuid4().hex[:10]}"


def read_back(spec: str, node: int, keys):
    bus = open_bus(spec)
    try:
        sdo = SdoClient(BusFrameIO(bus), node, 0.5, OdModel.from_eds(drives.SERVO_EDS))
        return {k: sdo.read(*k) for k in keys}
    finally:
        bus.shutdown()


def bandwidth_from_csv(path) -> float:
    """The -3 dB frequency of a velocity step record, recomputed here with an FFT from the CSV alone: every
    step between two non-zero levels, differenced, summed with its sign, zero-padded."""
    with open(path) as f:
        rows = list(csv.DictReader(f))
    u = np.array([float(r["command_rad_s"]) for r in rows])
    y = np.array([float(r["velocity_rad_s"]) for r in rows])
    changes = list(np.nonzero(np.diff(u))[0] + 1)
    starts = [k for k in changes if u[k - 1] != 0 and u[k] != 0]
    ends = [next(c for c in changes + [len(u)] if c > k) for k in starts]
    length = min(e - k for k, e in zip(starts, ends)) - 1
    n = 1 << 16
    num = den = 0
    for k in starts:
        sign = np.sign(u[k] - u[k - 1])
        num = num + np.fft.rfft(sign * np.diff(y[k:k + length + 1]), n)
        den = den + np.fft.rfft(sign * np.diff(u[k - 1:k + length]), n)
    h = np.abs(num / den)
    h /= h[0]
    f = np.fft.rfftfreq(n, CYCLE)
    i = int(np.argmax(h < 1 / math.sqrt(2)))
    return float(f[i - 1] + (f[i] - f[i - 1]) * (h[i - 1] - 1 / math.sqrt(2)) / (h[i - 1] - h[i]))


def motor_inertia_seen(plant, joint: int) -> float:
    d = plant.robot.drives[joint]
    return d.motor.rotor_inertia + plant.dyn.mass_matrix(plant.q)[joint, joint] / d.gear_ratio ** 2


GAINS = [(0x2000, 0), (0x2001, 0), (0x2002, 0), (0x2004, 0)]
LIMITS = [(0x607D, 1), (0x607D, 2), (0x607F, 0), (0x6072, 0), (0x6065, 0), (0x6066, 0)]


def test_a_session_from_the_command_line_tunes_stores_and_survives_a_restart(tmp_path, capsys):
    spec, store, folder, dcf = channel(), tmp_path / "nv", tmp_path / "report", tmp_path / "node2.dcf"
    target = 6.0
    with drives.serve(spec, nodes=[2], robot="weld6", storage=store) as plant:      # its own thread
        rc = commission.run(parse("--bus", spec, "2", "--target-bandwidth", str(target), "--store",
                                  "--report", str(folder), "--dcf", str(dcf)))
        out = capsys.readouterr()
        assert rc == 0, out.err
        assert out.err == ""
        j_true = motor_inertia_seen(plant, 1)
        p_end, state = plant.axis(2).dev.values[(0x6064, 0)], plant.axis(2).state
        plant.check()
    assert "met: " in out.out and 'Stored in the node: yes' in out.out
    rep = json.loads((folder / "commission.json").read_text())

    # identified as what it is, limits as the robot description gives them
    assert rep["identity"]["axis_name"] == "joint_2_l" and rep["identity"]["device_type"] == "0x00020192"
    # the drive's own velocity loop, measured from its TPDOs: the target met, and the figure agrees with an
    # FFT of the recorded trace
    after = rep["velocity_after"]
    assert abs(after["bandwidth_hz"] / target - 1) <= 0.10
    assert rep["tuning"]["met"] and rep["tuning"]["measured_hz"] == after["bandwidth_hz"]
    assert bandwidth_from_csv(folder / "velocity_after.csv") == pytest.approx(after["bandwidth_hz"], rel=0.03)
    before = rep["velocity_before"]
    assert bandwidth_from_csv(folder / "velocity_before.csv") == pytest.approx(before["bandwidth_hz"], rel=0.03)
    assert before["bandwidth_hz"] > after["bandwidth_hz"]           # 6 Hz is softer than the factory tuning
    # the inertia from torque / acceleration is the one the plant's dynamics give the motor
    for test in (before, after):
        assert test["inertia_kg_m2"] == pytest.approx(j_true, rel=0.05)
    # every figure is there, the position step settled close to its target
    for test in (rep["position_before"], rep["position_after"]):
        fig = test["figures"]
        assert fig["settled"] and 0.0 < fig["rise_time_s"] < fig["settling_time_s"] < 2.0
        assert abs(test["steady_state_error_increments"]) < 0.05 * test["plan"]["amplitude_increments"]
    # the axis was left where it was enabled, within the drive's position window 0x6067 (0.01° of the joint
    # from the factory), and disabled
    d = WELD6.drives[1]
    inc = d.gear_ratio * d.encoder_increments / (2 * math.pi)
    assert abs(p_end / inc - rep["start_position_rad"]) <= math.radians(0.01)
    assert state is State.READY_TO_SWITCH_ON
    for name in ("velocity_step.png", "position_step.png"):
        assert (folder / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    tuned = rep["settings_after"]
    values = read_dcf(dcf, OdModel.from_eds(drives.SERVO_EDS)).values_for(2)
    assert values[(0x2001, 0)] == pytest.approx(tuned["vel_kp"], rel=1e-6)

    # power cycle: a new plant on the same storage answers with the tuned gains and the limits set
    with drives.serve(spec, nodes=[2], robot="weld6", storage=store):
        got = read_back(spec, 2, GAINS + LIMITS)
    assert got[(0x2000, 0)] == pytest.approx(tuned["pos_kp"], rel=1e-6)
    assert got[(0x2001, 0)] == pytest.approx(tuned["vel_kp"], rel=1e-6)
    assert got[(0x2002, 0)] == pytest.approx(tuned["vel_ti"], rel=1e-6)
    assert got[(0x2001, 0)] != pytest.approx(rep["settings_before"]["vel_kp"], rel=1e-3)
    assert got[(0x2004, 0)] == rep["settings_before"]["vel_ff_gain"]       # put back after the position step
    assert got[(0x607D, 1)] == math.floor(WELD6.q_min[1] * inc)
    assert got[(0x607D, 2)] == math.ceil(WELD6.q_max[1] * inc)
    assert got[(0x607F, 0)] == round(WELD6.v_max[1] * inc)
    assert got[(0x6072, 0)] == round(min(WELD6.tau_max[1] / d.gear_ratio, d.motor.peak_torque)
                                     / d.motor.rated_torque * 1000)
    assert got[(0x6065, 0)] == round(math.radians(1.0) * inc) and got[(0x6066, 0)] == 10


def cooperative(nodes=(2,), **options):
    spec = channel()
    return spec, Plant(spec, nodes, "weld6", threaded=False, **options).start()


def one_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("hil commission: ")
    return lines[0]


def test_a_node_that_is_not_there_is_one_line(capsys):
    spec, plant = cooperative()
    try:
        rc = commission.run(parse("--bus", spec, "5", "--timeout", "0.2"), pump=plant.pump)
    finally:
        plant.close()
    line = one_line(capsys.readouterr().err)
    assert rc == 1
    assert "node 5" in line and "no SDO answer within 0.2 s" in line


def test_a_target_beyond_the_gear_is_refused_and_nothing_changes(capsys):
    spec, plant = cooperative()
    try:
        factory = {k: plant.axis(2).dev.values[k] for k in GAINS}
        rc = commission.run(parse("--bus", spec, "2", "--target-bandwidth", "20"), pump=plant.pump)
        after = {k: plant.axis(2).dev.values[k] for k in GAINS}
        state = plant.axis(2).state
        tpdo2 = plant.axis(2).dev.values[(0x1801, 1)]
    finally:
        plant.close()
    line = one_line(capsys.readouterr().err)
    assert rc == 1
    assert "20 Hz" in line and "anti-resonance" in line
    assert after == factory
    assert state is State.READY_TO_SWITCH_ON
    assert tpdo2 & 0x80000000                       # TPDO2 off again, as the master's boot left it


def test_a_joint_near_its_end_is_not_moved(capsys):
    q = np.array(WELD6.q_home, dtype=float)
    q[1] = WELD6.q_max[1] - math.radians(2.0)
    spec, plant = cooperative(q_start=q)
    try:
        rc = commission.run(parse("--bus", spec, "2"), pump=plant.pump)
        moved = abs(plant.q[1] - q[1])
        state = plant.axis(2).state
    finally:
        plant.close()
    line = one_line(capsys.readouterr().err)
    assert rc == 1
    assert "too near" in line and "155.0°" in line
    assert state is not State.OPERATION_ENABLED and moved < math.radians(0.01)


def test_a_fault_during_a_step_stops_the_session_with_its_emcy_code():
    spec, plant = cooperative()
    lines = []

    def log(text):
        lines.append(text)
        if "velocity step: steps of" in text:       # the test is about to start: the drive trips
            plant.axis(2).fault(emcy.CONTINUOUS_OVERCURRENT, "injected by the test")
    try:
        factory = {k: plant.axis(2).dev.values[k] for k in GAINS}
        with pytest.raises(DriveFault, match="EMCY 0x2310") as info:
            Session(spec, CommissionOptions(node=2, target_bandwidth=6.0), pump=plant.pump, log=log).run()
        after = {k: plant.axis(2).dev.values[k] for k in GAINS}
        state = plant.axis(2).state
    finally:
        plant.close()
    assert info.value.emcy_code == emcy.CONTINUOUS_OVERCURRENT
    assert "node 2" in str(info.value) and "\n" not in str(info.value)
    assert after == factory and state is State.FAULT


def test_simulate_serves_the_drive_in_the_same_process(capsys):
    rc = commission.run(parse("--bus", channel(), "1", "--simulate"))
    out = capsys.readouterr()
    assert rc == 0, out.err
    assert "Velocity step (CSV)" in out.out and "bandwidth -3 dB" in out.out
    assert "Stored in the node: no" in out.out and "Tuning for" not in out.out
