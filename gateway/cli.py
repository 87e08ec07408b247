"""The `hil` command: run, drives, sdo, commission, replay, bag, log, busload, bench.

Every error a user can cause ends in one line on stderr and a non-zero exit (2 for usage, 1 for failures);
set HIL_DEBUG=1 to see the traceback of an internal error.
"""
from __future__ import annotations

import argparse
import os
import re
import signal
import sys
import time
from pathlib import Path

from gateway.arguments import bitrate, bus_spec, duration, node_list

EXIT_FAIL, EXIT_USAGE = 1, 2


class UsageError(ValueError):
    """A bad argument value; one line."""


# ---- commands -----------------------------------------------------------------------------------------------
def cmd_run(args) -> int:
    from gateway.rig import Rig, RunOptions
    from gateway.motion import RUN_PROGRAM
    program = Path(args.program) if args.program else RUN_PROGRAM
    out = Path(args.out) if args.out else Path("runs") / f"{program.stem}-{time.strftime('%Y%m%d-%H%M%S')}"
    bag = None if args.no_bag else (Path(args.bag) if args.bag else default_bag())
    options = RunOptions(program=program, robot=args.robot, bag=bag, bag_topic=args.bag_topic, bus=args.bus,
                         cycle=args.cycle, faults=tuple(args.fault or ()),
                         sensor=Path(args.sensor) if args.sensor else None,
                         realtime=args.realtime, out=out, plant="none" if args.no_plant else args.plant,
                         tracking=args.tracking, sync=args.sync, feedforward=not args.no_feedforward,
                         progress=not args.quiet, nodes=args.nodes,
                         log=(lambda text: None) if args.quiet else (lambda text: print(text, file=sys.stderr)))
    rig = Rig(options)
    result = rig.run()
    print_summary(result)
    return 0 if result.ok else EXIT_FAIL


def default_bag() -> Path | None:
    from gateway.tracking import DEFAULT_RECORDING
    return DEFAULT_RECORDING


def print_summary(result) -> None:
    if result.folder is not None and (Path(result.folder) / "report.json").is_file():
        import json
        from gateway.report import format_summary
        print(format_summary(json.loads((Path(result.folder) / "report.json").read_text())))
        print(f"run folder  {result.folder}")
        if not result.ok:
            print(f"stopped     {result.stop_reason}")
        return
    s = result.summary
    rows = [("run folder", str(result.folder) if result.folder else "-"),
            ("simulated", f"{result.sim_time:.2f} s in {result.cycles} cycles"),
            ("wall", f"{result.wall_time:.2f} s ({result.realtime_factor:.1f}× real time)")]
    report = s.get("report", {})
    for key, label in (("tracking", "tracking error"), ("following_error", "following error"),
                       ("faults", "faults")):
        if key in report:
            rows.append((label, report[key] if isinstance(report[key], str) else str(report[key])))
    if "bus_load_worst" in s:
        rows.append(("bus load", f"{s['bus_load_nominal']:.0%} nominal, {s['bus_load_worst']:.0%} worst case "
                                 f"({'fits' if s['bus_fits'] else 'does not fit'} the bitrate)"
                                 + (f", {s['late_frames']} late frames" if s.get("late_frames") else "")))
    if "sync_jitter" in s:
        j = s["sync_jitter"]
        rows.append(("SYNC jitter", f"median {j['median'] * 1e6:.0f} µs, p99 {j['p99'] * 1e6:.0f} µs, "
                                    f"max {j['max'] * 1e6:.0f} µs"))
    rows.append(("result", "completed" if result.ok else f"stopped: {result.stop_reason}"))
    width = max(len(k) for k, _ in rows)
    for k, v in rows:
        print(f"{k:<{width}}  {v}")


