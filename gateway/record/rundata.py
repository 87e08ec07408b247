"""RunData: everything a report is computed from, as arrays (the recorder's columns, trimmed).

The recorder hands its columns over at close; ``load_run`` rebuilds the same from a run folder's MCAP
(e.g. after a crash and ``repair``), so a report can always be made again from the record alone.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import RecordError


@dataclass
class RunData:
    """meta: robot, joint_names, nodes, channel, bitrate, epoch_ns, gear_ratio, rated_torque, tau_max ...

    cycles: one row per cycle (t, q_cmd, q_act, qd_act, tau_act, following_error, statusword, mode,
    error_code, p_cmd, R_cmd, p_act, R_act, correction, move, kind, segment, arc_on, path_distance,
    late_frames, compute_time, frames, bus_bits, bus_bits_worst, wall [, qd_cmd, tau_cmd]); seam: one row per
    frame (t, t_capture, seq, lateral, height, quality, valid, joint_type, gap); truth: {world (M, 3), t,
    lateral, height} or None; moves: dicts as ``move_dict`` makes them; events: {t, level, text}.
    """
    meta: dict
    cycles: dict[str, np.ndarray]
    seam: dict[str, np.ndarray]
    truth: dict | None = None
    moves: list[dict] = field(default_factory=list)
    events: list[dict] = field(default_factory=list)
    log: dict = field(default_factory=dict)       # what the writers counted: can frames, clamped, files

    @property
    def n_cycles(self) -> int:
        return len(self.cycles["t"])


def _pose_dict(pose) -> dict:
    from .cdr import quaternions
    if pose is None:
        return None
    q = quaternions(np.asarray(pose.R, float)[None])[0]
    return {"xyz": [float(v) for v in pose.p], "quaternion_xyzw": [float(v) for v in q]}


def _num(x):
    try:
        v = float(x)
    except (TypeError, ValueError):
        return math.nan
    return v


def move_dict(record) -> dict:
    """A gateway.motion MoveRecord (or anything with its fields) as a plain dict."""
    try:
        d = {
            "index": int(record.index), "kind": str(record.kind),
            "line": int(record.line) if record.line is not None else None,
            "t_start": float(record.t_start), "t_end": _num(record.t_end),
            "start": _pose_dict(record.start), "end": _pose_dict(getattr(record, "end", None)),
            "length": _num(getattr(record, "length", 0.0)), "angle": _num(getattr(record, "angle", 0.0)),
            "binding": str(getattr(record, "binding", "") or ""), "velocity": _num(getattr(record, "velocity", math.nan)),
            "sync": str(getattr(record, "sync", "") or ""),
            "max_line_deviation": _num(getattr(record, "max_line_deviation", math.nan)),
        }
    except AttributeError as err:
        raise RecordError(f"move record {record!r}: missing field ({err})") from None
    except (TypeError, ValueError) as err:
        raise RecordError(f"move record {record!r}: {err}") from None
    return d


def meta_json(meta: dict) -> str:
    return json.dumps(meta, default=lambda o: o.tolist() if isinstance(o, np.ndarray) else str(o))


def load_run(folder: Path) -> RunData:
    """RunData from a run folder's record (run.mcap or its segments, listed by metadata.yaml)."""
    from .reader import read_record
    return read_record(Path(folder))
