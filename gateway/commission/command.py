"""``hil commission``: the command line around ``session.Session``.

    hil commission --bus SPEC NODE [--robot weld6] [--target-bandwidth HZ] [--store] [--report DIR] [--dcf FILE]
                   [--simulate]

``add_parser(subparsers)`` registers it; ``run(args)`` carries it out and returns the exit code: 0 done,
1 the session stopped (node silent or refusing, unsafe to test, drive fault, target not reachable or not
met), 2 usage, 130 interrupted. Progress and the report go to stdout, an error is one line on stderr.
"""
from __future__ import annotations

import argparse
import math

from gateway.arguments import node_id, positive
import sys
from pathlib import Path

from gateway.bus import BusSpec, BusSpecError
from gateway.commission.errors import CommissionError

_EPILOG = """\
what it does, over SDO and PDO only:
  1  boots the node (NMT reset) and reads its identity, factor group and drive-train data (0x2010)
  2  sets the joint's limits from the robot description (0x607D, 0x607F, 0x6080, 0x6072, 0x6065, 0x6066)
     and reads each back
  3  maps TPDO2 (velocity actual, torque actual, statusword; every SYNC) and enables in CSP
  4  velocity step in CSV and position step in CSP, small, on one side of where the axis is and away from
     its ends: rise time, overshoot, settling, steady-state error, -3 dB bandwidth, inertia
  5  with --target-bandwidth: gains 0x2000..0x2002 for it, the step again until it is met (within
     --tolerance), the old gains back if it is not
  6  the axis back where it started, disabled; --store saves the parameters in the node (0x1010:01)

examples:
  hil commission --bus socketcan:vcan0 2 --target-bandwidth 6 --store --report commission-node2
  hil commission --bus virtual:try 3 --simulate --target-bandwidth 7     (the simulated drive, in-process)
"""


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``commission`` on ``subparsers`` (from ArgumentParser.add_subparsers)."""
    p = subparsers.add_parser(
        "commission", help="commission one drive: identify, set limits, step tests, tune, store (SDO/PDO only)",
        description="Commission one CiA 402 drive as on a real one: identify it, set its limits from the robot\n"
                    "description, measure its velocity and position loops by step tests read from its TPDOs,\n"
                    "tune the velocity loop to a target bandwidth and store the parameters.",
        epilog=_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--bus", dest="commission_bus", required=True, metavar="SPEC",
                   help="bus spec INTERFACE:CHANNEL[@BITRATE], e.g. virtual:rig0, socketcan:vcan0")
    p.add_argument("node", type=node_id, metavar="NODE", help="node id 1..127 (node n drives joint n)")
    p.add_argument("--robot", default="weld6", help="robot description the limits come from (default weld6)")
    p.add_argument("--target-bandwidth", type=positive("target bandwidth", "Hz"), metavar="HZ",
                   help="tune the velocity loop for this -3 dB bandwidth (default: measure only)")
    p.add_argument("--tolerance", type=positive("tolerance", "%"), default=10.0, metavar="PCT",
                   help="how close the measured bandwidth must come to the target, %% (default 10)")
    p.add_argument("--store", action="store_true", help='store the parameters in the node at the end (0x1010:01 "save")')
    p.add_argument("--report", type=Path, metavar="DIR",
                   help="write commission.json, plots (PNG) and the traces (CSV) into DIR")
    p.add_argument("--dcf", type=Path, metavar="FILE", help="save a DCF of the commissioned node")
    p.add_argument("--cycle", type=positive("cycle", "ms"), default=1.0, metavar="MS",
                   help="SYNC period of the tests, ms (default 1)")
    p.add_argument("--fe-window", type=positive("following-error window", "°"), default=1.0, metavar="DEG",
                   help="following-error window 0x6065, degrees of the joint (default 1)")
    p.add_argument("--fe-timeout", type=positive("following-error timeout", "ms"), default=10.0, metavar="MS",
                   help="following-error timeout 0x6066, ms (default 10)")
    p.add_argument("--margin", type=positive("margin", "°"), default=5.0, metavar="DEG",
                   help="degrees kept from each end of the joint's range (default 5)")
    p.add_argument("--timeout", type=positive("timeout", "s"), default=0.5, metavar="S",
                   help="seconds to wait for each SDO answer (default 0.5)")
    p.add_argument("--simulate", action="store_true",
                   help="serve the simulated drive for NODE in this process on the bus first (for a try on "
                        "virtual:..., where no other process can reach the bus)")
    p.add_argument("--sim-storage", type=Path, metavar="DIR",
                   help="with --simulate: the simulated drive's parameter memory (default: none, nothing survives)")
    return p


def options_from(args):
    """The session's ``CommissionOptions`` from parsed arguments (SI units)."""
    from gateway.commission.session import CommissionOptions
    return CommissionOptions(
        node=args.node, robot=args.robot, target_bandwidth=args.target_bandwidth, tolerance=args.tolerance / 100.0,
        store=args.store, dcf=args.dcf, cycle=args.cycle * 1e-3, fe_window=math.radians(args.fe_window),
        fe_timeout=args.fe_timeout * 1e-3, margin=math.radians(args.margin), sdo_timeout=args.timeout)


def run(args, *, pump=None) -> int:
    """Carry out a parsed ``hil commission``; returns the exit code. ``pump``: a cooperative plant already in
    this process (scripts and tests); ``--simulate`` starts one."""
    try:
        spec = BusSpec.parse(args.commission_bus)
    except BusSpecError as exc:
        return _fail(str(exc), 2)
    if getattr(args, "simulate", False) and pump is None:
        from drives.plant import Plant, PlantError
        try:
            plant = Plant(spec, [args.node], args.robot, threaded=False, storage=args.sim_storage).start()
        except (PlantError, ValueError, OSError) as exc:
            return _fail(f"--simulate: {str(exc).strip()}", 2)
        try:
            return _run(args, spec, plant.pump)
        finally:
            plant.close()
    return _run(args, spec, pump)


def _run(args, spec: BusSpec, pump) -> int:
    from gateway.commission.session import Session
    try:
        options = options_from(args)
        session = Session(spec, options, pump=pump, log=lambda text: print(text, flush=True))
    except CommissionError as exc:
        return _fail(str(exc), 2)
    try:
        result = session.run()
    except CommissionError as exc:
        return _fail(str(exc), exc.code)
    except KeyboardInterrupt:
        return _fail(f"interrupted; node {options.node} stopped and disabled", 130)
    from gateway.commission.report import ReportError, text_report, write_report
    print()
    print(text_report(result, str(spec)))
    if args.report is not None:
        try:
            files = write_report(result, args.report)
        except ReportError as exc:
            return _fail(str(exc), 1)
        print(f"Report: {args.report} ({', '.join(f.name for f in files)})")
    return 0


def _fail(text: str, code: int) -> int:
    print(f"hil commission: {text}", file=sys.stderr)
    return code
