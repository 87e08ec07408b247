"""`hil bench`: speed and memory figures, each measured beside a baseline in the same run.

Sections (all by default; `--only a,b`):
  fmu     one servo FMU cycle (set, doStep, get) through ServoFmu vs fmpy's plain FMU2Slave calls
  plant   a 1 ms plant cycle (SYNC in, six TPDOs out) under a bare lockstep master, vs the same protocol
          work without physics (six bare CiA 301 devices answering SYNC)
  sdo     expedited SDO upload round trip: our drive vs canopen's LocalNode serving the same object
  ik      the controller's per-cycle IK (analytic OPW, seeded) vs a damped least-squares IK on pinocchio
  stack   the shipped weld program, 6 axes at 1 ms lockstep, plant + master + motion + recording, as `hil run`
          places them (the plant forked onto the second core, writing the record in its waits) vs the plant in
          the run's process; each without recording; the shipped run with tracking; peak memory
  jitter  real-time SYNC pacing: our master's SYNC vs canopen's SYNC producer, 1 ms, same duration
  sync    path deviation of the 6-DoF phase-synchronised MOVL vs the 1-DoF path mode on the same random moves
The machine is shared by whatever else runs: run it on a quiet machine and read the figures side by side.
"""
from __future__ import annotations

import argparse
import json
import resource
import statistics
import sys
import threading
import time
from pathlib import Path

import numpy as np

SECTIONS = ("fmu", "plant", "sdo", "ik", "stack", "jitter", "sync")


def _row(rows, section, what, value, unit, baseline=None, baseline_what=""):
    rows.append({"section": section, "what": what, "value": value, "unit": unit,
                 "baseline": baseline, "baseline_what": baseline_what})


# ---- fmu --------------------------------------------------------------------------------------------------------
def bench_fmu(rows, quick):
    from fmu import ServoFmu, ServoParams, build
    from fmu.bench_step import _plain_cycles, _servo_cycles
    cycles = 2000 if quick else 10000
    axes = [ServoFmu(ServoParams(), name=f"bench{k}") for k in range(6)]
    try:
        ours = _servo_cycles(axes, cycles, 1e-3) * 1e6
    finally:
        for ax in axes:
            ax.close()
    plain = _plain_cycles(build(), 6, cycles, 1e-3) * 1e6
    _row(rows, "fmu", "one 1 ms cycle of one axis through ServoFmu (set inputs, doStep, get outputs)", ours, "µs",
         plain, "fmpy FMU2Slave setReal/doStep/getReal")


# ---- plant ------------------------------------------------------------------------------------------------------
def _bare_master_cycles(bus, pump, nodes, cycles):
    """SYNC out, pump, the TPDOs in: µs per cycle."""
    import can
    sync = can.Message(arbitration_id=0x80, data=b"", is_extended_id=False, check=False)
    want = len(nodes)
    t0 = time.perf_counter()
    for k in range(cycles):
        sync.timestamp = (k + 1) * 1e-3
        bus.send(sync)
        pump()
        got = 0
        while (m := bus.recv(0.0)) is not None:
            if 0x181 <= m.arbitration_id <= 0x1FF:
                got += 1
        if got < want:
            raise RuntimeError(f"bench: {got} of {want} TPDOs after SYNC {k + 1}")
    return (time.perf_counter() - t0) / cycles * 1e6


def _operational(bus, pump, nodes):
    import can
    bus.send(can.Message(arbitration_id=0, data=bytes((0x01, 0)), is_extended_id=False, timestamp=0.0))
    pump()
    while bus.recv(0.0) is not None:
        pass


