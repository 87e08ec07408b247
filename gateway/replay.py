"""`hil replay`: play a CAN log onto a bus, or re-run the drives' side of a recorded session.

Onto a bus the frames keep their original spacing (scaled by ``speed``) or go as fast as possible; pacing is done
here (sleep, then a short spin) rather than with python-can's MessageSync, which runs ~0.1 ms late on median.

Against the plant (``plant=True``): only the frames a CANopen master sends (NMT, SYNC, RPDOs, SDO requests) are
played, in order, into simulated drives in this process, and the plant is pumped after each, lockstep: the
drives answer exactly as they did in the run, and ``compare`` checks their TPDOs against those in the log.
"""
from __future__ import annotations

import time
from collections import Counter, defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import can

from gateway.bus import open_bus
from gateway.logs import LogError, read_log


RPDO_BASES = (0x200, 0x300, 0x400, 0x500)
TPDO_BASES = (0x180, 0x280, 0x380, 0x480)


def is_master_frame(cob_id: int) -> bool:
    """What a master puts on a CANopen bus (pre-defined connection set): NMT, SYNC, RPDOs 1–4, SDO requests."""
    return cob_id in (0x000, 0x080) or any(b + 1 <= cob_id <= b + 0x7F for b in RPDO_BASES) \
        or 0x601 <= cob_id <= 0x67F


def is_tpdo(cob_id: int) -> bool:
    return any(b + 1 <= cob_id <= b + 0x7F for b in TPDO_BASES)


@dataclass(frozen=True)
class ReplayOptions:
    log: Path
    bus: str = "virtual:replay"
    speed: float = 1.0
    fast: bool = False
    include: tuple | None = None      # ((lo, hi), ...) COB-ID ranges
    exclude: tuple | None = None
    master_side: bool = False
    plant: bool = False
    robot: str = "weld6"
    nodes: tuple = (1, 2, 3, 4, 5, 6)
    compare: bool = False


@dataclass
class ReplayResult:
    frames: int
    ok: bool = True
    compared: int = 0
    mismatches: int = 0
    first_mismatch: str = ""
    tpdos: list | None = None         # (cob_id, data) the plant sent, when replayed against it
    others: Counter = field(default_factory=Counter)   # node -> TPDOs in the log of nodes the plant has not


def _wanted(options: ReplayOptions):
    inc, exc = options.include, options.exclude

    def wanted(cob: int) -> bool:
        if options.master_side or options.plant:
            if not is_master_frame(cob):
                return False
        if inc and not any(lo <= cob <= hi for lo, hi in inc):
            return False
        if exc and any(lo <= cob <= hi for lo, hi in exc):
            return False
        return True
    return wanted


def replay(options: ReplayOptions, out=None) -> ReplayResult:
    if options.speed <= 0:
        raise LogError(f"replay speed {options.speed} must be > 0")
    if options.plant:
        return _replay_against_plant(options, out)
    wanted = _wanted(options)
    bus = open_bus(options.bus)
    n = 0
    try:
        t0_log = None
        t0_wall = time.monotonic()
        for msg in read_log(options.log):
            if msg.is_error_frame or not wanted(msg.arbitration_id):
                continue
            if t0_log is None:
                t0_log = msg.timestamp
            if not options.fast:
                _sleep_until(t0_wall + (msg.timestamp - t0_log) / options.speed)
            bus.send(can.Message(arbitration_id=msg.arbitration_id, data=msg.data, dlc=msg.dlc,
                                 is_extended_id=msg.is_extended_id, is_remote_frame=msg.is_remote_frame,
                                 is_fd=msg.is_fd, timestamp=time.time(), check=False))
            n += 1
    finally:
        bus.shutdown()
    if out is not None:
        print(f"{n} frames replayed onto {options.bus}", file=out)
    return ReplayResult(frames=n, ok=n > 0)


def _replay_against_plant(options: ReplayOptions, out) -> ReplayResult:
    from drives.plant import Plant
    frames = list(read_log(options.log))
    if not frames:
        raise LogError(f"{options.log}: no frames in the log")
    wanted = _wanted(options)
    channel = f"replay-{id(options)}"
    plant = Plant(f"virtual:{channel}", options.nodes, options.robot, threaded=False).start()
    bus = open_bus(f"virtual:{channel}")
    sent: list[tuple[int, bytes]] = []
    n = 0
    try:
        for msg in frames:
            if msg.is_error_frame or not wanted(msg.arbitration_id):
                continue
            bus.send(can.Message(arbitration_id=msg.arbitration_id, data=msg.data, is_extended_id=False,
                                 timestamp=msg.timestamp, check=False))
            n += 1
            plant.pump()
            while (reply := bus.recv(0.0)) is not None:
                if is_tpdo(reply.arbitration_id):
                    sent.append((reply.arbitration_id, bytes(reply.data)))
    finally:
        bus.shutdown()
        plant.close()
    result = ReplayResult(frames=n, tpdos=sent)
    if options.compare:
        # the drives' TPDOs only: other devices of the run (the seam sensor) are not in this plant
        served = set(options.nodes)
        original = defaultdict(list)
        for msg in frames:
            if is_tpdo(msg.arbitration_id):
                if msg.arbitration_id & 0x7F in served:
                    original[msg.arbitration_id].append(bytes(msg.data))
                else:
                    result.others[msg.arbitration_id & 0x7F] += 1
        produced = defaultdict(list)
        for cob, data in sent:
            produced[cob].append(data)
        for cob in sorted(set(original) | set(produced)):
            a, b = original.get(cob, []), produced.get(cob, [])
            for k in range(max(len(a), len(b))):
                result.compared += 1
                if k >= len(a) or k >= len(b) or a[k] != b[k]:
                    result.mismatches += 1
                    if not result.first_mismatch:
                        got = b[k].hex() if k < len(b) else "nothing"
                        want = a[k].hex() if k < len(a) else "nothing"
                        result.first_mismatch = f"COB-ID 0x{cob:03X} frame {k + 1}: log {want}, replay {got}"
        result.ok = result.mismatches == 0
        if out is not None:
            if result.ok:
                print(f"{n} master frames replayed against the plant: all {result.compared} TPDOs of nodes "
                      f"{_nodes_text(served)} identical to the log", file=out)
            else:
                print(f"{n} master frames replayed against the plant: {result.mismatches} of {result.compared} "
                      f"TPDOs of nodes {_nodes_text(served)} differ; first: {result.first_mismatch}", file=out)
            if result.others:
                others = ", ".join(f"{count} of node {node} (0x{node:02X})"
                                   for node, count in sorted(result.others.items()))
                print(f"not compared, their devices are not in the plant: the log's TPDOs {others}", file=out)
    elif out is not None:
        print(f"{n} master frames replayed against the plant; it answered with {len(sent)} TPDOs", file=out)
    return result


def _nodes_text(nodes) -> str:
    ns = sorted(nodes)
    return f"{ns[0]}–{ns[-1]}" if ns == list(range(ns[0], ns[-1] + 1)) and len(ns) > 2 else ",".join(map(str, ns))


def _sleep_until(t_wall: float) -> None:
    while True:
        left = t_wall - time.monotonic()
        if left <= 0:
            return
        if left > 0.0005:
            time.sleep(left - 0.0004)
