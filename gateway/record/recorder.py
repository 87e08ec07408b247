"""RunRecorder: the run folder written while the rig runs (DESIGN.md §4).

    rec = RunRecorder(Path("runs/r1"), robot=robot, nodes=range(1, 7), channel="can0", bitrate=1_000_000)
    ...each frame the master sends or receives:  rec.can_frame(msg, rx)
    ...after boot-up, before the first SYNC:     rec.boot_done()
    ...each cycle:                               rec.cycle(CycleSample(...))
    ...as they come:  rec.seam_frame(t, frame), rec.move(record), rec.event(t, text)
    folder = rec.close({"stop_reason": None, ...})   # records completed, report written

What is written as the run goes: ``can.log`` (candump -l, flushed every ``flush_seconds`` of run time) and
``run.mcap`` (ROS 2 profile; one chunk every ``chunk_seconds`` of run time, flushed when written; or rolling
segments ``run_000.mcap``, ``run_001.mcap`` … with ``segment_seconds``, each closed with its summary). A
SIGKILL loses at most the last ``flush_seconds`` of the log and the last chunk of the record; ``repair``
gives the cut MCAP its summary back. At close: the MCAP summary, ``metadata.yaml`` (so the folder is a
rosbag2 bag: ``AnyReader([folder])``, ``ros2 bag info``), then ``report.json``, ``report.md``,
``report.html`` and the plots.

In memory each cycle is one row of preallocated numpy columns (about 0.65 kB with 6 joints); the MCAP
blocks and the report are computed from those same columns. RUN_FOLDER.md describes every file.
"""
from __future__ import annotations

import math
import time
from collections.abc import Sequence
from pathlib import Path
from types import SimpleNamespace

import can
import numpy as np

import robots

from . import bagmeta
from .canlog import CanLog
from .columns import Columns
from .errors import RecordError
from .layout import CycleLayout, SeamLayout, cia402_state
from .mcap_writer import McapWriter, message_record
from .messages import (
    CYCLE_TOPICS, DIAGNOSTIC_ARRAY, KINDS, MOVE_INFO, OTHER, PATH, SEGMENTS, STATE_FAULT, STATE_FAULT_REACTION,
    STATE_NAMES, TOPICS, schema_text, typestore,
)
from .rundata import RunData, meta_json, move_dict
from .sample import CycleSample

RUN_FILES = ("can.log", "run.mcap", "metadata.yaml", "report.json")
ROWS_PER_BLOCK = 16384           # cycles per column block (~10 MB with 6 joints)
LEVELS = {"ok": 0, "info": 0, "warn": 1, "warning": 1, "error": 2, "fault": 2, "stale": 3}


_WARM_MOVE = SimpleNamespace(index=0, kind="", line=None, t_start=0.0, t_end=0.0, start=robots.Pose.identity(),
                             end=robots.Pose.identity())


def _cycle_spec(n: int) -> dict:
    f8n, u2n = ("<f8", (n,)), ("<u2", (n,))
    return {
        "t": ("<f8", ()), "wall": ("<f8", ()),
        "q_cmd": f8n, "q_act": f8n, "qd_act": f8n, "tau_act": f8n, "following_error": f8n,
        "qd_cmd": f8n, "tau_cmd": f8n,
        "statusword": u2n, "mode": ("i1", (n,)), "error_code": u2n,
        "p_cmd": ("<f8", (3,)), "R_cmd": ("<f8", (3, 3)), "p_act": ("<f8", (3,)), "R_act": ("<f8", (3, 3)),
        "correction": ("<f8", (3,)),
        "move": ("<i4", ()), "kind": ("u1", ()), "segment": ("u1", ()), "arc_on": ("u1", ()),
        "path_distance": ("<f8", ()), "late_frames": ("<u4", ()), "compute_time": ("<f8", ()),
        "frames": ("<u4", ()), "bus_bits": ("<u4", ()), "bus_bits_worst": ("<u4", ()),
    }


SEAM_SPEC = {
    "t": ("<f8", ()), "t_capture": ("<f8", ()), "seq": ("<u4", ()), "lateral": ("<f8", ()),
    "height": ("<f8", ()), "quality": ("<f4", ()), "valid": ("u1", ()), "joint_type": ("u1", ()),
    "gap": ("<f4", ()),
}


