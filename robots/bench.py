"""Cost per call of the kinematics and dynamics used in the 1 ms cycle: python -m robots.bench [robot].

Each figure is the best of several rounds of this thread's CPU time (the machine is shared), over poses spread
through the workspace clear of singularities.
"""
from __future__ import annotations

import sys
import time

import numpy as np

import robots
from robots import opw


def _best_us(fn, items, rounds: int = 5, calls: int = 2000) -> float:
    n = len(items)
    best = float("inf")
    for _ in range(rounds):
        t0 = time.thread_time()   # CPU time of this thread: other processes on a shared machine do not count
        for i in range(calls):
            fn(items[i % n])
        best = min(best, (time.thread_time() - t0) / calls)
    return best * 1e6


def run(name: str = "weld6") -> dict[str, float]:
    robot = robots.load(name)
    kin, dyn = robot.kinematics(), robot.dynamics()
    rng = np.random.default_rng(0)
    span = robot.q_max - robot.q_min
    qs = [q for q in rng.uniform(robot.q_min + 0.1 * span, robot.q_max - 0.1 * span, size=(400, robot.n))
          if not kin.singularity(q).near()][:200]
    cases = [(q, kin.fk(q)) for q in qs]
    flange = [(q, p * robot.tool.inverse()) for q, p in cases]
    v, a = 0.3 * robot.v_max, 0.3 * robot.a_max
    out = {
        "fk (TCP pose)": _best_us(lambda c: kin.fk(c[0]), cases),
        "jacobian": _best_us(lambda c: kin.jacobian(c[0]), cases),
        "singularity": _best_us(lambda c: kin.singularity(c[0]), cases),
    }
    if robot.opw is not None:
        out["opw.inverse (8 branches, raw)"] = _best_us(lambda c: opw.inverse(robot.opw, c[1]), flange)
        out["ik analytic (branches, limits, nearest)"] = _best_us(lambda c: kin.ik(c[1], c[0], polish=False), cases)
        out["ik polish, residual already < 1e-10"] = _best_us(lambda c: kin.polish(c[1], c[0]), cases)
    out["ik polish, DLS from 1e-6 rad off"] = _best_us(lambda c: kin.polish(c[1], c[0] + 1e-6), cases, calls=500)
    out["ik (analytic + polish)"] = _best_us(lambda c: kin.ik(c[1], c[0]), cases)
    out["ik_dls from 0.05 rad off"] = _best_us(lambda c: kin.ik_dls(c[1], c[0] + 0.05), cases, calls=300)
    out["dynamics loads (rnea + crba)"] = _best_us(lambda c: dyn.loads(c[0], v, a), cases)
    out["dynamics gravity"] = _best_us(lambda c: dyn.gravity(c[0]), cases)
    return out


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    name = argv[0] if argv else "weld6"
    try:
        figures = run(name)
    except robots.RobotError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    width = max(len(k) for k in figures)
    print(f"{name}: µs per call (best of 5 rounds)")
    for k, us in figures.items():
        print(f"  {k:<{width}}  {us:8.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
