"""Per-cycle cost of MotionRunner.step() on a program, with the share spent in IK.

    python -m gateway.motion.bench [program.yaml] [--cycles N] [--sync path|phase] [--repeat K] [--correction MM]

Runs the program (default: the demo) offline at 1 ms for up to N cycles and prints the wall time per
step (mean, median, 99th percentile) over the Cartesian and the joint cycles, and how much of a
Cartesian cycle the robot's IK takes (the cycle's ik_jacobian: IK and the Jacobian at its answer). The
step times come from a run without the IK timer (it costs about a microsecond a call itself); the IK
figures from a second run with it. --repeat K prints K rounds: the machine is shared, so compare
medians over several. --correction MM feeds a seam-tracking correction every cycle with the arc on (a
0.5 Hz sine of MM millimetres, lateral and height, with its velocity), as a tracked weld does. A
benchmark, not a test: figures depend on the machine.
"""
from __future__ import annotations

import argparse
import math
import sys
import time

import numpy as np

import robots

from . import DEMO_PROGRAM, ProgramError, load_program
from .runner import MotionRunner, RunnerOptions

CARTESIAN_SEGMENTS = ("line", "arc", "blend")


class _TimedKinematics:
    """Wraps a Kinematics to time its ik() and ik_jacobian() calls (the cycle's IK, with the Jacobian at its
    answer); everything else passes through."""

    def __init__(self, kin):
        self._kin = kin
        self.ik_time = 0.0
        self.ik_calls = 0

    def _timed(self, fn, *args, **kwargs):
        t0 = time.perf_counter()
        try:
            return fn(*args, **kwargs)
        finally:
            self.ik_time += time.perf_counter() - t0
            self.ik_calls += 1

    def ik(self, pose, q_near, *args, **kwargs):
        return self._timed(self._kin.ik, pose, q_near, *args, **kwargs)

    def ik_jacobian(self, pose, q_near):
        return self._timed(self._kin.ik_jacobian, pose, q_near)

    def __getattr__(self, name):
        return getattr(self._kin, name)


def _stats(xs) -> dict:
    if not xs:
        return {"cycles": 0}
    a = np.array(xs) * 1e6
    return {"cycles": len(a), "mean_us": float(a.mean()), "median_us": float(np.median(a)),
            "p99_us": float(np.percentile(a, 99)), "max_us": float(a.max())}


def _sine_correction(amplitude: float, t: float):
    """Offset (m) and its velocity (m/s) of a 0.5 Hz sine along y and z in the world."""
    w = math.pi
    a, b = amplitude * math.sin(w * t), amplitude * w * math.cos(w * t)
    return np.array([0.0, a, 0.5 * a]), np.array([0.0, b, 0.5 * b])


def _run(program, robot, cycles: int, options: RunnerOptions, timed: bool, correction: float = 0.0):
    """Step times (s) of the Cartesian and the joint cycles, and the IK time spent in the Cartesian ones."""
    runner = MotionRunner(robot, program, 1e-3, options)
    runner.start(robot.q_home)
    kins = None
    if timed:
        kins = {k: _TimedKinematics(v) for k, v in runner._kins.items()}
        runner._kins = kins
        runner._kin = kins[runner._tool]
    cart, joint = [], []
    ik_in_cart = 0.0
    clock = time.perf_counter
    cmd = None
    for k in range(cycles):
        corr = _sine_correction(correction, k * runner.cycle) if correction and cmd is not None and cmd.arc_on \
            else None
        before = sum(t.ik_time for t in kins.values()) if timed else 0.0
        t0 = clock()
        cmd = runner.step(corr)
        dt = clock() - t0
        if cmd.done:
            break
        if cmd.segment in CARTESIAN_SEGMENTS:
            cart.append(dt)
            if timed:
                ik_in_cart += sum(t.ik_time for t in kins.values()) - before
        elif cmd.segment == "joint":
            joint.append(dt)
    return cart, joint, ik_in_cart


def measure(program, robot, cycles: int, options: RunnerOptions, correction: float = 0.0) -> dict:
    """{"cartesian": stats, "joint": stats}; stats: cycles, mean_us, median_us, p99_us, max_us (untimed run)
    and for the Cartesian cycles ik_mean_us, ik_share (timed run). correction: amplitude (m) of the sine
    correction fed with the arc on, 0 for none."""
    cart, joint, _ = _run(program, robot, cycles, options, timed=False, correction=correction)
    out = {"cartesian": _stats(cart), "joint": _stats(joint)}
    if cart:
        cart_t, _, ik = _run(program, robot, cycles, options, timed=True, correction=correction)
        out["cartesian"]["ik_share"] = ik / sum(cart_t)
        out["cartesian"]["ik_mean_us"] = ik / len(cart_t) * 1e6
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("program", nargs="?", default=str(DEMO_PROGRAM))
    ap.add_argument("--cycles", type=int, default=20000)
    ap.add_argument("--sync", choices=("path", "phase"), default="path")
    ap.add_argument("--repeat", type=int, default=1, help="rounds to run and print (default 1)")
    ap.add_argument("--correction", type=float, default=0.0, metavar="MM",
                    help="amplitude (mm) of a sine tracking correction fed with the arc on (default 0: none)")
    args = ap.parse_args(argv)
    if args.cycles < 1 or args.repeat < 1:
        print("error: --cycles and --repeat must be at least 1", file=sys.stderr)
        return 2
    if not (math.isfinite(args.correction) and 0.0 <= args.correction <= 10.0):
        print(f"error: --correction {args.correction:g} mm: expected 0 to 10 mm", file=sys.stderr)
        return 2
    try:
        program = load_program(args.program)
        robot = robots.load(program.robot)
    except (ProgramError, robots.RobotError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    for _ in range(args.repeat):
        res = measure(program, robot, args.cycles, RunnerOptions(sync=args.sync), args.correction * 1e-3)
        for kind, s in res.items():
            if not s.get("cycles"):
                continue
            line = (f"{kind:9s} {s['cycles']:6d} cycles: mean {s['mean_us']:.0f} µs, median {s['median_us']:.1f} µs, "
                    f"p99 {s['p99_us']:.0f} µs, max {s['max_us']:.0f} µs")
            if "ik_share" in s:
                line += f"; IK {s['ik_mean_us']:.1f} µs per cycle ({100 * s['ik_share']:.0f} %)"
            print(line)
    return 0


if __name__ == "__main__":
    sys.exit(main())
