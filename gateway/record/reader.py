"""Reading a run record back into RunData (for a report made again, e.g. after a crash and repair).

The per-cycle topics have one fixed CDR layout per run (see layout.py), so their payloads are decoded
as numpy blocks at once; the sparse topics (seam frames, moves, diagnostics, truth) go through rosbags'
deserializer.
"""
from __future__ import annotations

import json
from collections import defaultdict
from pathlib import Path

import numpy as np
import yaml
from mcap.exceptions import McapError
from mcap.reader import make_reader

from .errors import RecordError
from .layout import CycleLayout
from .messages import CYCLE_TOPICS, MOVE_INFO, TOPICS, typestore
from .rundata import RunData


def record_files(folder: Path) -> list[Path]:
    """The MCAP files of a run folder, in order (metadata.yaml's list, else run.mcap or run_*.mcap)."""
    folder = Path(folder)
    if folder.is_file():
        return [folder]
    meta = folder / "metadata.yaml"
    if meta.exists():
        try:
            info = yaml.safe_load(meta.read_text())["rosbag2_bagfile_information"]
            return [folder / p for p in info["relative_file_paths"]]
        except (yaml.YAMLError, KeyError, TypeError) as err:
            raise RecordError(f"{meta}: not a rosbag2 metadata file ({err})") from None
    files = [folder / "run.mcap"] if (folder / "run.mcap").exists() else sorted(folder.glob("run_*.mcap"))
    if not files:
        raise RecordError(f"{folder}: no run record (run.mcap) in it")
    return files


def _messages(files: list[Path]):
    """(topic, log_time, data) of every message, per topic in file order."""
    out: dict[str, list] = defaultdict(list)
    meta = None
    boot = None
    for path in files:
        try:
            with path.open("rb") as f:
                reader = make_reader(f)
                for md in reader.iter_metadata():
                    if md.name == "hil_run" and meta is None:
                        meta = json.loads(md.metadata["meta"])
                    elif md.name == "hil_boot":
                        boot = int(md.metadata["frames"])
                for _, channel, message in reader.iter_messages(log_time_order=False):
                    out[channel.topic].append((message.log_time, message.data))
        except (McapError, OSError, ValueError, KeyError, EOFError) as err:
            raise RecordError(f"{path}: cannot read the run record: {err} (cut by a crash? `hil log repair`)") from None
    if meta is None:
        raise RecordError(f"{files[0]}: no hil_run metadata: not a record written by the hil recorder")
    meta["_boot_frames"] = boot
    return meta, out


def read_record(folder: Path) -> RunData:
    files = record_files(folder)
    meta, msgs = _messages(files)
    boot = meta.pop("_boot_frames")
    n = len(meta["joint_names"])
    epoch = int(meta.get("epoch_ns", 0))
    cycles = _cycles(msgs, meta, n, epoch, files[0])
    ts = typestore()
    seam = _seam(msgs.get("/seam/frames", []), ts, epoch)
    moves = [_move(ts.deserialize_cdr(d, MOVE_INFO), epoch) for _, d in sorted(msgs.get("/run/moves", []))]
    events = []
    for lt, d in sorted(msgs.get("/diagnostics", [])):
        m = ts.deserialize_cdr(d, TOPICS["/diagnostics"])
        for st in m.status:
            if st.name == "hil run":
                events.append({"t": (lt - epoch) / 1e9, "level": {0: "info", 1: "warn", 2: "error"}.get(st.level, "warn"),
                               "text": st.message})
    truth = None
    if msgs.get("/seam/truth"):
        path = ts.deserialize_cdr(msgs["/seam/truth"][-1][1], TOPICS["/seam/truth"])
        world = np.array([[p.pose.position.x, p.pose.position.y, p.pose.position.z] for p in path.poses])
        truth = {"world": world, "t": None, "lateral": None, "height": None}
    if msgs.get("/seam/truth_frames"):
        tf = _seam(msgs["/seam/truth_frames"], ts, epoch)
        truth = truth or {"world": None}
        truth.update(t=tf["t_capture"], lateral=tf["lateral"], height=tf["height"])
    return RunData(meta=meta, cycles=cycles, seam=seam, truth=truth, moves=moves, events=events,
                   log={"files": [p.name for p in files], "from_record": True, "boot_frames": boot})


