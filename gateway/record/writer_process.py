"""The run recorder in another process, so that writing the record uses the machine's second core.

In one process, the record (a can.log line per frame, the MCAP columns and chunks, FK of the actual TCP) costs the
run's thread about as much as the whole motion does. ``RecorderProcess`` has the rig's side of ``RunRecorder``'s
interface and only copies what it is given: a CAN frame is packed with struct, a cycle becomes one row of floats;
every ``batch_cycles`` cycles the batch goes to the writer through a pipe, pickled. The writer (``WriterLoop``) feeds
a real ``RunRecorder`` with it, in the same order, so the run folder is the same as in one process, and computes
what was left to it (the actual TCP by FK).

The writer is a process of its own (``python -m gateway.record.writer_process``), or, when the run's plant is
forked onto the second core (gateway.plant_fork), that plant's process: it writes in the plant's waits for the
next SYNC, one operation at a time (``WriterLoop.step``), so a third busy process does not take turns with the two
the cycle waits on (two cores).

A fault in the writer (a bad sample, a full disk) reaches the run at its next batch as a RecordError with the
writer's one-line reason. When the run's process dies without closing the record (kill -9), the writer sees its
pipe end, closes the record as it is (can.log, run.mcap, metadata, report, stop reason "aborted"); Ctrl-C is left to
the run, which closes the record itself.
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
from collections import deque
from dataclasses import fields
from pathlib import Path

import numpy as np

from .errors import RecordError
from .messages import KINDS, OTHER, SEGMENTS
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
COMMIT_CYCLES = 10           # cycles the writer gathers before it puts them into the record (one numpy write)


class RecorderProcess:
    """``RunRecorder(out_dir, robot=..., nodes=..., channel=..., bitrate=...)`` served by a writer process.

    ``robot`` is a robot name (the writer loads it). Use as the rig uses a RunRecorder: ``can_frame``/``can_frames``
    (the master's taps), ``boot_done``, ``cycle`` per cycle, ``seam_frame``, ``seam_truth``, ``move``, ``event``,
    and ``close(summary)``, which returns the folder once the writer has finished it."""

    #: the rig may leave tcp_act out of its samples: the writer computes it from q_act
    computes_tcp_act = True

    def __init__(self, out_dir: Path, *, robot: str, nodes, channel: str = "can0", bitrate: int | None = None,
                 batch_cycles: int = 50, host=None, fk=None):
        """``host``: a process that runs a WriterLoop already (a ForkedPlant); None: a writer process of its own.
        ``fk``: FK of q_act (a Kinematics' ``fk``) to do here at ``spare()``, where the run's thread waits for the
        drives anyway; None leaves it to the writer."""
        self.folder = Path(out_dir)
        self._fk = fk
        self.batch_cycles = int(batch_cycles)
        self._end = _Spawned() if host is None else _Hosted(host)
        self._fd = self._end.fd
        self._ops: list = []
        self._frames = bytearray()                   # classic frames since the last other operation, packed
        self._cycles_in_batch = 0
        self._waiting = None                         # (its place in _ops, the sample) of a cycle not yet packed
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
        """Takes the sample's place in the batch now; packs it at ``spare()`` (or the next cycle): the rig calls
        that while the drives step the next cycle, so packing is off the path the cycle waits on."""
        if self._waiting is not None:
            self.spare()
        self._op(None)
        self._waiting = (len(self._ops) - 1, s)

    def spare(self) -> None:
        """Pack the cycle that waits (and hand a full batch over)."""
        if self._waiting is None:
            return
        at, s = self._waiting
        self._waiting = None
        parts = [s.q_cmd, s.q_act, s.qd_act, s.tau_act, s.statusword, s.mode, s.following_error,
                 s.tcp_cmd.p, s.tcp_cmd.R.ravel()]
        flags = 0
        for value, bit in ((s.qd_cmd, _QD), (s.tau_cmd, _TAU), (s.error_code, _CODE), (s.correction, _CORR)):
            if value is not None:
                parts.append(value)
                flags |= bit
        tcp = s.tcp_act
        if tcp is None and self._fk is not None:
            tcp = self._fk(s.q_act)
        if tcp is not None:
            parts.append(tcp.p)
            parts.append(tcp.R.ravel())
            flags |= _TCP
        try:
            row = np.concatenate(parts).tobytes()
        except (TypeError, ValueError) as err:
            del self._ops[at]
            raise RecordError(f"cycle sample at t={s.t} s: {err}") from None
        self._ops[at] = ("c", s.t, row, flags, s.move, s.kind, s.segment, s.path_distance, s.arc_on, s.late_frames,
                         s.compute_time, s.bus_bits)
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
        line = self._end.line(READY_WAIT)
        if line == "ready":
            self._ready = True
            return
        self._end.abandon()
        self.closed = True
        raise RecordError(_error_text(line) or self._end.reason() or
                          f"{self.folder}: the record writer did not start ({self._end.gone()})")

    def close(self, summary: dict | None = None) -> Path:
        """Hand the rest and the summary over; the writer finishes the record and the report."""
        if self.closed:
            return self.folder
        self.closed = True
        line = None
        if self._end.alive():
            try:
                self.spare()
                self._op(("close", summary or {}))
                self._send(self._ops)
                line = self._end.line(CLOSE_WAIT)
            except RecordError:
                pass                                   # the writer ended: its reason is read below
            self._ops = []
        self._end.finish()
        if line == "closed":
            return self.folder
        if line is None and self._end.alive():
            self._end.abandon()
            raise RecordError(f"{self.folder}: the record writer did not finish within {CLOSE_WAIT:g} s")
        if line is None and self._ready and isinstance(self._end, _Hosted):
            # the plant's process died with the record open (a kill, a crash in an FMU): what it wrote is kept
            return _closed_after(self.folder, summary, f"the record writer (the plant's process, "
                                                       f"{self._end.gone()}) died before it closed the record")
        raise RecordError(_error_text(line) or self._end.reason() or
                          f"{self.folder}: the record writer ended before it closed the record ({self._end.gone()})")

    # --- the pipe ----------------------------------------------------------------------------------------------
    def _flush(self) -> None:
        self.spare()
        ops, self._ops = self._ops, []
        self._cycles_in_batch = 0
        failed = self._end.failure()
        if failed is not None:
            self.closed = True
            raise RecordError(failed)
        self._send(ops)

    def _send(self, ops: list) -> None:
        data = pickle.dumps(ops, protocol=pickle.HIGHEST_PROTOCOL)
        data = _LEN.pack(len(data)) + data           # one write: each wakes the writer, ~20 µs here
        try:
            view = memoryview(data)
            while view:
                view = view[os.write(self._fd, view):]
        except BrokenPipeError:
            self.closed = True
            raise RecordError(self._end.failure(wait=True) or f"{self.folder}: the record writer ended") from None


class _Spawned:
    """The writer as a process of its own: its stdin takes the batches, its stdout says ready/closed/error."""

    def __init__(self):
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        self._stderr = tempfile.TemporaryFile()      # a pipe nobody reads while the run goes on would fill up
        self.proc = subprocess.Popen([sys.executable, "-m", "gateway.record.writer_process"],
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=self._stderr, env=env)
        self.fd = self.proc.stdin.fileno()
        _widen_pipe(self.fd)

    def alive(self) -> bool:
        return self.proc.poll() is None

    def line(self, timeout: float) -> str | None:
        return _read_line(self.proc.stdout, timeout)

    def failure(self, wait: bool = False) -> str | None:
        """Why the writer can take no more, or None while it can (``wait``: it has closed its pipe; its reason
        comes once it has ended)."""
        if wait:
            try:
                self.proc.wait(timeout=CLOSE_WAIT)
            except subprocess.TimeoutExpired:
                self.abandon()
        if self.proc.poll() is None:
            return None
        return self.reason() or f"record writer ended ({self.gone()})"

    def reason(self) -> str | None:
        """The writer's error line, if it ended with one (read after it exited)."""
        if self.proc.poll() is None:
            return None
        for line in self.proc.stdout.read().decode(errors="replace").splitlines():
            text = _error_text(line.strip())
            if text:
                return text
        if self.proc.returncode not in (0, None):
            self._stderr.seek(0)
            err = self._stderr.read().decode(errors="replace").strip().splitlines()
            return f"the record writer ended with exit {self.proc.returncode}" + (f": {err[-1]}" if err else "")
        return None

    def gone(self) -> str:
        return f"exit {self.proc.returncode}"

    def finish(self) -> None:
        try:
            self.proc.stdin.close()
        except OSError:
            pass
        try:
            self.proc.wait(timeout=CLOSE_WAIT)
        except subprocess.TimeoutExpired:
            self.abandon()

    def abandon(self) -> None:
        self.proc.kill()
        self.proc.wait()


class _Hosted:
    """The writer in another process that runs a WriterLoop (the forked plant's): its pipes, no process to own."""

    def __init__(self, host):
        self.host = host
        self.fd, reply = host.writer_pipes()
        self.replies = os.fdopen(reply, "rb", buffering=0)
        self._failed: str | None = None

    def alive(self) -> bool:
        return self._failed is None and self.host.running()

    def line(self, timeout: float) -> str | None:
        line = _read_line(self.replies, timeout)
        if line is not None and line.startswith("error "):
            self._failed = _error_text(line)
        return line

    def failure(self, wait: bool = False) -> str | None:
        if self._failed is None:
            self.line(CLOSE_WAIT if wait else 0)
        if self._failed is None and not self.host.running():
            self._failed = f"the record writer's process ({self.gone()}) ended"
        return self._failed

    def reason(self) -> str | None:
        return self._failed

    def gone(self) -> str:
        return f"the plant's process, pid {self.host.pid}"

    def finish(self) -> None:
        for closing in (lambda: os.close(self.fd), self.replies.close):
            try:
                closing()
            except OSError:
                pass

    def abandon(self) -> None:
        self.finish()


def _closed_after(folder: Path, summary: dict | None, what: str) -> Path:
    """Close a record its writer left open: each cut run*.mcap repaired (whole chunks kept), the report made
    from what is there, ``what`` among its events. The cycles after the last whole chunk are lost."""
    from gateway.report import rebuild_report
    from .repair import is_complete, repair_mcap
    try:
        for path in sorted(folder.glob("run*.mcap")):
            if not is_complete(path):
                repair_mcap(path)
        summary = dict(summary or {})
        summary["events"] = list(summary.get("events", [])) + [(summary.get("sim_time", 0.0), what)]
        rebuild_report(folder, summary)
    except RecordError as err:
        raise RecordError(f"{folder}: {what}; repairing it failed: {err}") from None
    return folder


def _widen_pipe(fd: int) -> None:
    """Room for a few batches: the run seldom waits for the writer."""
    try:
        import fcntl
        fcntl.fcntl(fd, getattr(fcntl, "F_SETPIPE_SZ", 1031), PIPE_SIZE)
    except (ImportError, OSError):
        pass


def _read_line(stream, timeout: float) -> str | None:
    ready, _, _ = select.select([stream], [], [], timeout)
    if not ready:
        return None
    return stream.readline().decode(errors="replace").strip() or None


def _error_text(line: str | None) -> str | None:
    return line[len("error "):] if line and line.startswith("error ") else None


def _message_copy(msg):
    import can
    return can.Message(timestamp=msg.timestamp, arbitration_id=msg.arbitration_id, is_extended_id=msg.is_extended_id,
                       is_remote_frame=msg.is_remote_frame, is_error_frame=msg.is_error_frame, is_fd=msg.is_fd,
                       bitrate_switch=msg.bitrate_switch, error_state_indicator=msg.error_state_indicator,
                       dlc=msg.dlc, data=bytes(msg.data), check=False)


# ---- the writer's side ---------------------------------------------------------------------------------------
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
        self._pending: list = []                   # cycles to commit: (op, their bus counts)

    def ops(self, ops: list) -> bool:
        """Apply a batch; True once it held the close. Cycles wait (``_pending``) and go into the record a
        run of them at a time (``commit``): before any other operation, and when told."""
        rec = self.rec
        frame, canlog = rec.can_frame, rec.canlog
        pending = self._pending
        for op in ops:
            tag = op[0]
            if tag == "B":                             # classic frames, in order
                canlog.frames_flagged(_FRAME.iter_unpack(op[1]), _EXT, _RX)
                continue
            if tag == "c":
                # this cycle's bus use is what was logged since the last one: taken now, recorded later
                pending.append((op, canlog.take_cycle_counts()))
                if len(pending) >= COMMIT_CYCLES:
                    self.commit()
                continue
            self.commit()
            if tag == "s":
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

    def commit(self) -> None:
        """The waiting cycles into the record, in runs of the same row layout."""
        pending = self._pending
        while pending:
            flags, length = pending[0][0][3], len(pending[0][0][2])
            k = 1
            while k < len(pending) and pending[k][0][3] == flags and len(pending[k][0][2]) == length:
                k += 1
            group, pending[:k] = pending[:k], []
            self._commit_rows(group, flags)

    def _commit_rows(self, group: list, flags: int) -> None:
        n = self.n
        ops = [g[0] for g in group]
        v = np.frombuffer(b"".join(op[2] for op in ops), dtype=float).reshape(len(ops), -1)
        at = 0

        def take(k):
            nonlocal at
            at += k
            return v[:, at - k:at]
        cols = {"t": np.array([op[1] for op in ops])}
        cols["q_cmd"], cols["q_act"], cols["qd_act"], cols["tau_act"] = take(n), take(n), take(n), take(n)
        cols["statusword"], cols["mode"] = take(n).astype(np.int64), take(n).astype(np.int64)
        cols["following_error"] = take(n)
        cols["p_cmd"], cols["R_cmd"] = take(3), take(9).reshape(-1, 3, 3)
        if flags & _QD:
            cols["qd_cmd"] = take(n)
        if flags & _TAU:
            cols["tau_cmd"] = take(n)
        if flags & _CODE:
            cols["error_code"] = take(n).astype(np.int64)
        if flags & _CORR:
            cols["correction"] = take(3)
        if flags & _TCP:
            cols["p_act"], cols["R_act"] = take(3), take(9).reshape(-1, 3, 3)
        else:
            cols["p_act"], cols["R_act"] = self.kin.fk_many(cols["q_act"])
        kinds, segments = KINDS, SEGMENTS
        cols["move"] = np.array([-1 if op[4] is None else op[4] for op in ops])
        cols["kind"] = np.array([kinds.get(op[5], OTHER) for op in ops])
        cols["segment"] = np.array([segments.get(op[6], OTHER) for op in ops])
        cols["path_distance"] = np.array([op[7] for op in ops], dtype=float)
        cols["arc_on"] = np.array([op[8] for op in ops])
        cols["late_frames"] = np.array([op[9] for op in ops])
        cols["compute_time"] = np.array([op[10] for op in ops], dtype=float)
        counts = np.array([g[1] for g in group], dtype=np.int64)
        given = [i for i, op in enumerate(ops) if op[11] is not None]
        if given:
            counts[given, 1] = [ops[i][11] for i in given]
        self.rec.add_cycles(cols, counts)

class WriterLoop:
    """The writer's side of the pipe, one operation at a time: ``step()`` does the next (reading what has come
    without waiting), so a process with other work (the forked plant) can write between its own turns.

    Replies go to ``reply`` (a binary stream) as lines: "ready" once the record is open, "closed" once it is
    closed, "error <reason>" when writing failed (nothing more is written then). Where the pipe ends without a
    close (the run's process died), the record is closed as it is, stop reason "aborted"."""

    def __init__(self, fd: int, reply):
        self.fd = fd
        self.reply = reply
        self.done = False
        self.failed = False
        self._buf = bytearray()
        self._ops: deque = deque()
        self._eof = False
        self._writer: _Writer | None = None
        os.set_blocking(fd, False)

    def step(self) -> bool:
        """Do one operation, if there is one; False if there was nothing to do."""
        if self.done:
            return False
        if not self._ops:
            self._fill()
            if not self._ops:
                if self._eof:
                    self._abort("aborted: the run's process ended before it closed the record")
                    return True
                return False
        op = self._ops.popleft()
        try:
            if op[0] == "open":
                self._writer = _Writer(op[1])
                self._say("ready")
            elif self._writer is None:
                raise RecordError(f"record writer: {op[0]!r} before the record was opened")
            elif self._writer.ops([op]):
                self._say("closed")
                self._end()
        except Exception as err:                       # noqa: BLE001 — one line for the run to show
            if os.environ.get("HIL_DEBUG"):
                raise
            text = str(err).splitlines()[0] if str(err) else type(err).__name__
            if not isinstance(err, RecordError):
                text = f"record writer: {type(err).__name__}: {text}"
            self._say(f"error {text}")
            self.failed = True
            self._abort(f"aborted: {text}")
        return True

    def wait(self, timeout: float | None = None) -> None:
        if not self._ops and not self._eof and not self.done:
            select.select([self.fd], [], [], timeout)

    def run(self) -> None:
        """Until the record is closed or the pipe ends (a process that only writes)."""
        while not self.done:
            if not self.step():
                self.wait()

    def _fill(self) -> None:
        while True:
            try:
                chunk = os.read(self.fd, PIPE_SIZE)
            except BlockingIOError:
                break
            if not chunk:
                self._eof = True
                break
            self._buf += chunk
        buf, at = self._buf, 0
        while len(buf) - at >= _LEN.size:
            (size,) = _LEN.unpack_from(buf, at)
            if len(buf) - at - _LEN.size < size:
                break
            self._ops.extend(pickle.loads(bytes(buf[at + _LEN.size:at + _LEN.size + size])))
            at += _LEN.size + size
        del buf[:at]

    def _say(self, line: str) -> None:
        try:
            self.reply.write(line.encode() + b"\n")
            self.reply.flush()
        except OSError:
            pass                                       # the run is gone: nobody to tell

    def _abort(self, reason: str) -> None:
        """Close what was written (once), with ``reason`` as its stop reason."""
        writer = self._writer
        if writer is not None and not writer.rec.closed:
            try:
                writer.commit()
            except Exception:                          # noqa: BLE001 — the cycles that fail are the ones lost
                pass
            try:
                writer.rec.close({"stop_reason": reason})
            except Exception:                          # noqa: BLE001 — keep what was written; the first reason stands
                pass
        self._end()

    def _end(self) -> None:
        self.done = True
        self._ops.clear()
        try:
            os.close(self.fd)
        except OSError:
            pass


def main() -> int:
    signal.signal(signal.SIGINT, signal.SIG_IGN)     # Ctrl-C is the run's: it closes the record itself
    loop = WriterLoop(sys.stdin.fileno(), sys.stdout.buffer)
    loop.run()
    return 1 if loop.failed else 0


if __name__ == "__main__":
    sys.exit(main())
