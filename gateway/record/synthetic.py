"""A made-up but consistent run, for the recorder's and the report's tests (no plant, no master).

A MOVJ from home to the start of a weld, then a MOVL along the seam with the arc on. The true seam weaves
sideways (sine) and rises slowly; the correction follows it a few mm late (so the tracking error is known);
q_cmd is the IK of the corrected path, the drives follow with a first-order lag (following error =
q_cmd − q_act), the torques are the robot's gravity torques at q_act, TCPs are FK of the joint angles. The
bus carries per cycle a SYNC, one RPDO per drive (target position) and one TPDO per drive (statusword +
actual position, 0.2 ms later), a seam-sensor TPDO per frame, and heartbeats every 100 ms. Optionally
drive ``fault_node`` goes to fault (EMCY 0x8611) at ``fault_at`` s.

    spec = SyntheticSpec(cycles=3000)
    for kind, item in synthetic_stream(spec):   # ("frame", (msg, rx)), ("cycle", CycleSample), ...
        ...
    feed(recorder, synthetic_stream(spec))      # the same, straight into a RunRecorder
"""
from __future__ import annotations

import math
import struct
from dataclasses import dataclass

import can
import numpy as np

import robots

from .sample import CycleSample, SeamSample


@dataclass(frozen=True)
class SyntheticSpec:
    robot: str = "weld6"
    cycles: int = 3000
    cycle: float = 1e-3                 # s
    movj_time: float = 0.4              # s
    weld_length: float = 0.08           # m
    lateral_amplitude: float = 1.5e-3   # m, true seam's sideways weave
    lateral_wavelength: float = 0.04    # m
    rise: float = 0.01                  # m of height per m of travel
    correction_lag: float = 2e-3        # m the correction trails the truth
    lag_tau: float = 4e-3               # s, drives' first-order lag
    seam_period: int = 5                # cycles per seam frame
    sensor_latency: float = 2e-3        # s between capture and arrival
    fault_node: int | None = None       # 1-based position among the nodes
    fault_at: float = 2.0               # s
    seed: int = 7


class _Seam:
    """The true seam: a straight line from p0 along x_dir, offset by lateral(s)·y_dir + height(s)·z_dir."""

    def __init__(self, spec: SyntheticSpec, p0, x_dir, y_dir, z_dir):
        self.spec, self.p0, self.x, self.y, self.z = spec, p0, x_dir, y_dir, z_dir

    def lateral(self, s):
        sp = self.spec
        return sp.lateral_amplitude * np.sin(2 * np.pi * np.asarray(s) / sp.lateral_wavelength)

    def height(self, s):
        return self.spec.rise * np.asarray(s)

    def offset(self, s) -> np.ndarray:
        return np.outer(self.lateral(s), self.y) + np.outer(self.height(s), self.z) if np.ndim(s) else \
            self.lateral(s) * self.y + self.height(s) * self.z

    def points(self, s) -> np.ndarray:
        s = np.asarray(s, float)
        return self.p0 + np.outer(s, self.x) + self.offset(s)


def _smooth(u: float) -> float:
    """0 → 1 with zero slope at both ends."""
    u = min(max(u, 0.0), 1.0)
    return 0.5 - 0.5 * math.cos(math.pi * u)