def _cycles(msgs, meta, n, epoch, where) -> dict:
    counts = {topic: len(msgs.get(topic, [])) for topic in CYCLE_TOPICS}
    k = min(counts.values())
    cmd = msgs.get("/joint_command", [])
    size = len(cmd[0][1]) if cmd else 0
    channels = {topic: i for i, topic in enumerate(TOPICS)}
    layout = None
    for has_qd in (False, True):
        for has_tau in (False, True):
            cand = CycleLayout(channels, meta["joint_names"], meta["nodes"], world_frame=meta.get("world_frame", "world"),
                               has_qd_cmd=has_qd, has_tau_cmd=has_tau)
            off = cand.record_offsets
            body = off["/tcp/actual"] - off["/joint_command"] - 31
            if body == size:
                layout = cand
    if k and layout is None:
        raise RecordError(f"{where}: /joint_command messages of {size} bytes: not the layout this recorder writes")
    out: dict[str, np.ndarray] = {}

    def block(topic, names_types):
        rows = sorted(msgs.get(topic, []))[:k]
        if not rows:
            return {}
        raw = b"".join(d for _, d in rows)
        off = layout.record_offsets
        fields = {}
        prefix = topic + "."
        for name, code_shape, offset in zip(layout.dtype.names, [layout.dtype.fields[x][0] for x in layout.dtype.names],
                                            [layout.dtype.fields[x][1] for x in layout.dtype.names]):
            if name.startswith(prefix) and name[len(prefix):] in names_types:
                fields[name[len(prefix):]] = (code_shape, offset - off[topic] - 31)
        size_t = len(rows[0][1])
        dt = np.dtype({"names": list(fields), "formats": [f[0] for f in fields.values()],
                       "offsets": [f[1] for f in fields.values()], "itemsize": size_t})
        arr = np.frombuffer(raw, dtype=dt, count=len(rows))
        res = {key: np.array(arr[key]) for key in fields}
        res["_log"] = np.array([lt for lt, _ in rows], dtype=np.int64)
        return res

    js = block("/joint_states", {"position", "velocity", "effort"})
    jc = block("/joint_command", {"position", "velocity", "effort"})
    ta = block("/tcp/actual", {"position", "orientation"})
    tc = block("/tcp/command", {"position", "orientation"})
    co = block("/seam/correction", {"vector"})
    ds = block("/drives/status", {"statusword", "mode", "following_error", "error_code"})
    ci = block("/run/cycle", {"move", "kind", "segment", "arc_on", "path_distance", "late_frames", "compute_time",
                              "wall_time", "frames", "bus_bits", "bus_bits_worst"})
    if not k:
        z = np.zeros((0, n))
        return {"t": np.zeros(0), "wall": np.zeros(0), "q_cmd": z, "q_act": z, "qd_act": z, "tau_act": z,
                "following_error": z, "statusword": z.astype(np.uint16), "mode": z.astype(np.int8),
                "error_code": z.astype(np.uint16), "p_cmd": np.zeros((0, 3)), "R_cmd": np.zeros((0, 3, 3)),
                "p_act": np.zeros((0, 3)), "R_act": np.zeros((0, 3, 3)), "correction": np.zeros((0, 3)),
                "move": np.zeros(0, np.int32), "kind": np.zeros(0, np.uint8), "segment": np.zeros(0, np.uint8),
                "arc_on": np.zeros(0, np.uint8), "path_distance": np.zeros(0), "late_frames": np.zeros(0, np.uint32),
                "compute_time": np.zeros(0), "frames": np.zeros(0, np.uint32), "bus_bits": np.zeros(0, np.uint32),
                "bus_bits_worst": np.zeros(0, np.uint32)}
    out["t"] = (js["_log"] - epoch) / 1e9
    out["wall"] = ci["wall_time"]
    out["q_act"], out["qd_act"], out["tau_act"] = js["position"], js["velocity"], js["effort"]
    out["q_cmd"] = jc["position"]
    if "velocity" in jc:
        out["qd_cmd"] = jc["velocity"]
    if "effort" in jc:
        out["tau_cmd"] = jc["effort"]
    out["p_act"], out["R_act"] = ta["position"], _matrices(ta["orientation"])
    out["p_cmd"], out["R_cmd"] = tc["position"], _matrices(tc["orientation"])
    out["correction"] = co["vector"]
    for key in ("statusword", "mode", "following_error", "error_code"):
        out[key] = ds[key]
    for key in ("move", "kind", "segment", "arc_on", "path_distance", "late_frames", "compute_time", "frames",
                "bus_bits", "bus_bits_worst"):
        out[key] = ci[key]
    return out


def _matrices(q: np.ndarray) -> np.ndarray:
    """(N, 4) quaternions (x, y, z, w) → (N, 3, 3) rotation matrices."""
    x, y, z, w = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    R = np.empty((len(q), 3, 3))
    R[:, 0, 0] = 1 - 2 * (y * y + z * z)
    R[:, 0, 1] = 2 * (x * y - z * w)
    R[:, 0, 2] = 2 * (x * z + y * w)
    R[:, 1, 0] = 2 * (x * y + z * w)
    R[:, 1, 1] = 1 - 2 * (x * x + z * z)
    R[:, 1, 2] = 2 * (y * z - x * w)
    R[:, 2, 0] = 2 * (x * z - y * w)
    R[:, 2, 1] = 2 * (y * z + x * w)
    R[:, 2, 2] = 1 - 2 * (x * x + y * y)
    return R


def _seam(rows, ts, epoch) -> dict:
    rows = sorted(rows)
    keys = ("t", "t_capture", "seq", "lateral", "height", "quality", "valid", "joint_type", "gap")
    out = {k: [] for k in keys}
    for lt, d in rows:
        m = ts.deserialize_cdr(d, TOPICS["/seam/frames"])
        stamp = m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec
        for k, v in zip(keys, ((lt - epoch) / 1e9, (stamp - epoch) / 1e9, m.seq, m.lateral, m.height, m.quality,
                               m.valid, m.joint_type, m.gap)):
            out[k].append(v)
    types = {"seq": np.uint32, "valid": np.uint8, "joint_type": np.uint8, "quality": np.float32, "gap": np.float32}
    return {k: np.array(v, dtype=types.get(k, np.float64)) for k, v in out.items()}


def _move(m, epoch) -> dict:
    def t(stamp):
        return (stamp.sec * 1_000_000_000 + stamp.nanosec - epoch) / 1e9

    def pose(p):
        return {"xyz": [p.position.x, p.position.y, p.position.z],
                "quaternion_xyzw": [p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w]}
    return {"index": int(m.index), "kind": m.kind, "line": None if m.line < 0 else int(m.line),
            "t_start": t(m.start_time), "t_end": t(m.end_time), "start": pose(m.start), "end": pose(m.end),
            "length": m.length, "angle": m.angle, "binding": m.binding, "velocity": m.velocity, "sync": m.sync,
            "max_line_deviation": m.max_line_deviation}
