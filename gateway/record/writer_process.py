"""The run recorder in a process of its own, so that writing the record uses the machine's second core.

In one process, the record (a can.log line per frame, the MCAP columns and chunks, FK of the actual TCP) costs the
run's thread about as much as the whole motion does. ``RecorderProcess`` has the rig's side of ``RunRecorder``'s
interface and only copies what it is given: a CAN frame is packed with struct, a cycle becomes one row of floats;
every ``batch_cycles`` cycles the batch goes to the writer process through a pipe, pickled. The writer (``python -m
gateway.record.writer_process``) feeds a real ``RunRecorder`` with it, in the same order, so the run folder is the
same as in one process, and computes what was left to it (the actual TCP by FK).

A fault in the writer (a bad sample, a full disk) reaches the run at its next batch as a RecordError with the
writer's one-line reason. When the run's process dies without closing the record (kill -9), the writer sees its
pipe end, closes the record as it is (can.log, run.mcap, metadata, report, stop reason "aborted") and exits;
Ctrl-C is left to the run, which closes the record itself.
"""
from __future__ import annotations

import os
import pickle
import select
import signal
import struct
import subprocess
import sys
import tempfile
from dataclasses import fields
from pathlib import Path

import numpy as np

from robots import Pose

from .errors import RecordError
from .sample import CycleSample, SeamSample

_LEN = struct.Struct("<I")
# a classic data frame as the writer gets it: timestamp, identifier, flags (1 extended, 2 received), dlc, data
_FRAME = struct.Struct("<dIBB8s")
_EXT, _RX = 1, 2
_SEAM_FIELDS = tuple(f.name for f in fields(SeamSample))
# which optional parts a cycle row has, as bits
_QD, _TAU, _CODE, _CORR, _TCP = 1, 2, 4, 8, 16
READY_WAIT = 120.0           # s for the writer to import and open the record; a bound for a hung writer only
CLOSE_WAIT = 600.0           # s to finish the record and write the report
PIPE_SIZE = 1 << 20          # bytes: Linux's limit for an unprivileged process