def synthetic_stream(spec: SyntheticSpec = SyntheticSpec()):
    """Yield (kind, item) in the order a rig would call the recorder: frames, then the cycle sample."""
    robot = robots.load(spec.robot)
    kin, dyn = robot.kinematics(), robot.dynamics()
    rng = np.random.default_rng(spec.seed)
    n = robot.n
    nodes = list(range(1, n + 1))
    q_home = np.array(robot.q_home, float)
    start = kin.fk(q_home)
    # the weld: from a point 50 mm ahead of home along world y, the tool held as at home
    x_dir = np.array([0.0, 1.0, 0.0])
    z_dir = np.array([0.0, 0.0, 1.0])
    y_dir = np.cross(z_dir, x_dir)
    p0 = start.p + np.array([0.0, 0.05, -0.02])
    seam = _Seam(spec, p0, x_dir, y_dir, z_dir)
    R = np.array(start.R)
    q_start = kin.ik(robots.Pose(p0, R), q_near=q_home)
    weld_time = spec.cycles * spec.cycle - spec.movj_time
    speed = spec.weld_length / max(weld_time, 1e-9)
    # the true deviation each frame will see (the same schedule as below), for the sensor-error figures
    ks = np.array([k for k in range(spec.cycles) if k * spec.cycle >= spec.movj_time and k % spec.seam_period == 0])
    s_k = np.minimum(speed * (ks * spec.cycle - spec.movj_time), spec.weld_length) if len(ks) else np.zeros(0)
    c_k = seam.offset(np.maximum(s_k - spec.correction_lag, 0.0)).reshape(-1, 3)
    yield "truth", {"world": seam.points(np.linspace(0.0, spec.weld_length, 400)),
                    "t": ks * spec.cycle - spec.sensor_latency,
                    "lateral": seam.lateral(s_k) - c_k @ y_dir, "height": seam.height(s_k) - c_k @ z_dir}

    q_cmd = q_home.copy()
    q_act = q_home.copy()
    a = 1.0 - math.exp(-spec.cycle / spec.lag_tau)
    scale = 2**24 / (2 * math.pi)              # made-up encoder: increments per rad at the link
    frame_seq = 0
    move = 0
    fault = False
    s_weld = 0.0
    for k in range(spec.cycles):
        t = k * spec.cycle
        # --- command --------------------------------------------------------------------------------------
        if t < spec.movj_time:
            kind, seg, arc, idx = "MOVJ", "joint", False, 0
            q_cmd = q_home + _smooth(t / spec.movj_time) * (q_start - q_home)
            corr = np.zeros(3)
            s_path = 0.0
        else:
            if move == 0:
                yield "move", _MoveRec(0, "MOVJ", 3, 0.0, kin.fk(q_home), t, kin.fk(q_cmd), 0.0)
                move = 1
            kind, seg, arc, idx = "MOVL", "line", True, 1
            s_weld = min(speed * (t - spec.movj_time), spec.weld_length)
            s_path = s_weld
            corr = seam.offset(max(s_weld - spec.correction_lag, 0.0))
            q_cmd = kin.ik(robots.Pose(p0 + s_weld * x_dir + corr, R), q_near=q_cmd)
        qd_prev = q_act.copy()
        q_act = q_act + a * (q_cmd - q_act)
        qd_act = (q_act - qd_prev) / spec.cycle
        tau = dyn.gravity(q_act)
        sw = [0x1237] * n
        code = [0] * n
        if spec.fault_node is not None and t >= spec.fault_at:
            sw[spec.fault_node - 1] = 0x0218
            code[spec.fault_node - 1] = 0x8611
            if not fault:
                fault = True
                yield "event", (t, f"EMCY 0x8611 from node {nodes[spec.fault_node - 1]}: following error", "error")
        # --- bus ------------------------------------------------------------------------------------------
        yield "frame", (can.Message(timestamp=t, arbitration_id=0x080, is_extended_id=False, data=b""), False)
        for j in range(n):
            data = struct.pack("<iH", int(round(q_cmd[j] * scale)), 0x000F) + b"\x00\x00"
            yield "frame", (can.Message(timestamp=t, arbitration_id=0x200 + nodes[j], is_extended_id=False,
                                        data=data), False)
        for j in range(n):
            data = struct.pack("<Hi", sw[j], int(round(q_act[j] * scale))) + b"\x08\x00"
            yield "frame", (can.Message(timestamp=t + 2e-4, arbitration_id=0x180 + nodes[j], is_extended_id=False,
                                        data=data), True)
        if arc and k % spec.seam_period == 0:
            # the sensor looks at the seam where the torch is now (no look-ahead in this made-up rig)
            valid = bool(rng.random() > 0.05)
            lat = float(seam.lateral(s_weld) - corr @ y_dir + rng.normal(0, 5e-5)) if valid else math.nan
            hgt = float(seam.height(s_weld) - corr @ z_dir + rng.normal(0, 5e-5)) if valid else math.nan
            t_cap = t - spec.sensor_latency
            frame = SeamSample(t_capture=t_cap, seq=frame_seq, lateral=lat, height=hgt,
                               quality=0.9 if valid else 0.0, valid=valid, joint_type=1, gap=0.0)
            frame_seq += 1
            data = struct.pack("<hhBBH", int(0 if not valid else round(lat * 1e5)),
                               int(0 if not valid else round(hgt * 1e5)), 90 if valid else 0, frame.seq & 0xFF, 0)
            yield "frame", (can.Message(timestamp=t + 2.5e-4, arbitration_id=0x18A, is_extended_id=False,
                                        data=data), True)
            yield "seam", (t + 2.5e-4, frame)
        if k % 100 == 0:
            for j in range(n):
                yield "frame", (can.Message(timestamp=t + 3e-4, arbitration_id=0x700 + nodes[j],
                                            is_extended_id=False, data=b"\x05"), True)
        # --- the cycle ------------------------------------------------------------------------------------
        yield "cycle", CycleSample(
            t=t, q_cmd=q_cmd.copy(), q_act=q_act.copy(), qd_act=qd_act, tau_act=tau, statusword=sw,
            mode=[8] * n, following_error=q_cmd - q_act, tcp_cmd=kin.fk(q_cmd), tcp_act=kin.fk(q_act),
            correction=corr, move=idx, kind=kind, segment=seg, path_distance=s_path, arc_on=arc,
            late_frames=int(rng.random() < 0.002), compute_time=float(rng.uniform(1.5e-4, 3e-4)),
            qd_cmd=None, tau_cmd=None, error_code=code)
    t_end = (spec.cycles - 1) * spec.cycle
    if move == 1:
        yield "move", _MoveRec(1, "MOVL", 5, spec.movj_time, robots.Pose(p0, R), t_end, kin.fk(q_cmd),
                               s_weld)


