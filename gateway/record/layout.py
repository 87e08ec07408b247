"""The byte layout of one control cycle in the MCAP: seven message records back to back, fixed for a run.

``CycleLayout`` is the model (built once from the joint names, nodes and which optional fields the
run carries); ``fill`` turns rows [i0, i1) of the recorder's columns into one numpy block whose bytes are
those cycles' message records, in time order, ready for a chunk. ``SeamLayout`` does the same for seam
frames, one record per frame.
"""
from __future__ import annotations

import numpy as np

from .cdr import CdrLayout, quaternions, split_ns
from .mcap_writer import MESSAGE_HEADER, OP_MESSAGE
from .messages import CYCLE_TOPICS, STATES, STATE_UNKNOWN


def _record_fields(prefix: str, base: int) -> dict:
    return {"names": [prefix + n for n in ("op", "len", "chan", "seq", "log", "pub")],
            "formats": ["u1", "<u8", "<u2", "<u4", "<u8", "<u8"],
            "offsets": [base, base + 1, base + 9, base + 11, base + 15, base + 23]}


def _joint_state(frame_id: str, names, n_pos: int, n_vel: int, n_eff: int) -> CdrLayout:
    return (CdrLayout().header(frame_id).strings(list(names))
            .array("position", "<f8", n_pos).array("velocity", "<f8", n_vel).array("effort", "<f8", n_eff))


def _pose_stamped(frame_id: str) -> CdrLayout:
    return CdrLayout().header(frame_id).values("position", "<f8", 3).values("orientation", "<f8", 4)


def _vector3_stamped(frame_id: str) -> CdrLayout:
    return CdrLayout().header(frame_id).values("vector", "<f8", 3)


def _drive_status(frame_id: str, n: int) -> CdrLayout:
    return (CdrLayout().header(frame_id).array("node_id", "u1", n).array("statusword", "<u2", n)
            .array("mode", "i1", n).array("state", "u1", n).array("following_error", "<f8", n)
            .array("error_code", "<u2", n))


def _cycle_info(frame_id: str) -> CdrLayout:
    return (CdrLayout().header(frame_id).value("move", "<i4").value("kind", "u1").value("segment", "u1")
            .value("arc_on", "u1").value("path_distance", "<f8").value("late_frames", "<u4")
            .value("compute_time", "<f8").value("wall_time", "<f8").value("frames", "<u4").value("bus_bits", "<u4")
            .value("bus_bits_worst", "<u4"))


def seam_frame_layout(frame_id: str) -> CdrLayout:
    return (CdrLayout().header(frame_id).value("seq", "<u4").value("lateral", "<f8").value("height", "<f8")
            .value("quality", "<f4").value("valid", "u1").value("joint_type", "u1").value("gap", "<f4"))


def _state_table() -> np.ndarray:
    """DriveStatus.STATE_* of every value of the statusword's low 7 bits (all the state masks look at)."""
    low = np.arange(128)
    out = np.full(128, STATE_UNKNOWN, dtype=np.uint8)
    for code, (_, mask, value) in enumerate(STATES):
        out[(low & mask) == value] = code
    return out


_STATE_OF_LOW_BITS = _state_table()
assert all(mask < 128 for _, mask, _ in STATES)


def cia402_state(statusword: np.ndarray) -> np.ndarray:
    """DriveStatus.STATE_* of statuswords (any shape)."""
    sw = np.asarray(statusword, dtype=np.int64)
    return _STATE_OF_LOW_BITS[sw & 0x7F]


class _Block:
    """Fixed-size records stacked in one structured dtype, with a constant template."""

    def __init__(self) -> None:
        self.names, self.formats, self.offsets = [], [], []
        self.template = bytearray()
        self.records: dict[str, int] = {}        # topic → byte offset of its record in a row

    def add(self, key: str, channel: int, cdr: CdrLayout) -> None:
        base = len(self.template)
        self.records[key] = base
        head = _record_fields(key + "|", base)      # record header fields: "topic|seq" ...
        body = cdr.dtype(base + MESSAGE_HEADER, key + ".")
        for spec in (head, body):
            self.names += spec["names"]
            self.formats += spec["formats"]
            self.offsets += spec["offsets"]
        length = MESSAGE_HEADER - 9 + cdr.size
        rec = bytearray(MESSAGE_HEADER)
        rec[0] = OP_MESSAGE
        rec[1:9] = length.to_bytes(8, "little")
        rec[9:11] = channel.to_bytes(2, "little")
        self.template += rec + cdr.buf

    def dtype(self) -> np.dtype:
        return np.dtype({"names": self.names, "formats": self.formats, "offsets": self.offsets,
                         "itemsize": len(self.template)})

    def empty(self, n: int, dtype: np.dtype) -> np.ndarray:
        rows = np.empty(n, dtype=dtype)
        rows.view(np.uint8).reshape(n, dtype.itemsize)[:] = np.frombuffer(bytes(self.template), np.uint8)
        return rows


def _stamp(rows, key: str, log_ns: np.ndarray, seq: np.ndarray, sec: np.ndarray, nsec: np.ndarray) -> None:
    rows[key + "|seq"] = seq
    rows[key + "|log"] = log_ns
    rows[key + "|pub"] = log_ns
    rows[key + ".sec"] = sec
    rows[key + ".nanosec"] = nsec