class RecorderProcess:
    """``RunRecorder(out_dir, robot=..., nodes=..., channel=..., bitrate=...)`` served by a writer process.

    ``robot`` is a robot name (the writer loads it). Use as the rig uses a RunRecorder: ``can_frame``/``can_frames``
    (the master's taps), ``boot_done``, ``cycle`` per cycle, ``seam_frame``, ``seam_truth``, ``move``, ``event``,
    and ``close(summary)``, which returns the folder once the writer has finished it."""

    #: the rig may leave tcp_act out of its samples: the writer computes it from q_act
    computes_tcp_act = True

    def __init__(self, out_dir: Path, *, robot: str, nodes, channel: str = "can0", bitrate: int | None = None,
                 batch_cycles: int = 50):
        self.folder = Path(out_dir)
        self.batch_cycles = int(batch_cycles)
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        self._stderr = tempfile.TemporaryFile()      # a pipe nobody reads while the run goes on would fill up
        self._proc = subprocess.Popen([sys.executable, "-m", "gateway.record.writer_process"],
                                      stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=self._stderr, env=env)
        self._fd = self._proc.stdin.fileno()
        try:                                         # room for a few batches: the run seldom waits for the writer
            import fcntl
            fcntl.fcntl(self._fd, getattr(fcntl, "F_SETPIPE_SZ", 1031), PIPE_SIZE)
        except (ImportError, OSError):
            pass
        self._ops: list = []
        self._frames = bytearray()                   # classic frames since the last other operation, packed
        self._cycles_in_batch = 0
        self._ready = False
        self.closed = False
        self._send([("open", dict(out_dir=str(out_dir), robot=robot, nodes=list(nodes), channel=channel,
                                  bitrate=bitrate))])

    # --- what the master's taps give, packed at once: the master reuses its sent Message objects, and struct is
    # cheaper than pickling a tuple per frame -------------------------------------------------------------------
    def can_frame(self, msg, rx: bool) -> None:
        if msg.is_error_frame or msg.is_remote_frame or msg.is_fd:
            self._op(("x", _message_copy(msg), rx))
        else:
            self._frames += _FRAME.pack(msg.timestamp, msg.arbitration_id, (_RX if rx else 0) |
                                        (_EXT if msg.is_extended_id else 0), msg.dlc, msg.data)

    def can_frames(self, msgs, rx: bool) -> None:
        buf, pack, base = self._frames, _FRAME.pack, _RX if rx else 0
        for m in msgs:
            if m.is_error_frame or m.is_remote_frame or m.is_fd:
                self.can_frame(m, rx)                # _op empties the same buffer in place
            else:
                buf += pack(m.timestamp, m.arbitration_id, base | (_EXT if m.is_extended_id else 0), m.dlc, m.data)

    def _op(self, op) -> None:
        """An operation after the frames so far (which keep their place before it)."""
        if self._frames:
            self._ops.append(("B", bytes(self._frames)))
            self._frames.clear()
        self._ops.append(op)

    # --- per cycle ---------------------------------------------------------------------------------------------
    def cycle(self, s: CycleSample) -> None:
        parts = [s.q_cmd, s.q_act, s.qd_act, s.tau_act, s.statusword, s.mode, s.following_error,
                 s.tcp_cmd.p, s.tcp_cmd.R.ravel()]
        flags = 0
        for value, bit in ((s.qd_cmd, _QD), (s.tau_cmd, _TAU), (s.error_code, _CODE), (s.correction, _CORR)):
            if value is not None:
                parts.append(value)
                flags |= bit
        if s.tcp_act is not None:
            parts.append(s.tcp_act.p)
            parts.append(s.tcp_act.R.ravel())
            flags |= _TCP
        try:
            row = np.concatenate(parts).tobytes()
        except (TypeError, ValueError) as err:
            raise RecordError(f"cycle sample at t={s.t} s: {err}") from None
        self._op(("c", s.t, row, flags, s.move, s.kind, s.segment, s.path_distance, s.arc_on, s.late_frames,
                  s.compute_time, s.bus_bits))
        self._cycles_in_batch += 1
        if self._cycles_in_batch >= self.batch_cycles:
            self._flush()

    # --- sparse inputs -----------------------------------------------------------------------------------------
    def seam_frame(self, t: float, frame) -> None:
        if isinstance(frame, SeamSample):      # as fields: a slotted frozen dataclass pickles only on 3.11+
            self._op(("s", t, tuple(getattr(frame, n) for n in _SEAM_FIELDS)))
        else:
            self._op(("call", "seam_frame", (t, frame), {}))

    def seam_truth(self, world=None, *, t=None, lateral=None, height=None) -> None:
        self._op(("call", "seam_truth", (world,), dict(t=t, lateral=lateral, height=height)))

    def move(self, record) -> None:
        self._op(("call", "move", (record,), {}))

    def event(self, t: float, text: str, level: str = "warn") -> None:
        self._op(("call", "event", (t, text, level), {}))

    def boot_done(self) -> None:
        self._op(("call", "boot_done", (), {}))
        self._flush()

    def wait_ready(self) -> None:
        """Until the writer has opened the record; its refusal (a folder that exists, ...) as a RecordError."""
        if self._ready:
            return
        line = self._line(READY_WAIT)
        if line == "ready":
            self._ready = True
            return
        self._proc.kill()
        self._proc.wait()
        self.closed = True
        raise RecordError(_error_text(line) or self._reason() or
                          f"{self.folder}: the record writer did not start (exit {self._proc.returncode})")

    def close(self, summary: dict | None = None) -> Path:
        """Hand the rest and the summary over; the writer finishes the record and the report, then exits."""
        if self.closed:
            return self.folder
        self.closed = True
        if self._proc.poll() is None:
            try:
                self._op(("close", summary or {}))
                self._send(self._ops)
            except RecordError:
                pass                                   # the writer ended: its reason is read below
            self._ops = []
            self._proc.stdin.close()
        try:
            self._proc.wait(timeout=CLOSE_WAIT)
        except subprocess.TimeoutExpired:
            self._proc.kill()
            self._proc.wait()
            raise RecordError(f"{self.folder}: the record writer did not finish within {CLOSE_WAIT:g} s") from None
        reason = self._reason()
        if reason is not None:
            raise RecordError(reason)
        return self.folder

    # --- the pipe ----------------------------------------------------------------------------------------------
    def _flush(self) -> None:
        ops, self._ops = self._ops, []
        self._cycles_in_batch = 0
        if self._proc.poll() is not None:
            self.closed = True
            raise RecordError(self._reason() or f"{self.folder}: the record writer ended (exit "
                                                 f"{self._proc.returncode})")
        self._send(ops)

    def _send(self, ops: list) -> None:
        data = pickle.dumps(ops, protocol=pickle.HIGHEST_PROTOCOL)
        try:
            os.write(self._fd, _LEN.pack(len(data)))
            view = memoryview(data)
            while view:
                view = view[os.write(self._fd, view):]
        except BrokenPipeError:
            self._proc.wait()
            self.closed = True
            raise RecordError(self._reason() or f"{self.folder}: the record writer ended") from None

    def _line(self, timeout: float) -> str | None:
        ready, _, _ = select.select([self._proc.stdout], [], [], timeout)
        if not ready:
            return None
        return self._proc.stdout.readline().decode(errors="replace").strip() or None

    def _reason(self) -> str | None:
        """The writer's error line, if it ended with one (read after it exited)."""
        for line in self._proc.stdout.read().decode(errors="replace").splitlines():
            text = _error_text(line.strip())
            if text:
                return text
        if self._proc.returncode not in (0, None):
            self._stderr.seek(0)
            err = self._stderr.read().decode(errors="replace").strip().splitlines()
            return f"{self.folder}: the record writer ended with exit {self._proc.returncode}" + \
                (f": {err[-1]}" if err else "")
        return None