def _positive(name: str, value, allow_none: bool = False) -> float | None:
    if value is None and allow_none:
        return None
    try:
        v = float(value)
    except (TypeError, ValueError):
        v = math.nan
    if not (v > 0.0 and math.isfinite(v)):
        raise RecordError(f"recorder option {name}={value!r}: needs a positive number of seconds")
    return v


class RunRecorder:
    """Writes one run folder. Not thread-safe: call it from the rig's cycle thread only."""

    def __init__(self, out_dir: Path, *, robot, nodes: Sequence[int], channel: str = "can0",
                 segment_seconds: float | None = None, bitrate: int | None = None, epoch: float | None = None,
                 flush_seconds: float = 0.01, chunk_seconds: float = 0.1, compression: str = "zstd",
                 world_frame: str = "world", sensor_frame: str = "seam_sensor", diagnostics_period: float = 1.0,
                 report: bool = True, plots: bool = True) -> None:
        self.robot = robots.load(robot) if isinstance(robot, str) else robot
        if not isinstance(self.robot, robots.Robot):
            raise RecordError(f"recorder robot {robot!r}: expected a robots.Robot or a robot name")
        self.joint_names = tuple(self.robot.joint_names)
        self.n = len(self.joint_names)
        try:
            self.nodes = tuple(int(x) for x in nodes)
        except (TypeError, ValueError):
            raise RecordError(f"recorder nodes {nodes!r}: expected node ids 1..127, one per joint") from None
        if len(self.nodes) != self.n or not all(1 <= x <= 127 for x in self.nodes):
            raise RecordError(f"recorder nodes {self.nodes}: expected {self.n} node ids in 1..127, one per joint "
                              f"of {self.robot.name}")
        self.chunk_seconds = _positive("chunk_seconds", chunk_seconds)
        self.segment_seconds = _positive("segment_seconds", segment_seconds, allow_none=True)
        self.diagnostics_period = _positive("diagnostics_period", diagnostics_period)
        if bitrate is not None and not (isinstance(bitrate, int) and bitrate > 0):
            raise RecordError(f"recorder bitrate {bitrate!r}: expected a positive integer (bit/s) or None")
        self.bitrate = bitrate
        if epoch is not None and not (isinstance(epoch, (int, float)) and math.isfinite(epoch) and epoch >= 0):
            raise RecordError(f"recorder epoch {epoch!r}: expected seconds since 1970 (≥ 0) or None")
        self.world_frame, self.sensor_frame = world_frame, sensor_frame
        self.report, self.plots = report, plots

        self.folder = Path(out_dir)
        self._make_folder()
        # epoch None: fixed (whole seconds, after the boot-up's wall-clock stamps) by the first thing that
        # needs it: a run-clock frame, the first cycle, an event
        self.canlog = CanLog(self.folder / "can.log", channel=channel,
                             epoch_us=None if epoch is None else int(round(float(epoch) * 1e6)),
                             flush_seconds=flush_seconds)
        self.can_frame = self.canlog.frame
        self.can_frames = self.canlog.frames_of
        self.compression = compression
        self._files: list[Path] = []
        self._mcap: McapWriter | None = None
        self._channels: dict[str, int] = {}
        self.meta = self._meta(channel)
        self._open_segment()

        self._c = Columns(_cycle_spec(self.n), block=ROWS_PER_BLOCK)
        self._f = Columns(SEAM_SPEC, block=max(ROWS_PER_BLOCK // 4, 16))
        self._layout: CycleLayout | None = None
        self._seam_layout = SeamLayout(self._channels["/seam/frames"], sensor_frame)
        self._truth_layout = SeamLayout(self._channels["/seam/truth_frames"], sensor_frame)
        self._has_qd = self._has_tau = self._has_code = False
        self._t_last = -math.inf
        self._chunk_row = 0                 # first cycle row not yet in a chunk
        self._chunk_frame = 0               # first seam frame not yet in a chunk
        self._chunk_due = -math.inf
        self._segment_due = math.inf
        self._seq: dict[str, int] = {topic: 0 for topic in TOPICS}
        # (run time, topic, make(log ns) → CDR) waiting for the chunk that covers their time
        self._sparse: list[tuple] = []
        self._diag_last = None
        self._diag_due = -math.inf
        self._wall0 = None
        self._boot = None                    # frames, bits, worst-case bits before the cycles (boot_done)
        self.moves: list[dict] = []
        self.events: list[dict] = []
        self.truth: dict | None = None
        self._truth_frames: dict | None = None
        self._truth_next = 0
        self.closed = False
        self.report_path: Path | None = None
        # rosbags generates each type's serializer on first use (~10 ms): do it now, not in the cycle loop
        self._diag_cdr(0, [(0, "", "", "", [("", "")])])
        self._move_cdr(move_dict(_WARM_MOVE), 0)

    # --- set-up ---------------------------------------------------------------------------------------------
    def _make_folder(self) -> None:
        f = self.folder
        if f.exists():
            if not f.is_dir():
                raise RecordError(f"{f}: exists and is not a folder; a run is written to a new folder")
            taken = [name for name in RUN_FILES if (f / name).exists()] + [p.name for p in f.glob("run_*.mcap")]
            if taken:
                raise RecordError(f"{f}: holds a run already ({taken[0]}); choose a new folder")
        else:
            try:
                f.mkdir(parents=True)
            except OSError as err:
                raise RecordError(f"{f}: cannot create the run folder: {err.strerror}") from None

    def _meta(self, channel: str) -> dict:
        drives = getattr(self.robot, "drives", ()) or ()
        return {
            "robot": self.robot.name, "joint_names": list(self.joint_names), "nodes": list(self.nodes),
            "channel": channel, "bitrate": self.bitrate, "epoch_ns": None,
            "world_frame": self.world_frame, "sensor_frame": self.sensor_frame,
            "gear_ratio": [float(d.gear_ratio) for d in drives] or None,
            "rated_torque_motor": [float(d.motor.rated_torque) for d in drives] or None,
            "tau_max": [float(x) for x in self.robot.tau_max],
            "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        }

    def _segment_name(self) -> str:
        return "run.mcap" if self.segment_seconds is None else f"run_{len(self._files):03d}.mcap"

    def _open_segment(self) -> None:
        path = self.folder / self._segment_name()
        try:
            mc = McapWriter(path, compression=self.compression)
        except (OSError, ValueError) as err:
            raise RecordError(f"{path}: cannot create the run record: {getattr(err, 'strerror', None) or err}") from None
        schemas: dict[str, int] = {}
        for topic, msgtype in TOPICS.items():
            if msgtype not in schemas:
                schemas[msgtype] = mc.add_schema(msgtype, "ros2msg", schema_text(msgtype))
            self._channels[topic] = mc.add_channel(topic, schemas[msgtype])
        self._mcap = mc
        self._meta_written = False
        self._files.append(path)

    @property
    def epoch_ns(self) -> int:
        """What is added to run-clock times in both records (ns since 1970)."""
        return self.canlog.fix_epoch() * 1000

    def _write_meta(self) -> None:
        # once the epoch is known: the run's description for readers of this segment
        if not self._meta_written:
            self.meta["epoch_ns"] = self.epoch_ns
            self._mcap.add_metadata("hil_run", {"meta": meta_json(self.meta), "segment": str(len(self._files) - 1)})
            self._meta_written = True

    def _start(self, t: float, has_qd: bool, has_tau: bool, has_code: bool) -> None:
        """The first cycle (at run time t) fixes which optional columns every cycle gives."""
        self._has_qd, self._has_tau, self._has_code = has_qd, has_tau, has_code
        self._layout = CycleLayout(self._channels, self.joint_names, self.nodes, world_frame=self.world_frame,
                                   has_qd_cmd=self._has_qd, has_tau_cmd=self._has_tau)
        self._chunk_due = t + self.chunk_seconds
        if self.segment_seconds is not None:
            self._segment_due = t + self.segment_seconds
        self._wall0 = time.perf_counter()

    # --- what the rig asks of a recorder in this process or in a writer process (writer_process.py) -------------
    #: the caller gives tcp_act in every sample (RecorderProcess computes it in its writer)
    computes_tcp_act = False

    def wait_ready(self) -> None:
        """Opened in the constructor: nothing to wait for (RecorderProcess opens its record in the writer)."""

    def spare(self) -> None:
        """Nothing is left for later here (RecorderProcess packs a cycle's sample when the rig has time)."""

    # --- the tap ---------------------------------------------------------------------------------------------
    def can_frame(self, msg: can.Message, rx: bool) -> None:
        """A frame the master sent (rx=False) or received (rx=True), stamped on the run's clock.

        (Replaced per instance by the CAN log's own ``frame``: the tap is one call per frame.)"""
        self.canlog.frame(msg, rx)

    def can_frames(self, msgs, rx: bool) -> None:
        """``can_frame`` of each of a list of frames, in order (the master's tap_many).

        (Replaced per instance by the CAN log's ``frames_of``.)"""
        self.canlog.frames_of(msgs, rx)

    def boot_done(self) -> None:
        """Call once after boot-up (NMT, SDO configuration) and before the first SYNC: the frames so far are
        flushed to can.log and counted as boot traffic rather than as the first cycle's bus use."""
        frames, bits, worst = self.canlog.take_cycle_counts()
        b = self._boot or (0, 0, 0)
        self._boot = (b[0] + frames, b[1] + bits, b[2] + worst)
        self.canlog.flush()
        self._mcap.add_metadata("hil_boot", {"frames": self._boot[0], "bits": self._boot[1],
                                             "bits_worst": self._boot[2]})

    # --- per cycle -------------------------------------------------------------------------------------------
    def cycle(self, s: CycleSample) -> None:
        if self.closed:
            raise RecordError("recorder: cycle() after close()")
        t = s.t
        if not t > self._t_last:
            raise RecordError(f"cycle sample at t={t!r} s: not after the previous cycle at t={self._t_last!r} s")
        if self._layout is None:
            self._start(t, s.qd_cmd is not None, s.tau_cmd is not None, s.error_code is not None)
        c = self._c
        k = c.next_row()
        try:
            c.t[k] = t
            c.wall[k] = time.perf_counter() - self._wall0
            c.q_cmd[k] = s.q_cmd
            c.q_act[k] = s.q_act
            c.qd_act[k] = s.qd_act
            c.tau_act[k] = s.tau_act
            c.following_error[k] = s.following_error
            c.statusword[k] = s.statusword
            c.mode[k] = s.mode
            if self._has_qd:
                c.qd_cmd[k] = s.qd_cmd
            if self._has_tau:
                c.tau_cmd[k] = s.tau_cmd
            if self._has_code:
                c.error_code[k] = s.error_code
            c.p_cmd[k] = s.tcp_cmd.p
            c.R_cmd[k] = s.tcp_cmd.R
            c.p_act[k] = s.tcp_act.p
            c.R_act[k] = s.tcp_act.R
            if s.correction is not None:
                c.correction[k] = s.correction
            c.move[k] = -1 if s.move is None else s.move
            c.kind[k] = KINDS.get(s.kind, OTHER)
            c.segment[k] = SEGMENTS.get(s.segment, OTHER)
            c.arc_on[k] = s.arc_on
            c.path_distance[k] = s.path_distance
            c.late_frames[k] = s.late_frames
            c.compute_time[k] = s.compute_time
        except (TypeError, ValueError, AttributeError, OverflowError) as err:
            raise RecordError(f"cycle sample at t={t} s: {err}") from None
        if (s.qd_cmd is not None) != self._has_qd or (s.tau_cmd is not None) != self._has_tau \
                or (s.error_code is not None) != self._has_code:
            raise RecordError(f"cycle sample at t={t} s: qd_cmd, tau_cmd and error_code must be given in every "
                              "cycle or in none (as in the first cycle)")
        frames, bits, worst = self.canlog.take_cycle_counts()
        c.frames[k] = frames
        c.bus_bits[k] = bits if s.bus_bits is None else s.bus_bits
        c.bus_bits_worst[k] = worst
        c.commit()
        self._cycles_in(t)

    def _cycles_in(self, t: float) -> None:
        """The record's cycles are in up to run time t: the CAN log flushed, a chunk or segment written when due."""
        self._t_last = t
        self.canlog.mark(t)
        if t >= self._chunk_due:
            self._write_chunk()
            self._chunk_due = t + self.chunk_seconds
        if t >= self._segment_due:
            self._roll_segment()
            self._segment_due = t + self.segment_seconds

    def add_cycles(self, cols: dict, counts) -> None:
        """Several cycles at once, as ``cycle`` of each in order (a writer process's batch): ``cols`` maps column
        names (those of ``cycle``'s sample, tcp_cmd/tcp_act as p_/R_ arrays) to arrays of K rows, ``counts``
        is (K, 3): each cycle's logged (frames, bits, worst-case bits). A record's first block, as its first
        ``cycle`` would, fixes which optional columns every cycle gives. The chunk or segment that falls due in
        the block is written after the block."""
        if self.closed:
            raise RecordError("recorder: add_cycles() after close()")
        t = cols["t"]
        K = len(t)
        if K == 0:
            return
        if self._layout is None:
            self._start(float(t[0]), "qd_cmd" in cols, "tau_cmd" in cols, "error_code" in cols)
        if not (t[0] > self._t_last and (K == 1 or bool(np.all(np.diff(t) > 0)))):
            bad = int(np.argmax(np.diff(np.concatenate([[self._t_last], t])) <= 0))
            before = self._t_last if bad == 0 else float(t[bad - 1])
            raise RecordError(f"cycle sample at t={float(t[bad])!r} s: not after the previous cycle at "
                              f"t={before!r} s")
        for name, has in (("qd_cmd", self._has_qd), ("tau_cmd", self._has_tau), ("error_code", self._has_code)):
            if (name in cols) != has:
                raise RecordError(f"cycle sample at t={float(t[0])} s: qd_cmd, tau_cmd and error_code must be "
                                  "given in every cycle or in none (as in the first cycle)")
        c = self._c
        wall = time.perf_counter() - self._wall0
        done = 0
        while done < K:                          # a block of rows at a time: Columns grows by whole blocks
            k = c.next_row()
            m = min(K - done, c.block - k)
            rows = slice(done, done + m)
            try:
                for name, values in cols.items():
                    getattr(c, name)[k:k + m] = values[rows]
                c.wall[k:k + m] = wall
                c.frames[k:k + m] = counts[rows, 0]
                c.bus_bits[k:k + m] = counts[rows, 1]
                c.bus_bits_worst[k:k + m] = counts[rows, 2]
            except (TypeError, ValueError) as err:
                raise RecordError(f"cycle sample at t={float(t[done])} s: {err}") from None
            c.n += m
            done += m
        self._cycles_in(float(t[-1]))

    # --- sparse inputs ---------------------------------------------------------------------------------------
    def seam_frame(self, t: float, frame) -> None:
        """A decoded seam frame received at run time t (s); frame: SeamSample or anything with its fields
        (the capture time as ``t_capture``, ``capture_time`` or ``stamp``, in s on the run clock)."""
        f = self._f
        try:
            tc = next(getattr(frame, a) for a in ("t_capture", "capture_time", "stamp") if hasattr(frame, a))
        except StopIteration:
            raise RecordError(f"seam frame at t={t} s: no capture time (t_capture) in {frame!r}") from None
        k = f.next_row()
        try:
            f.t[k] = t
            f.t_capture[k] = tc
            f.seq[k] = frame.seq
            f.lateral[k] = frame.lateral
            f.height[k] = frame.height
            f.quality[k] = frame.quality
            f.valid[k] = bool(frame.valid)
            f.joint_type[k] = int(getattr(frame, "joint_type", 0))
            f.gap[k] = float(getattr(frame, "gap", 0.0))
        except (AttributeError, TypeError, ValueError, OverflowError) as err:
            raise RecordError(f"seam frame at t={t} s: {err}") from None
        f.commit()

    def seam_truth(self, world=None, *, t=None, lateral=None, height=None) -> None:
        """Ground truth for the report: the true seam in the world (N×3 points in travel order, m), and where
        known the true deviation per frame (t: capture times on the run clock, lateral/height in m).
        A gateway.recordings SeamTruth is taken as it is (its stamps are read as run-clock capture times)."""
        if hasattr(world, "stamp_ns") and hasattr(world, "world"):
            tr = world
            world, t, lateral, height = tr.world, np.asarray(tr.stamp_ns) * 1e-9, tr.lateral, tr.height
        truth: dict = {"world": None, "t": None, "lateral": None, "height": None}
        if world is not None:
            w = np.asarray(world, dtype=float)
            if w.ndim != 2 or w.shape[1] != 3 or len(w) < 2 or not np.isfinite(w).all():
                raise RecordError(f"seam truth: world points need shape (N ≥ 2, 3) and finite values, got {w.shape}")
            truth["world"] = w.copy()
        if t is not None:
            tt = np.asarray(t, dtype=float).reshape(-1)
            for name, v in (("lateral", lateral), ("height", height)):
                if v is None or np.asarray(v).shape != tt.shape:
                    raise RecordError(f"seam truth: {name} needs one value per truth time ({len(tt)})")
            truth.update(t=tt, lateral=np.asarray(lateral, float).copy(), height=np.asarray(height, float).copy())
        if truth["world"] is None and truth["t"] is None:
            raise RecordError("seam truth: give the world points, or times with lateral and height")
        self.truth = truth
        if truth["world"] is not None:
            world = truth["world"]
            self._sparse.append((self._t_now(), "/seam/truth", lambda ns: self._path_cdr(world, ns)))
        if truth["t"] is not None and len(truth["t"]):
            order = np.argsort(truth["t"], kind="stable")
            self._truth_frames = {key: truth[key][order] for key in ("t", "lateral", "height")}
            self._truth_next = 0

    def move(self, record) -> None:
        """A gateway.motion MoveRecord, as each move ends."""
        d = move_dict(record)
        self.moves.append(d)
        t_end = d["t_end"] if math.isfinite(d["t_end"]) else self._t_now()
        self._sparse.append((t_end, "/run/moves", lambda ns: self._move_cdr(d, self.epoch_ns)))

    def event(self, t: float, text: str, level: str = "warn") -> None:
        """A fault, EMCY, stop or warning at run time t; level: info, warn or error."""
        lv = LEVELS.get(str(level).lower())
        if lv is None:
            raise RecordError(f"event level {level!r}: expected info, warn or error")
        self.events.append({"t": float(t), "level": str(level).lower(), "text": str(text)})
        entry = [(lv, "hil run", str(text), "controller", [])]
        self._sparse.append((float(t), "/diagnostics", lambda ns: self._diag_cdr(ns, entry)))

    # --- chunks ----------------------------------------------------------------------------------------------
    def _ns(self, t: float) -> int:
        return self.epoch_ns + int(round(t * 1e9)) if math.isfinite(t) else self.epoch_ns

    def _t_now(self) -> float:
        return self._t_last if math.isfinite(self._t_last) else 0.0

    def _write_chunk(self, final: bool = False) -> None:
        self._write_meta()
        mc = self._mcap
        k0, k1 = self._chunk_row, self._c.n
        f0, f1 = self._chunk_frame, self._f.n
        c = self._c.slice(k0, k1)            # this chunk's cycles, rows 0..K
        self._diagnose(c)
        if k1 == k0 and f1 == f0 and not self._sparse:
            return
        sparse = []                       # (log ns, topic, record bytes)
        if f1 > f0:
            fl = self._f.slice(f0, f1)
            log = self.epoch_ns + np.round(fl.t * 1e9).astype(np.int64)
            stamp = self.epoch_ns + np.round(fl.t_capture * 1e9).astype(np.int64)
            raw = self._seam_layout.fill(fl, 0, f1 - f0, log, stamp, self._seq["/seam/frames"]).tobytes()
            size = self._seam_layout.size
            sparse += [(int(log[i]), "/seam/frames", raw[i * size:(i + 1) * size]) for i in range(f1 - f0)]
            self._seq["/seam/frames"] += f1 - f0
        # messages stamped later than this chunk's last cycle (truth at future capture times) wait for
        # the chunk that covers their time, so each chunk's time range stays its own
        horizon = math.inf if final else (float(c.t[-1]) if k1 > k0 else -math.inf)
        later = []
        for item in sorted(self._sparse, key=lambda x: x[0]):
            t, topic, make = item
            if t > horizon:
                later.append(item)
                continue
            ns = self._ns(t)
            sparse.append((ns, topic, message_record(self._channels[topic], self._seq[topic], ns, make(ns))))
            self._seq[topic] += 1
        self._sparse = later
        sparse += self._truth_records(horizon)
        sparse.sort(key=lambda x: x[0])

        index: dict[int, tuple[list, list]] = {}
        if k1 > k0:
            log_ns = self.epoch_ns + np.round(c.t * 1e9).astype(np.int64)
            block = self._layout.fill(c, 0, k1 - k0, log_ns, self._seq[CYCLE_TOPICS[0]]).tobytes()
            for topic in CYCLE_TOPICS:
                self._seq[topic] += k1 - k0
        else:
            log_ns = np.zeros(0, np.int64)
            block = b""
        R = self._layout.size if self._layout else 0
        K = k1 - k0
        pos = np.searchsorted(log_ns, np.array([s[0] for s in sparse], np.int64), side="right") if sparse else []
        pieces, prev, shift = [], 0, 0
        inserted = np.zeros(K + 1, dtype=np.int64)
        for (ns, topic, rec), p in zip(sparse, pos):
            p = int(p)
            pieces.append(block[prev * R:p * R])
            cid = self._channels[topic]
            times, offs = index.setdefault(cid, ([], []))
            times.append(ns)
            offs.append(p * R + shift)
            pieces.append(rec)
            shift += len(rec)
            inserted[p] += len(rec)
            prev = p
        pieces.append(block[prev * R:])
        arrays: dict[int, tuple[np.ndarray, np.ndarray]] = {
            cid: (np.array(tm, np.uint64), np.array(of, np.uint64)) for cid, (tm, of) in index.items()}
        if K:
            row_off = np.arange(K, dtype=np.int64) * R + np.cumsum(inserted[:K])
            for topic in CYCLE_TOPICS:
                arrays[self._channels[topic]] = (log_ns.astype(np.uint64),
                                                 (row_off + self._layout.record_offsets[topic]).astype(np.uint64))
        mc.write_chunk(b"".join(pieces), arrays)
        self._chunk_row, self._chunk_frame = k1, f1

    def _truth_records(self, horizon: float) -> list:
        """The true deviations (as SeamFrames at their capture times) up to the horizon, as records."""
        tf = self._truth_frames
        if tf is None:
            return []
        i0 = self._truth_next
        i1 = int(np.searchsorted(tf["t"], horizon, side="right")) if math.isfinite(horizon) else len(tf["t"])
        if i1 <= i0:
            return []
        m = i1 - i0
        ns = self.epoch_ns + np.round(tf["t"][i0:i1] * 1e9).astype(np.int64)
        cols = SimpleNamespace(seq=np.arange(i0, i1), lateral=tf["lateral"][i0:i1], height=tf["height"][i0:i1],
                               quality=np.ones(m), valid=np.ones(m), joint_type=np.zeros(m), gap=np.zeros(m))
        raw = self._truth_layout.fill(cols, 0, m, ns, ns, self._seq["/seam/truth_frames"]).tobytes()
        size = self._truth_layout.size
        self._seq["/seam/truth_frames"] += m
        self._truth_next = i1
        return [(int(ns[i]), "/seam/truth_frames", raw[i * size:(i + 1) * size]) for i in range(m)]

    def _roll_segment(self) -> None:
        self._write_chunk()
        self._mcap.finish()
        self._open_segment()

    # --- diagnostics (standard DiagnosticArray, for Foxglove's panel) ---------------------------------------
    def _diagnose(self, c) -> None:
        """Drive state changes in a chunk's cycles c, and the full picture every diagnostics_period."""
        if not len(c.t):
            return
        sw = c.statusword
        state = cia402_state(sw)
        mode = c.mode
        code = c.error_code
        key = np.concatenate([state.astype(np.int32), mode.astype(np.int32), code.astype(np.int32)], axis=1)
        prev = self._diag_last if self._diag_last is not None else np.full(key.shape[1], -1, np.int32)
        changed = np.any(key != np.vstack([prev[None], key[:-1]]), axis=1)
        t = c.t
        periodic = np.zeros(len(t), dtype=bool)
        while True:
            i = int(np.searchsorted(t, self._diag_due, side="left"))
            if i >= len(t):
                break
            periodic[i] = True
            self._diag_due = t[i] + self.diagnostics_period
        for i in np.flatnonzero(changed | periodic):
            full = bool(periodic[i])
            before = key[i - 1] if i > 0 else prev
            entries = []
            for j in range(self.n):
                if not full and np.array_equal(key[i, j::self.n], before[j::self.n]):
                    continue
                entries.append(self._drive_entry(j, int(sw[i, j]), int(state[i, j]), int(mode[i, j]),
                                                 int(code[i, j]), float(c.following_error[i, j])))
            self._sparse.append((float(t[i]), "/diagnostics", lambda ns, e=entries: self._diag_cdr(ns, e)))
        self._diag_last = key[-1].copy()

    def _drive_entry(self, j, sw, state, mode, code, ferr):
        name = STATE_NAMES[state] if state < len(STATE_NAMES) else "unknown state"
        level = 2 if state in (STATE_FAULT, STATE_FAULT_REACTION) else (1 if state == 5 else 0)
        text = name + (f", error 0x{code:04X}" if code else "")
        values = [("statusword", f"0x{sw:04X}"), ("mode", str(mode)), ("error_code", f"0x{code:04X}"),
                  ("following_error_rad", f"{ferr:.6g}"), ("joint", self.joint_names[j])]
        return level, f"drive {self.nodes[j]} ({self.joint_names[j]})", text, f"node {self.nodes[j]}", values

    def _diag_cdr(self, ns: int, entries) -> bytes:
        ts = typestore()
        T = ts.types
        sec, nsec = divmod(ns, 1_000_000_000)
        header = T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec), frame_id="")
        KV, DS = T["diagnostic_msgs/msg/KeyValue"], T["diagnostic_msgs/msg/DiagnosticStatus"]
        status = [DS(level=lv, name=name, message=msg, hardware_id=hw, values=[KV(key=k, value=v) for k, v in vals])
                  for lv, name, msg, hw, vals in entries]
        return bytes(ts.serialize_cdr(T[DIAGNOSTIC_ARRAY](header=header, status=status), DIAGNOSTIC_ARRAY))

    def _move_cdr(self, d: dict, epoch_ns: int) -> bytes:
        ts = typestore()
        T = ts.types
        g = "geometry_msgs/msg/"

        def time_msg(t):
            sec, nsec = divmod(epoch_ns + int(round(t * 1e9)) if math.isfinite(t) else epoch_ns, 1_000_000_000)
            return T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec)

        def pose(p):
            xyz, q = (p["xyz"], p["quaternion_xyzw"]) if p else ([math.nan] * 3, [math.nan] * 4)
            return T[g + "Pose"](position=T[g + "Point"](x=xyz[0], y=xyz[1], z=xyz[2]),
                                 orientation=T[g + "Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3]))

        t_end = d["t_end"] if math.isfinite(d["t_end"]) else self._t_now()
        header = T["std_msgs/msg/Header"](stamp=time_msg(t_end), frame_id=self.world_frame)
        msg = T[MOVE_INFO](header=header, index=d["index"], kind=d["kind"],
                           line=-1 if d["line"] is None else d["line"], start_time=time_msg(d["t_start"]),
                           end_time=time_msg(t_end), start=pose(d["start"]), end=pose(d["end"]),
                           length=d["length"], angle=d["angle"], binding=d["binding"], velocity=d["velocity"],
                           sync=d["sync"], max_line_deviation=d["max_line_deviation"])
        return bytes(ts.serialize_cdr(msg, MOVE_INFO))

    def _path_cdr(self, world: np.ndarray, ns: int) -> bytes:
        ts = typestore()
        T = ts.types
        g = "geometry_msgs/msg/"
        sec, nsec = divmod(ns, 1_000_000_000)
        header = T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec),
                                          frame_id=self.world_frame)
        q = T[g + "Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0)
        poses = [T[g + "PoseStamped"](header=header, pose=T[g + "Pose"](
            position=T[g + "Point"](x=float(x), y=float(y), z=float(z)), orientation=q)) for x, y, z in world]
        return bytes(ts.serialize_cdr(T[PATH](header=header, poses=poses), PATH))

    # --- the end ---------------------------------------------------------------------------------------------
    @property
    def cycles(self) -> int:
        return self._c.n

    @property
    def files(self) -> list[Path]:
        return list(self._files)

    def run_data(self) -> RunData:
        """The run so far as RunData (views of the columns)."""
        cyc = self._c.view()
        if not self._has_qd:
            cyc.pop("qd_cmd")
        if not self._has_tau:
            cyc.pop("tau_cmd")
        meta = dict(self.meta, epoch_ns=self.epoch_ns, has_error_code=self._has_code)
        log = {"can_frames": self.canlog.frames, "can_clamped": self.canlog.clamped,
               "boot_frames": self._boot[0] if self._boot else None,
               "files": [p.name for p in self._files], "flush_seconds": self.canlog.flush_seconds,
               "chunk_seconds": self.chunk_seconds}
        return RunData(meta=meta, cycles=cyc, seam=self._f.view(), truth=self.truth, moves=list(self.moves),
                       events=list(self.events), log=log)

    def close(self, summary: dict | None = None) -> Path:
        """Finish the records (MCAP summary, metadata.yaml, can.log), then write the report; returns the folder."""
        if self.closed:
            return self.folder
        self.closed = True
        wall = (time.perf_counter() - self._wall0) if self._wall0 is not None else 0.0
        self._write_chunk(final=True)
        self._mcap.finish()
        self.canlog.close()
        bagmeta.write_metadata(self.folder, self._files)
        if self.report:
            from gateway.report import write_report
            data = self.run_data()
            data.log["wall_seconds"] = wall
            self.report_path = write_report(self.folder, data, summary or {}, plots=self.plots)
        return self.folder

    def __enter__(self) -> "RunRecorder":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if not self.closed:
            summary = {"stop_reason": f"aborted: {exc_type.__name__}: {exc}"} if exc_type else {}
            self.close(summary)