class CycleLayout:
    """The seven per-cycle records of a run (see messages.CYCLE_TOPICS), fixed by the run's shape."""

    def __init__(self, channels: dict[str, int], joint_names, nodes, *, world_frame: str, has_qd_cmd: bool,
                 has_tau_cmd: bool) -> None:
        n = len(joint_names)
        self.n = n
        self.nodes = np.asarray(nodes, dtype=np.uint8)
        cdrs = {
            "/joint_states": _joint_state("", joint_names, n, n, n),
            "/joint_command": _joint_state("", joint_names, n, n if has_qd_cmd else 0, n if has_tau_cmd else 0),
            "/tcp/actual": _pose_stamped(world_frame),
            "/tcp/command": _pose_stamped(world_frame),
            "/seam/correction": _vector3_stamped(world_frame),
            "/drives/status": _drive_status("", n),
            "/run/cycle": _cycle_info(""),
        }
        self.has_qd_cmd, self.has_tau_cmd = has_qd_cmd, has_tau_cmd
        self._block = _Block()
        for topic in CYCLE_TOPICS:
            self._block.add(topic, channels[topic], cdrs[topic])
        self.dtype = self._block.dtype()
        self.size = self.dtype.itemsize
        self.record_offsets = dict(self._block.records)
        self.channels = {topic: channels[topic] for topic in CYCLE_TOPICS}

    def fill(self, c, i0: int, i1: int, log_ns: np.ndarray, seq0: int) -> np.ndarray:
        """Rows i0..i1 of the columns c as one block of records (every topic has sequence seq0 + k)."""
        rows = self._block.empty(i1 - i0, self.dtype)
        s = slice(i0, i1)
        seq = np.arange(seq0, seq0 + (i1 - i0), dtype=np.uint32)
        sec, nsec = split_ns(log_ns)
        for topic in CYCLE_TOPICS:
            _stamp(rows, topic, log_ns, seq, sec, nsec)
        rows["/joint_states.position"] = c.q_act[s]
        rows["/joint_states.velocity"] = c.qd_act[s]
        rows["/joint_states.effort"] = c.tau_act[s]
        rows["/joint_command.position"] = c.q_cmd[s]
        if self.has_qd_cmd:
            rows["/joint_command.velocity"] = c.qd_cmd[s]
        if self.has_tau_cmd:
            rows["/joint_command.effort"] = c.tau_cmd[s]
        n = i1 - i0
        quat = quaternions(np.concatenate((c.R_act[s], c.R_cmd[s])))     # both in one go: row by row the same
        rows["/tcp/actual.position"] = c.p_act[s]
        rows["/tcp/actual.orientation"] = quat[:n]
        rows["/tcp/command.position"] = c.p_cmd[s]
        rows["/tcp/command.orientation"] = quat[n:]
        rows["/seam/correction.vector"] = c.correction[s]
        rows["/drives/status.node_id"] = self.nodes
        rows["/drives/status.statusword"] = c.statusword[s]
        rows["/drives/status.mode"] = c.mode[s]
        rows["/drives/status.state"] = cia402_state(c.statusword[s])
        rows["/drives/status.following_error"] = c.following_error[s]
        rows["/drives/status.error_code"] = c.error_code[s]
        rows["/run/cycle.move"] = c.move[s]
        rows["/run/cycle.kind"] = c.kind[s]
        rows["/run/cycle.segment"] = c.segment[s]
        rows["/run/cycle.arc_on"] = c.arc_on[s]
        rows["/run/cycle.path_distance"] = c.path_distance[s]
        rows["/run/cycle.late_frames"] = c.late_frames[s]
        rows["/run/cycle.compute_time"] = c.compute_time[s]
        rows["/run/cycle.wall_time"] = c.wall[s]
        rows["/run/cycle.frames"] = c.frames[s]
        rows["/run/cycle.bus_bits"] = c.bus_bits[s]
        rows["/run/cycle.bus_bits_worst"] = c.bus_bits_worst[s]
        return rows


class SeamLayout:
    """One /seam/frames record per frame; header.stamp is the capture time, the log time the arrival."""

    def __init__(self, channel: int, frame_id: str) -> None:
        self._block = _Block()
        self._block.add("f", channel, seam_frame_layout(frame_id))
        self.dtype = self._block.dtype()
        self.size = self.dtype.itemsize

    def fill(self, f, i0: int, i1: int, log_ns: np.ndarray, stamp_ns: np.ndarray, seq0: int) -> np.ndarray:
        rows = self._block.empty(i1 - i0, self.dtype)
        s = slice(i0, i1)
        _stamp(rows, "f", log_ns, np.arange(seq0, seq0 + (i1 - i0), dtype=np.uint32), *split_ns(stamp_ns))
        rows["f.seq"] = f.seq[s]
        rows["f.lateral"] = f.lateral[s]
        rows["f.height"] = f.height[s]
        rows["f.quality"] = f.quality[s]
        rows["f.valid"] = f.valid[s]
        rows["f.joint_type"] = f.joint_type[s]
        rows["f.gap"] = f.gap[s]
        return rows
