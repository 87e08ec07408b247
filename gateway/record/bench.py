"""Benchmark of the recorder's per-cycle cost: 6 joints, every topic, 13 frames a cycle, a seam frame every 5.

    python -m gateway.record.bench [--cycles 20000] [--chunk 0.1] [--flush 0.01] [--compression zstd]

The samples and frames are made before timing (the rig makes them anyway), so the figures are what the
tap (can_frame) and cycle() cost, chunk writing and log flushing included, and what close() costs
(records finished, report and plots written).
"""
from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import can
import numpy as np

import robots

from .recorder import RunRecorder
from .sample import CycleSample, SeamSample


def run(cycles: int, chunk: float, flush: float, compression: str, report: bool) -> dict:
    robot = robots.load("weld6")
    kin = robot.kinematics()
    q0 = np.array(robot.q_home, float)
    rng = np.random.default_rng(1)
    samples = []
    for k in range(cycles):
        q = q0 + 0.05 * np.sin(1e-3 * k + np.arange(6))
        pose = kin.fk(q)
        samples.append(CycleSample(
            t=k * 1e-3, q_cmd=q, q_act=q - 1e-5, qd_act=np.full(6, 0.01), tau_act=rng.normal(0, 10, 6),
            statusword=[0x1237] * 6, mode=[8] * 6, following_error=np.full(6, 1e-5), tcp_cmd=pose, tcp_act=pose,
            correction=np.array([1e-4, 0.0, 0.0]), move=1, kind="MOVL", segment="line", path_distance=k * 1e-5,
            arc_on=True, late_frames=0, compute_time=2e-4, error_code=[0] * 6))
    frames = [can.Message(arbitration_id=0x80, is_extended_id=False, data=b"")]
    frames += [can.Message(arbitration_id=0x201 + j, is_extended_id=False, data=bytes(8)) for j in range(6)]
    frames += [can.Message(arbitration_id=0x181 + j, is_extended_id=False, data=bytes(8)) for j in range(6)]
    with tempfile.TemporaryDirectory() as tmp:
        rec = RunRecorder(Path(tmp) / "run", robot=robot, nodes=range(1, 7), bitrate=1_000_000,
                          chunk_seconds=chunk, flush_seconds=flush, compression=compression, report=report)
        t_tap = t_cycle = 0.0
        worst = 0.0
        for k, s in enumerate(samples):
            a = time.perf_counter()
            for i, m in enumerate(frames):
                m.timestamp = s.t
                rec.can_frame(m, i > 6)
            if k % 5 == 0:
                rec.seam_frame(s.t, SeamSample(s.t - 2e-3, k // 5, 1e-4, 0.0, 0.9, True, 1, 0.0))
            b = time.perf_counter()
            rec.cycle(s)
            c = time.perf_counter()
            t_tap += b - a
            t_cycle += c - b
            worst = max(worst, c - b)
        a = time.perf_counter()
        folder = rec.close({})
        t_close = time.perf_counter() - a
        size = (folder / "run.mcap").stat().st_size
        log = (folder / "can.log").stat().st_size
    return {"cycles": cycles, "tap_us": t_tap / cycles * 1e6, "cycle_us": t_cycle / cycles * 1e6,
            "total_us": (t_tap + t_cycle) / cycles * 1e6, "worst_cycle_ms": worst * 1e3, "close_s": t_close,
            "mcap_bytes_per_cycle": size / cycles, "log_bytes_per_cycle": log / cycles,
            "memory_bytes_per_cycle": rec._c.nbytes_per_row}


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cycles", type=int, default=20000)
    ap.add_argument("--chunk", type=float, default=0.1, help="MCAP chunk every this many seconds of run time")
    ap.add_argument("--flush", type=float, default=0.01, help="can.log flushed every this many seconds of run time")
    ap.add_argument("--compression", default="zstd", choices=("zstd", "lz4", ""))
    ap.add_argument("--no-report", action="store_true", help="time close() without the report and plots")
    a = ap.parse_args(argv)
    r = run(a.cycles, a.chunk, a.flush, a.compression, not a.no_report)
    print(f"{r['cycles']} cycles, 6 joints, all topics, 13 frames/cycle, seam frame every 5 cycles")
    print(f"  tap (13 × can_frame): {r['tap_us']:6.1f} µs/cycle")
    print(f"  cycle() incl. chunks: {r['cycle_us']:6.1f} µs/cycle   (slowest cycle {r['worst_cycle_ms']:.2f} ms: a chunk)")
    print(f"  together:             {r['total_us']:6.1f} µs/cycle")
    print(f"  close (records{'' if a.no_report else ', report, plots'}): {r['close_s']:.2f} s")
    print(f"  run.mcap {r['mcap_bytes_per_cycle']:.0f} B/cycle, can.log {r['log_bytes_per_cycle']:.0f} B/cycle, "
          f"memory {r['memory_bytes_per_cycle']:.0f} B/cycle")


if __name__ == "__main__":
    main()