def bench_plant(rows, quick):
    from drives.plant import Plant
    from drives.device import Device
    from drives.router import Router
    from drives.od import OdModel
    from drives import SERVO_EDS
    from gateway.bus import open_bus
    nodes = range(1, 7)
    cycles = 1000 if quick else 5000
    plant = Plant("virtual:bench-plant", nodes, "weld6", threaded=False).start()
    bus = open_bus("virtual:bench-plant")
    try:
        _operational(bus, plant.pump, nodes)
        us = _bare_master_cycles(bus, plant.pump, nodes, cycles)
    finally:
        bus.shutdown()
        plant.close()
    # baseline: the protocol alone, six CiA 301 devices with the same TPDO1 answering SYNC, no physics
    od = OdModel.from_eds(SERVO_EDS)
    pbus = open_bus("virtual:bench-bare")
    router = Router(pbus)
    devs = []
    router.on_sync = lambda counter, ts: [d.send_sync_tpdos(counter) for d in devs]
    for n in nodes:
        d = Device(od, n, lambda cob, data: router.send(cob, data, 0.0))
        router.add(d)
        d.power_on()
        devs.append(d)
    bus = open_bus("virtual:bench-bare")
    try:
        _operational(bus, lambda: router.poll(0.0), nodes)
        base = _bare_master_cycles(bus, lambda: router.poll(0.0), nodes, cycles)
    finally:
        bus.shutdown()
        pbus.shutdown()
    _row(rows, "plant", "plant cycle: SYNC in, 6 TPDOs out (incl. the bare master's bus work)", us, "µs", base,
         "6 CiA 301 devices without physics")
    _row(rows, "plant", "plant real-time factor at 1 ms under a bare lockstep master", 1000.0 / us, "×",
         1000.0 / base, "without physics")


# ---- sdo --------------------------------------------------------------------------------------------------------
def bench_sdo(rows, quick):
    import canopen
    from drives.plant import Plant
    from gateway.bus import open_bus
    from gateway.sdo_client import BusFrameIO, SdoClient
    from drives import SERVO_EDS
    n = 500 if quick else 2000

    def round_trips(bus_spec, node):
        bus = open_bus(bus_spec)
        try:
            sdo = SdoClient(BusFrameIO(bus), node)
            for _ in range(50):
                sdo.upload(0x6064, 0)
            samples = []
            for _ in range(n):
                t0 = time.perf_counter()
                sdo.upload(0x6064, 0)
                samples.append(time.perf_counter() - t0)
            return statistics.median(samples) * 1e6
        finally:
            bus.shutdown()

    plant = Plant("virtual:bench-sdo", [1], "weld6", threaded=True).start()
    try:
        ours = round_trips("virtual:bench-sdo", 1)
    finally:
        plant.close()
    network = canopen.Network()
    network.connect(interface="virtual", channel="bench-sdo-local")
    local = canopen.LocalNode(1, str(SERVO_EDS))
    network.add_node(local)
    try:
        theirs = round_trips("virtual:bench-sdo-local", 1)
    finally:
        network.disconnect()
    _row(rows, "sdo", "SDO expedited upload round trip (median), our drive served from its thread", ours, "µs",
         theirs, "canopen.LocalNode, same object, same client")


# ---- ik ---------------------------------------------------------------------------------------------------------
def bench_ik(rows, quick):
    import robots
    robot = robots.load("weld6")
    kin = robot.kinematics()
    rng = np.random.default_rng(1)
    qs = [robot.q_home + rng.uniform(-0.4, 0.4, robot.n) for _ in range(200 if quick else 1000)]
    poses = [kin.fk(q) for q in qs]
    seeds = [q + 1e-3 for q in qs]
    t0 = time.perf_counter()
    for pose, seed in zip(poses, seeds):
        kin.ik(pose, seed)
    analytic = (time.perf_counter() - t0) / len(qs) * 1e6
    t0 = time.perf_counter()
    for pose, seed in zip(poses, seeds):
        kin.ik_dls(pose, seed, tol=1e-10, max_iter=50)
    dls = (time.perf_counter() - t0) / len(qs) * 1e6
    _row(rows, "ik", "IK per cycle: analytic OPW nearest branch, seeded", analytic, "µs", dls,
         "damped least squares on pinocchio, same seed")