def cmd_drives(args) -> int:
    from drives.plant import Plant
    storage = Path(args.storage).expanduser() if args.storage else None
    plant = Plant(args.bus, args.nodes, args.robot, storage=storage, clock=args.clock, threaded=True,
                  sync_loss=args.sync_loss)
    stop = []
    signal.signal(signal.SIGTERM, lambda *_: stop.append(1))
    with plant:
        nodes = ",".join(str(n) for n in args.nodes)
        print(f"serving {len(args.nodes)} drive(s), nodes {nodes}, robot {plant.robot.name}, on {args.bus}"
              + (f", parameters in {storage}" if storage else "") + "; Ctrl-C to stop", flush=True)
        try:
            while not stop:
                time.sleep(0.2)
                plant.check()
        except KeyboardInterrupt:
            pass
    return 0


def cmd_busload(args) -> int:
    import robots
    from gateway.busload import compute, render
    from gateway.pdo_layout import LAYOUTS
    from gateway.protocol.cia402 import Mode
    robot = robots.load(args.robot)
    axes = args.axes or robot.n
    load = compute(LAYOUTS[Mode.CYCLIC_SYNC_POSITION], axes, args.cycle, args.bitrate, args.heartbeat)
    print(f"{robot.name}: CSP, RPDO1 = controlword + target position + torque offset, "
          f"TPDO1 = statusword + position actual + torque actual")
    print(render(load))
    return 0 if load.fits else EXIT_FAIL


def cmd_bag_info(args) -> int:
    from gateway.recordings import info
    print(info(Path(args.path)).render())
    return 0


def cmd_replay(args) -> int:
    from gateway.replay import ReplayOptions, replay
    options = ReplayOptions(log=Path(args.log), bus=args.bus, speed=args.speed, fast=args.fast,
                            include=args.ids, exclude=args.exclude, master_side=args.master_side,
                            plant=args.plant, robot=args.robot, nodes=args.nodes, compare=args.compare)
    result = replay(options, out=sys.stdout)
    return 0 if result.ok else EXIT_FAIL


def cmd_log_convert(args) -> int:
    from gateway.logs import convert
    n = convert(Path(args.input), Path(args.output))
    print(f"{n} frames written to {args.output}")
    return 0


def cmd_log_repair(args) -> int:
    from gateway.record import repair_mcap
    print(repair_mcap(Path(args.path)).describe())
    return 0


def cmd_report(args) -> int:
    from gateway.report import rebuild_report
    folder = rebuild_report(Path(args.folder))
    print(f"report rebuilt from run.mcap: {folder}")
    return 0


