"""What one communication cycle of the servo FMU costs from Python (a measurement, not a test).

    python -m fmu.bench_step [--cycles 5000] [--h 1e-3]

Six axes in position mode follow a sine each cycle (so friction, gear and loops all work). Measured in one
run: ServoFmu.step(h); the same cycle through fmpy's plain FMU2Slave API (setReal/doStep/getReal with
Python lists); and the FMU's own C time per internal step (one doStep over a long interval), from which the
Python overhead per step() is the difference.
"""
from __future__ import annotations

import argparse
import math
import time

from fmpy import read_model_description
from fmpy.fmi2 import FMU2Slave

from . import ServoFmu, ServoParams, build
from .servo import _unit  # the unpacked copy ServoFmu uses
from .variables import (INPUT_NAMES, IN_BRAKE, IN_MODE, IN_TARGET_POSITION, IN_TARGET_VELOCITY, MODE_POSITION,
                        MODE_VELOCITY, OUTPUT_NAMES, OUT_POSITION_ACTUAL)


def _servo_cycles(axes: list[ServoFmu], cycles: int, h: float) -> float:
    starts = [ax.outputs[OUT_POSITION_ACTUAL] for ax in axes]
    for ax in axes:
        ax.inputs[IN_MODE] = MODE_POSITION
        ax.inputs[IN_BRAKE] = 0.0
    t0 = time.perf_counter()
    for k in range(cycles):
        s = math.sin(6.283185307179586 * 2.0 * k * h)
        for ax, start in zip(axes, starts):
            ax.inputs[IN_TARGET_POSITION] = start + s
            ax.step(h)
    return (time.perf_counter() - t0) / (cycles * len(axes))


def _plain_cycles(fmu_path, n_axes: int, cycles: int, h: float) -> float:
    md = read_model_description(str(fmu_path))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    unzip = _unit(fmu_path).unzip_dir
    slaves = []
    for i in range(n_axes):
        s = FMU2Slave(guid=md.guid, unzipDirectory=unzip, modelIdentifier="servo_drive", instanceName=f"plain{i}")
        s.instantiate()
        s.setupExperiment(startTime=0.0)
        s.enterInitializationMode()
        s.exitInitializationMode()
        slaves.append(s)
    vr_in = [vr[n] for n in INPUT_NAMES]
    vr_out = [vr[n] for n in OUTPUT_NAMES]
    start_values = {v.name: float(v.start) for v in md.modelVariables if v.causality == "input"}
    inputs = [[start_values[n] for n in INPUT_NAMES] for _ in slaves]
    for row in inputs:
        row[IN_MODE], row[IN_BRAKE] = MODE_POSITION, 0.0
    starts = [s.getReal([vr["position_actual"]])[0] for s in slaves]
    t = 0.0
    t0 = time.perf_counter()
    for k in range(cycles):
        sv = math.sin(6.283185307179586 * 2.0 * k * h)
        for s, row, start in zip(slaves, inputs, starts):
            row[IN_TARGET_POSITION] = start + sv
            s.setReal(vr_in, row)
            s.doStep(t, h)
            s.getReal(vr_out)
        t = (k + 1) * h
    cost = (time.perf_counter() - t0) / (cycles * len(slaves))
    for s in slaves:
        s.terminate()
        s.freeInstance()
    return cost


def _c_tick_cost(fmu_path, seconds: float = 0.5) -> float:
    with ServoFmu(ServoParams(), name="ticks", fmu_path=fmu_path) as ax:
        ax.inputs[IN_MODE] = MODE_VELOCITY
        ax.inputs[IN_BRAKE] = 0.0
        ax.inputs[IN_TARGET_VELOCITY] = 100.0  # moving: friction, encoder and index all at work
        ax.step(0.05)
        t0 = time.perf_counter()
        ax.step(seconds)
        return (time.perf_counter() - t0) / round(seconds / ax.params.dt)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cycles", type=int, default=5000)
    ap.add_argument("--h", type=float, default=1e-3)
    args = ap.parse_args(argv)
    path = build()
    axes = [ServoFmu(ServoParams(initial_link_position=0.1 * i), name=f"j{i + 1}", fmu_path=path) for i in range(6)]
    try:
        _servo_cycles(axes, 200, args.h)  # warm up
        servo = min(_servo_cycles(axes, args.cycles, args.h) for _ in range(3))
    finally:
        for ax in axes:
            ax.close()
    plain = min(_plain_cycles(path, 6, max(args.cycles // 5, 200), args.h) for _ in range(3))
    tick = min(_c_tick_cost(path) for _ in range(3))
    ticks = round(args.h / ServoParams().dt)
    print(f"servo FMU, 6 axes, h = {args.h * 1e3:g} ms ({ticks} internal steps of {ServoParams().dt * 1e6:g} us):")
    print(f"  ServoFmu.step()                     {servo * 1e6:7.2f} us per axis and cycle")
    print(f"  fmpy FMU2Slave setReal/doStep/getReal {plain * 1e6:7.2f} us per axis and cycle")
    print(f"  C model                             {tick * 1e9:7.1f} ns per internal step, "
          f"{tick * ticks * 1e6:.2f} us per cycle")
    print(f"  => Python overhead of step()        {(servo - tick * ticks) * 1e6:7.2f} us; "
          f"of the plain API {(plain - tick * ticks) * 1e6:.2f} us")
    print(f"  6 axes per cycle                    {servo * 6 * 1e6:7.1f} us")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