# ---- stack ------------------------------------------------------------------------------------------------------
def bench_stack(rows, quick, out_dir: Path):
    from gateway.rig import Rig, RunOptions, plant_mode
    from gateway.bus import BusSpec
    from gateway.motion import RUN_PROGRAM
    from gateway.tracking import DEFAULT_RECORDING
    where = plant_mode("auto", BusSpec.parse("virtual:rig0"))
    ours = "plant forked" if where == "fork" else "plant in the run's process (one core: nothing to fork onto)"
    runs = {}
    # each pair measured one after the other: this machine's speed drifts by ±15 % over minutes
    for label, bag, out, plant in (("recorded", None, out_dir / "bench-recorded", "auto"),
                                   ("recorded in process", None, out_dir / "bench-inprocess", "inprocess"),
                                   ("bare", None, None, "auto"),
                                   ("bare in process", None, None, "inprocess"),
                                   ("tracked, recorded", DEFAULT_RECORDING, out_dir / "bench-tracked", "auto"),
                                   ("tracked in process", DEFAULT_RECORDING, out_dir / "bench-tracked-inprocess",
                                    "inprocess")):
        result = Rig(RunOptions(program=RUN_PROGRAM, bag=bag, out=out, extra_cycles=50, plant=plant)).run()
        if result.stop_reason:
            raise RuntimeError(f"bench stack run ({label}) stopped: {result.stop_reason}")
        runs[label] = result
    per_cycle = {k: r.cycle_wall_time / r.cycles * 1e6 for k, r in runs.items()}
    rtf = {k: r.realtime_factor for k, r in runs.items()}
    _row(rows, "stack", f"the weld, 6 axes at 1 ms lockstep: plant + master + motion + recording ({ours}), "
                        "real-time factor over the cycles", rtf["recorded"], "×", rtf["recorded in process"],
         "the plant in the run's process, the record by a writer process")
    _row(rows, "stack", "the same, wall time per cycle", per_cycle["recorded"], "µs", per_cycle["recorded in process"],
         "the plant in the run's process")
    _row(rows, "stack", "the same without recording, wall time per cycle", per_cycle["bare"], "µs",
         per_cycle["bare in process"], "the plant in the run's process")
    _row(rows, "stack", "what recording costs a cycle", per_cycle["recorded"] - per_cycle["bare"], "µs",
         per_cycle["recorded in process"] - per_cycle["bare in process"], "with the plant in the run's process")
    _row(rows, "stack", "`hil run` as shipped: + seam sensor on the bus + tracking, real-time factor",
         rtf["tracked, recorded"], "×", rtf["tracked in process"], "the plant in the run's process")
    _row(rows, "stack", "`hil run` as shipped, wall time per cycle", per_cycle["tracked, recorded"], "µs",
         per_cycle["tracked in process"], "the plant in the run's process")
    rec = runs["tracked, recorded"]
    _row(rows, "stack", "`hil run` as shipped: boot and report around the cycles", rec.wall_time - rec.cycle_wall_time,
         "s", None, "")
    _row(rows, "stack", "peak memory of the run's process (max RSS)", resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
         / 1024.0, "MiB", None, "")
    _row(rows, "stack", "peak memory of its child processes (the plant's with the record; writer processes)",
         resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024.0, "MiB", None, "")


# ---- jitter -----------------------------------------------------------------------------------------------------
def _intervals(stamps):
    d = np.diff(np.array(stamps))
    return np.abs(d - 1e-3)


