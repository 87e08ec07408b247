"""Per-cycle cost of MotionRunner.step() on a program, with the share spent in IK.

    python -m gateway.motion.bench [program.yaml] [--cycles N] [--sync path|phase]

Runs the program (default: the demo) offline at 1 ms for up to N cycles and prints the wall time per
step (mean, median, 99th percentile) over the Cartesian and the joint cycles, and how much of a
Cartesian cycle the robot's IK takes. A benchmark, not a test: figures depend on the machine.
"""
from __future__ import annotations

import argparse
import sys
import time

import numpy as np

import robots

from . import DEMO_PROGRAM, ProgramError, load_program
from .runner import MotionRunner, RunnerOptions


class _TimedKinematics:
    """Wraps a Kinematics to time its ik() calls; everything else passes through."""

    def __init__(self, kin):
        self._kin = kin
        self.ik_time = 0.0
        self.ik_calls = 0

    def ik(self, pose, q_near):
        t0 = time.perf_counter()
        try:
            return self._kin.ik(pose, q_near)
        finally:
            self.ik_time += time.perf_counter() - t0
            self.ik_calls += 1

    def __getattr__(self, name):
        return getattr(self._kin, name)


def measure(program, robot, cycles: int, options: RunnerOptions) -> dict:
    runner = MotionRunner(robot, program, 1e-3, options)
    runner.start(robot.q_home)
    timed = {k: _TimedKinematics(v) for k, v in runner._kins.items()}
    runner._kins = timed
    runner._kin = timed[runner._tool]
    cart, joint = [], []
    ik_in_cart = 0.0
    for _ in range(cycles):
        before = sum(t.ik_time for t in timed.values())
        t0 = time.perf_counter()
        cmd = runner.step()
        dt = time.perf_counter() - t0
        ik = sum(t.ik_time for t in timed.values()) - before
        if cmd.done:
            break
        if cmd.segment in ("line", "arc", "blend"):
            cart.append(dt)
            ik_in_cart += ik
        elif cmd.segment == "joint":
            joint.append(dt)

    def stats(xs):
        a = np.array(xs) * 1e6
        return {"cycles": len(a), "mean_us": float(a.mean()), "median_us": float(np.median(a)),
                "p99_us": float(np.percentile(a, 99)), "max_us": float(a.max())} if len(a) else {"cycles": 0}

    out = {"cartesian": stats(cart), "joint": stats(joint)}
    if cart:
        out["cartesian"]["ik_share"] = ik_in_cart / sum(cart)
        out["cartesian"]["ik_mean_us"] = ik_in_cart / len(cart) * 1e6
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("program", nargs="?", default=str(DEMO_PROGRAM))
    ap.add_argument("--cycles", type=int, default=20000)
    ap.add_argument("--sync", choices=("path", "phase"), default="path")
    args = ap.parse_args(argv)
    try:
        program = load_program(args.program)
        robot = robots.load(program.robot)
    except (ProgramError, robots.RobotError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    res = measure(program, robot, args.cycles, RunnerOptions(sync=args.sync))
    for kind, s in res.items():
        if not s.get("cycles"):
            continue
        line = (f"{kind:9s} {s['cycles']:6d} cycles: mean {s['mean_us']:.0f} µs, median {s['median_us']:.0f} µs, "
                f"p99 {s['p99_us']:.0f} µs, max {s['max_us']:.0f} µs")
        if "ik_share" in s:
            line += f"; IK {s['ik_mean_us']:.0f} µs per cycle ({100 * s['ik_share']:.0f} %)"
        print(line)
    return 0


if __name__ == "__main__":
    sys.exit(main())