# ---- the parser ---------------------------------------------------------------------------------------------
def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="hil", description="Hardware-in-the-loop gateway over CAN for welding robots: simulated CiA-402 "
                                "drives, a CANopen master with jerk-limited motion, seam tracking from recordings.")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", required=True)

    r = sub.add_parser("run", help="run a weld program against the drives and write a run folder (the main job)",
                       description="Run a weld program on a robot with a seam recording, the drives on a bus, "
                                   "lockstep by default; write report.json, report.md with plots, can.log, run.mcap.")
    r.add_argument("program", nargs="?", help="weld program (YAML; default: the shipped weld_fillets.yaml)")
    r.add_argument("--robot", help="robot description (default: the program's robot)")
    r.add_argument("--bag", help="seam recording (default: the shipped one)")
    r.add_argument("--bag-topic", help="the recording's seam-frame or laser-profile topic, where it has several")
    r.add_argument("--no-bag", action="store_true", help="no seam sensor on the bus, no tracking")
    r.add_argument("--sensor", help="seam sensor description (YAML; default: drives/sensors/laser_seam.yaml)")
    r.add_argument("--fault", action="append", metavar="SPEC",
                   help="inject a fault (repeatable): drop:COBID@T, silence:NODE@T, collide:NODE:NM@T[+DURATION]; "
                        "times in s of the run, the plant in this process")
    r.add_argument("--bus", type=bus_spec, default="virtual:rig0", help="bus spec (default virtual:rig0)")
    r.add_argument("--cycle", type=duration, default=1e-3, help="communication cycle (default 1ms)")
    r.add_argument("--realtime", action="store_true", help="pace SYNC by the wall clock (default lockstep)")
    r.add_argument("--out", help="run folder (default runs/PROGRAM-TIME)")
    where = r.add_mutually_exclusive_group()
    where.add_argument("--no-plant", action="store_true",
                       help="controller only: the drives are served elsewhere (e.g. `hil drives` on vcan0)")
    where.add_argument("--plant", choices=("auto", "process", "inprocess"), default="auto",
                       help="where the drives run: a process of their own (default on two cores or more; on the "
                            "virtual bus forked off the run, writing the record too), or this one (a debugger)")
    r.add_argument("--nodes", type=node_list, default=(1, 2, 3, 4, 5, 6), help="drive node ids (default 1-6)")
    r.add_argument("--tracking", choices=("queue", "naive", "off"), default="queue",
                   help="seam tracking: queued by path position (default), applied at capture time, or off")
    r.add_argument("--sync", choices=("path", "phase"), default="path",
                   help="MOVL planning: 1-DoF along the path (default) or the 6-DoF phase-synchronised option")
    r.add_argument("--no-feedforward", action="store_true", help="no torque feed-forward, no deflection compensation")
    r.add_argument("-q", "--quiet", action="store_true", help="no progress bar, no event lines")
    r.set_defaults(fn=cmd_run)

    d = sub.add_parser("drives", help="serve the simulated drives on a bus for an external controller",
                       description="Serve simulated CiA-402 servo drives (one per robot joint) on a bus until Ctrl-C.")
    d.add_argument("--bus", type=bus_spec, required=True, help="bus spec, e.g. socketcan:vcan0")
    d.add_argument("--nodes", type=node_list, default=(1, 2, 3, 4, 5, 6), help="node ids (default 1-6)")
    d.add_argument("--robot", default="weld6", help="robot whose joints the drives move (default weld6)")
    d.add_argument("--storage", default="~/.cache/hil-gateway/parameters",
                   help="folder of the drives' stored parameters (0x1010/0x1011); '' for none")
    d.add_argument("--clock", choices=("sync", "wall"), default="sync",
                   help="sync: SYNC-locked once SYNC arrives (default); wall: always the wall clock")
    d.add_argument("--sync-loss", action="store_true", help="fault the drives when SYNC stops (real time)")
    d.set_defaults(fn=cmd_drives)

    from gateway import sdo_command
    sdo_command.add_parser(sub).set_defaults(fn=sdo_command.run)
    from gateway import commission
    commission.add_parser(sub).set_defaults(fn=commission.run)

    rp = sub.add_parser("replay", help="play a CAN log onto a bus (original timing, scaled, or as fast as possible)",
                        description="Play any log python-can reads (candump .log, ASC, BLF, TRC, ...) onto a bus.")
    rp.add_argument("log", help="the log file")
    rp.add_argument("--bus", type=bus_spec, default="virtual:replay", help="bus spec (default virtual:replay)")
    rp.add_argument("--speed", type=float, default=1.0, help="time scale: 2 = twice as fast (default 1)")
    rp.add_argument("--fast", action="store_true", help="as fast as possible, ignoring the timing")
    rp.add_argument("--ids", type=_id_list, help="only these COB-IDs (e.g. 0x181,0x200-0x27F)")
    rp.add_argument("--exclude", type=_id_list, help="not these COB-IDs")
    rp.add_argument("--master-side", action="store_true",
                    help="only the frames a CANopen master sends (NMT, SYNC, RPDOs, SDO requests)")
    rp.add_argument("--plant", action="store_true",
                    help="replay the master's side of a run against simulated drives in this process, lockstep")
    rp.add_argument("--compare", action="store_true",
                    help="with --plant: compare the drives' TPDOs with those in the log")
    rp.add_argument("--robot", default="weld6", help="with --plant: the robot (default weld6)")
    rp.add_argument("--nodes", type=node_list, default=(1, 2, 3, 4, 5, 6), help="with --plant: node ids")
    rp.set_defaults(fn=cmd_replay)

    b = sub.add_parser("bag", help="inspect recordings, make seam recordings")
    bsub = b.add_subparsers(dest="bag_command", metavar="ACTION", required=True)
    bi = bsub.add_parser("info", help="topics, types, rates, duration, gaps of a ROS 1/2 bag or MCAP")
    bi.add_argument("path")
    bi.set_defaults(fn=cmd_bag_info)
    from gateway.tracking import make_command
    make_command.add_parser(bsub)

    lg = sub.add_parser("log", help="convert CAN logs, repair a run record")
    lsub = lg.add_subparsers(dest="log_command", metavar="ACTION", required=True)
    lc = lsub.add_parser("convert", help="convert between the log formats python-can knows (by extension: "
                                         ".log .asc .blf .trc .csv .mf4)")
    lc.add_argument("input")
    lc.add_argument("output")
    lc.set_defaults(fn=cmd_log_convert)
    lr = lsub.add_parser("repair", help="make a run.mcap left without its footer (a crash) readable again")
    lr.add_argument("path")
    lr.set_defaults(fn=cmd_log_repair)

    rr = sub.add_parser("report", help="rebuild a run folder's report (report.json, report.md, plots) from run.mcap")
    rr.add_argument("folder")
    rr.set_defaults(fn=cmd_report)

    bl = sub.add_parser("busload", help="bus load per cycle of the CSP configuration, and whether it fits",
                        description="Bus load of SYNC + one RPDO and one TPDO per axis per cycle, from the PDO maps "
                                    "and the CAN frame length (nominal and worst-case bit stuffing).")
    bl.add_argument("--robot", default="weld6")
    bl.add_argument("--axes", type=int, help="number of axes (default: the robot's joints)")
    bl.add_argument("--cycle", type=duration, default=1e-3)
    bl.add_argument("--bitrate", type=bitrate, default=1_000_000)
    bl.add_argument("--heartbeat", type=duration, default=0.1, help="heartbeat period per node (default 100ms)")
    bl.set_defaults(fn=cmd_busload)

    from gateway import bench
    bench.add_parser(sub)
    return p