@dataclass
class _MoveRec:
    """Shaped like gateway.motion's MoveRecord (the fields the recorder reads)."""
    index: int
    kind: str
    line: int
    t_start: float
    start: robots.Pose
    t_end: float
    end: robots.Pose
    length: float
    angle: float = 0.0
    binding: str = "path velocity"
    velocity: float = math.nan
    sync: str = "path"
    max_line_deviation: float = 0.0


def feed(recorder, stream, limit_cycles: int | None = None) -> int:
    """Hand a synthetic stream to a RunRecorder; returns the cycles fed (stops after limit_cycles)."""
    cycles = 0
    for kind, item in stream:
        if kind == "frame":
            recorder.can_frame(*item)
        elif kind == "cycle":
            recorder.cycle(item)
            cycles += 1
            if limit_cycles is not None and cycles >= limit_cycles:
                break
        elif kind == "seam":
            recorder.seam_frame(*item)
        elif kind == "move":
            recorder.move(item)
        elif kind == "event":
            recorder.event(*item)
        elif kind == "truth":
            recorder.seam_truth(item["world"], t=item["t"], lateral=item["lateral"], height=item["height"])
    return cycles


def record_synthetic(out_dir, spec: SyntheticSpec = SyntheticSpec(), summary: dict | None = None, **recorder_kwargs):
    """Record a synthetic run into out_dir; returns (folder, what was fed: dict of lists by kind)."""
    from .recorder import RunRecorder
    robot = robots.load(spec.robot)
    fed: dict[str, list] = {"frame": [], "cycle": [], "seam": [], "move": [], "event": [], "truth": []}
    rec = RunRecorder(out_dir, robot=robot, nodes=range(1, robot.n + 1), **recorder_kwargs)

    def tee():
        for kind, item in synthetic_stream(spec):
            fed[kind].append(item)
            yield kind, item
    feed(rec, tee())
    return rec.close(summary or {}), fed