def _error_text(line: str | None) -> str | None:
    return line[len("error "):] if line and line.startswith("error ") else None


def _message_copy(msg):
    import can
    return can.Message(timestamp=msg.timestamp, arbitration_id=msg.arbitration_id, is_extended_id=msg.is_extended_id,
                       is_remote_frame=msg.is_remote_frame, is_error_frame=msg.is_error_frame, is_fd=msg.is_fd,
                       bitrate_switch=msg.bitrate_switch, error_state_indicator=msg.error_state_indicator,
                       dlc=msg.dlc, data=bytes(msg.data), check=False)


# ---- the writer's side ---------------------------------------------------------------------------------------
class _Frame:
    """What CanLog reads of a classic data frame."""
    __slots__ = ("timestamp", "arbitration_id", "is_extended_id", "dlc", "data")
    is_error_frame = is_remote_frame = is_fd = False

    def __init__(self, timestamp, arbitration_id, is_extended_id, dlc, data):
        self.timestamp, self.arbitration_id, self.is_extended_id, self.dlc, self.data = \
            timestamp, arbitration_id, is_extended_id, dlc, data


class _Writer:
    """Replays the run's batches on a RunRecorder."""

    def __init__(self, config: dict):
        import robots
        from .recorder import RunRecorder          # the writer's imports, not the run's
        self.robot = robots.load(config["robot"])
        self.kin = self.robot.kinematics()
        self.n = len(config["nodes"])
        self.rec = RunRecorder(Path(config["out_dir"]), robot=self.robot, nodes=config["nodes"],
                               channel=config["channel"], bitrate=config["bitrate"])

    def ops(self, ops: list) -> bool:
        """Apply a batch; True once it held the close."""
        rec = self.rec
        frame, frames = rec.can_frame, rec.can_frames
        for op in ops:
            tag = op[0]
            if tag == "B":                             # classic frames, in order, a run of each direction at a time
                run, rx = [], None
                for ts, ident, flags, dlc, data in _FRAME.iter_unpack(op[1]):
                    is_rx = bool(flags & _RX)
                    if is_rx is not rx and run:
                        frames(run, rx)
                        run = []
                    rx = is_rx
                    run.append(_Frame(ts, ident, bool(flags & _EXT), dlc, data[:dlc]))
                if run:
                    frames(run, rx)
            elif tag == "c":
                rec.cycle(self._sample(op))
            elif tag == "s":
                rec.seam_frame(op[1], SeamSample(*op[2]))
            elif tag == "x":
                frame(op[1], op[2])
            elif tag == "call":
                getattr(rec, op[1])(*op[2], **op[3])
            elif tag == "close":
                rec.close(op[1])
                return True
            else:
                raise RecordError(f"record writer: unknown operation {tag!r}")
        return False

    def _sample(self, op) -> CycleSample:
        _, t, row, flags, move, kind, segment, path_distance, arc_on, late, compute, bus_bits = op
        v = np.frombuffer(row, dtype=float)
        n = self.n
        at = 0

        def take(k):
            nonlocal at
            at += k
            return v[at - k:at]
        q_cmd, q_act, qd_act, tau_act = take(n), take(n), take(n), take(n)
        statusword, mode = take(n).astype(np.int64), take(n).astype(np.int64)
        ferr = take(n)
        tcp_cmd = Pose.trusted(take(3).copy(), take(9).reshape(3, 3).copy())
        qd_cmd = take(n) if flags & _QD else None
        tau_cmd = take(n) if flags & _TAU else None
        code = take(n).astype(np.int64) if flags & _CODE else None
        corr = take(3) if flags & _CORR else None
        if flags & _TCP:
            tcp_act = Pose.trusted(take(3).copy(), take(9).reshape(3, 3).copy())
        else:
            tcp_act = self.kin.fk(q_act)
        return CycleSample(t=t, q_cmd=q_cmd, q_act=q_act, qd_act=qd_act, tau_act=tau_act, statusword=statusword,
                           mode=mode, following_error=ferr, tcp_cmd=tcp_cmd, tcp_act=tcp_act, correction=corr,
                           move=move, kind=kind, segment=segment, path_distance=path_distance, arc_on=arc_on,
                           late_frames=late, compute_time=compute, qd_cmd=qd_cmd, tau_cmd=tau_cmd, error_code=code,
                           bus_bits=bus_bits)