def _id_list(text: str) -> tuple[tuple[int, int], ...]:
    out = []
    for part in text.split(","):
        m = re.fullmatch(r"\s*(0x[0-9a-fA-F]+|\d+)(?:\s*-\s*(0x[0-9a-fA-F]+|\d+))?\s*", part)
        if not m:
            raise argparse.ArgumentTypeError(f"{text!r}: COB-IDs are numbers or ranges, e.g. 0x181,0x200-0x27F")
        a = int(m[1], 0)
        out.append((a, int(m[2], 0) if m[2] else a))
    return tuple(out)


def _known_errors() -> tuple[type, ...]:
    """Exceptions that carry a one-line message for the user."""
    from gateway.bus import BusSpecError
    from gateway.master import MasterError
    from gateway.motion import ProgramError
    from gateway.rig import RigError
    from robots import RobotError
    from drives.plant import PlantError
    from drives.device import DeviceError
    from gateway.faults import FaultSpecError
    from gateway.logs import LogError
    errors = [BusSpecError, MasterError, ProgramError, RigError, RobotError, PlantError, DeviceError, UsageError,
              FaultSpecError, LogError, FileNotFoundError, IsADirectoryError, PermissionError]
    try:
        from gateway.record import RecordError
        errors.append(RecordError)
    except ImportError:
        pass
    from gateway.recordings import RecordingError, SeamDescriptionError, SensorPathError
    from gateway.tracking import NominalPathError, SeamFrameError, TrackerError, WorldSeamSourceError
    from drives.sensors import SensorDescriptionError
    from drives.seam_sensor import SeamSensorError
    errors += [RecordingError, SeamDescriptionError, SensorPathError, NominalPathError, SeamFrameError,
               TrackerError, WorldSeamSourceError, SensorDescriptionError, SeamSensorError]
    return tuple(errors)


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.fn(args) or 0
    except KeyboardInterrupt:
        print("hil: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:   # noqa: BLE001 — the one place that turns failures into one line
        if os.environ.get("HIL_DEBUG"):
            raise
        known = isinstance(exc, _known_errors())
        text = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        if isinstance(exc, (FileNotFoundError, IsADirectoryError, PermissionError)) and exc.filename:
            text = f"{exc.strerror}: {exc.filename}"
        prefix = "hil: error: " if known else f"hil: internal error ({type(exc).__name__}): "
        print(prefix + text, file=sys.stderr)
        return EXIT_FAIL


if __name__ == "__main__":
    sys.exit(main())