def bench_jitter(rows, quick):
    import can
    import canopen
    from drives.plant import Plant
    from gateway.master import Master, MasterConfig
    seconds = 2.0 if quick else 5.0
    # ours: the master pacing SYNC in real time, the plant threaded in this process
    plant = Plant("virtual:bench-rt", range(1, 7), "weld6", threaded=True).start()
    listener = can.Bus(interface="virtual", channel="bench-rt")
    stamps = []
    stop = threading.Event()

    def listen():
        while not stop.is_set():
            m = listener.recv(0.05)
            if m is not None and m.arbitration_id == 0x80:
                stamps.append(m.timestamp)
    th = threading.Thread(target=listen, daemon=True)
    try:
        master = Master("virtual:bench-rt", MasterConfig(realtime=True))
        master.boot()
        master.start()
        master.enable()
        th.start()
        for _ in range(int(seconds / 1e-3)):
            master.cycle()
        master.close()
    finally:
        stop.set()
        th.join()
        listener.shutdown()
        plant.close()
    ours = _intervals(stamps[1:])
    # canopen's SYNC producer (python-can periodic task) on its own bus, nothing else loading the process
    network = canopen.Network()
    network.connect(interface="virtual", channel="bench-rt-canopen")
    listener = can.Bus(interface="virtual", channel="bench-rt-canopen")
    theirs_stamps = []
    network.sync.start(1e-3)
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        m = listener.recv(0.05)
        if m is not None and m.arbitration_id == 0x80:
            theirs_stamps.append(m.timestamp)
    network.sync.stop()
    network.disconnect()
    listener.shutdown()
    theirs = _intervals(theirs_stamps[1:])
    for label, f in (("median", np.median), ("p99", lambda a: np.percentile(a, 99)), ("max", np.max)):
        _row(rows, "jitter", f"SYNC interval error {label}, 1 ms, our real-time master (plant in the process)",
             float(f(ours)) * 1e6, "µs", float(f(theirs)) * 1e6, "canopen's SYNC producer alone")


# ---- sync -------------------------------------------------------------------------------------------------------
def bench_sync(rows, quick):
    from gateway.motion import compare_sync_modes
    from gateway.motion.compare import summarize
    n = 10 if quick else 30
    t = summarize(compare_sync_modes("weld6", n, 1))
    _row(rows, "sync", f"max distance from the line over {n} random MOVLs, 6-DoF phase-synchronised",
         t["max_phase_deviation_um"], "µm", t["max_path_deviation_um"], "1-DoF path mode, same moves")
    _row(rows, "sync", "the same after a speed change mid-move (re-plan)", t["max_replan_phase_deviation_um"], "µm",
         t["max_replan_path_deviation_um"], "path mode")
    _row(rows, "sync", f"moves of {n} where Ruckig fell back to time sync (from rest / after a re-plan)",
         t["phase_fallbacks"], "moves", t["replan_phase_fallbacks"], "after a re-plan")


# ---- command ----------------------------------------------------------------------------------------------------
def render(rows) -> str:
    out = []
    section = None
    for r in rows:
        if r["section"] != section:
            section = r["section"]
            out.append(f"[{section}]")
        base = "" if r["baseline"] is None else f"   baseline {r['baseline']:.3g} {r['unit']} ({r['baseline_what']})"
        out.append(f"  {r['what']}: {r['value']:.3g} {r['unit']}{base}")
    return "\n".join(out)


def run_bench(only=SECTIONS, quick=False, out_dir: Path | None = None) -> list[dict]:
    import tempfile
    rows: list[dict] = []
    out_dir = Path(out_dir or tempfile.mkdtemp(prefix="hil-bench-"))
    fns = {"fmu": bench_fmu, "plant": bench_plant, "sdo": bench_sdo, "ik": bench_ik,
           "stack": lambda r, q: bench_stack(r, q, out_dir), "jitter": bench_jitter, "sync": bench_sync}
    for name in only:
        fns[name](rows, quick)
    return rows


def add_parser(subparsers):
    p = subparsers.add_parser("bench", help="speed and memory figures, each beside a baseline measured in the same run",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--only", help=f"comma-separated sections of: {', '.join(SECTIONS)}")
    p.add_argument("--quick", action="store_true", help="fewer repetitions (rougher figures)")
    p.add_argument("--json", help="also write the figures to this JSON file")
    p.set_defaults(fn=run)
    return p


def run(args) -> int:
    only = SECTIONS
    if args.only:
        only = tuple(s.strip() for s in args.only.split(","))
        unknown = [s for s in only if s not in SECTIONS]
        if unknown:
            print(f"hil bench: unknown section {unknown[0]!r} (sections: {', '.join(SECTIONS)})", file=sys.stderr)
            return 2
    rows = run_bench(only, args.quick)
    print(render(rows))
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=2))
    return 0