def _read_batch(stream) -> list | None:
    head = stream.read(_LEN.size)
    if len(head) < _LEN.size:
        return None
    (size,) = _LEN.unpack(head)
    data = stream.read(size)
    if len(data) < size:
        return None
    return pickle.loads(data)


def main() -> int:
    signal.signal(signal.SIGINT, signal.SIG_IGN)     # Ctrl-C is the run's: it closes the record itself
    stdin, out = sys.stdin.buffer, sys.stdout
    writer = None
    try:
        first = _read_batch(stdin)
        if not first or first[0][0] != "open":
            return 0                                   # the run ended before it said where to write
        writer = _Writer(first[0][1])
        print("ready", file=out, flush=True)
        while (ops := _read_batch(stdin)) is not None:
            if writer.ops(ops):
                return 0
        # the run's process is gone without closing the record: close it as it is
        writer.rec.close({"stop_reason": "aborted: the run's process ended before it closed the record"})
        return 0
    except Exception as err:                           # noqa: BLE001 — one line for the run to show
        if os.environ.get("HIL_DEBUG"):
            raise
        text = str(err).splitlines()[0] if str(err) else type(err).__name__
        if not isinstance(err, RecordError):
            text = f"record writer: {type(err).__name__}: {text}"
        print(f"error {text}", file=out, flush=True)
        if writer is not None and not writer.rec.closed:
            try:
                writer.rec.close({"stop_reason": f"aborted: {text}"})
            except Exception:                          # noqa: BLE001 — keep what was written; the first reason stands
                pass
        return 1


if __name__ == "__main__":
    sys.exit(main())
