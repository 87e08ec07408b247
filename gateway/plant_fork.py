"""The plant in a process of its own, forked off the run once it is built: the drives step on the second core
while the run computes its next command, as a plant on its own hardware would.

The plant is built in the run's process exactly as an in-process one (its fault injection, collisions and
seam sensor included), on one end of a process link (gateway.link_bus), then forked. The child only serves
it; the parent keeps the other end for its master, and reads the plant's true link angles from the states
the child sends with each SYNC's frames (``q``, ``qd``: what ``Plant.q``/``Plant.qd`` give in process). The
same frames in the same order reach the master either way, so a run's TPDO streams do not depend on where
its plant runs.

The child is also the run's record writer (gateway.record.writer_process.WriterLoop): it writes in its waits for
the next SYNC. Two cores hold two busy processes: a third (a writer of its own) would take turns with the two the
cycle waits on.

The child ends when the link closes (the run closed it, or the run's process died: it then closes the record as it
is), and on SIGTERM. Linux (and other POSIX systems) only: fork.
"""
from __future__ import annotations

import os
import signal
import sys
import time
import warnings

import numpy as np

from gateway.link_bus import LinkBus, PlantState

STOP_TIMEOUT = 5.0         # s for the child to end after its link closed, before it is killed


class StatePublisher:
    """Plant peripheral: after each SYNC's frames, the plant's true state on the link (never on the bus)."""

    def __init__(self, link: LinkBus):
        self.link = link

    def on_sync(self, counter, plant) -> None:
        self.link.send_state(plant.sync_time, plant.q.tolist(), plant.qd.tolist())

    def on_cycle(self, plant) -> None:
        pass


class ForkedPlant:
    """What the run holds of a plant serving in a child process: the link's run end and the child."""

    threaded = True           # nothing for the master to pump: the child serves on its own

    def __init__(self, plant, plant_link: LinkBus, run_sock, *, channel: str):
        """``plant``: started, on ``plant_link`` (or on a bus wrapping it); ``run_sock``: the link's other socket."""
        self._q0 = plant.q                           # where the links are until the child's first state
        self.exit_code: int | None = None
        plant.peripherals.append(StatePublisher(plant_link))
        # the record's pipes: batches to the child, its replies back (see writer_pipes)
        rec_read, self._rec_write = os.pipe()
        self._reply_read, reply_write = os.pipe()
        self._pipes_given = False
        sys.stdout.flush()
        sys.stderr.flush()
        with warnings.catch_warnings():
            # Python ≥ 3.12 warns of fork in a process with threads: the only others here are numpy's idle
            # BLAS pool, which re-initialises itself in the child (pthread_atfork)
            warnings.simplefilter("ignore", DeprecationWarning)
            pid = os.fork()
        if pid == 0:
            run_sock.close()
            os.close(self._rec_write)
            os.close(self._reply_read)
            _serve_child(plant, plant_link, rec_read, reply_write)          # never returns
        self.pid = pid
        self.link = LinkBus(run_sock, channel=channel)
        os.close(rec_read)
        os.close(reply_write)
        plant_link.discard()                          # the child's end, in this process

    def writer_pipes(self) -> tuple[int, int]:
        """(fd the record's batches go to, fd the writer's replies come from), handed over once: a
        RecorderProcess(host=this) owns and closes them."""
        if self._pipes_given:
            raise RuntimeError("the plant process's record writer is taken already")
        self._pipes_given = True
        return self._rec_write, self._reply_read

    def running(self) -> bool:
        """Whether the child still runs."""
        return self.poll() is None

    def poll(self) -> int | None:
        """The child's exit code (-N: killed by signal N) once it has ended, else None."""
        if self.exit_code is None:
            pid, status = os.waitpid(self.pid, os.WNOHANG)
            if pid:
                self.exit_code = os.waitstatus_to_exitcode(status)
        return self.exit_code

    # ---- the plant's true state, as Plant.q / Plant.qd ----------------------------------------------------
    @property
    def q(self) -> np.ndarray:
        s = self.link.state_received
        return np.array(self._q0 if s is None else s.q)

    @property
    def qd(self) -> np.ndarray:
        s = self.link.state_received
        return np.zeros_like(self._q0) if s is None else np.array(s.qd)

    def state_at(self, stamp: float, timeout: float) -> PlantState | None:
        """The state the child sent for the SYNC stamped ``stamp`` (it comes with that SYNC's TPDOs)."""
        return self.link.wait_state(stamp, timeout)

    # ---- end ----------------------------------------------------------------------------------------------
    def close(self) -> int | None:
        """Close the link (the child's signal to end), wait for the child; returns its exit code (killed after
        STOP_TIMEOUT: -9)."""
        if not self._pipes_given:                     # no record: the child's writer sees its pipe end
            self._pipes_given = True
            os.close(self._rec_write)
            os.close(self._reply_read)
        self.link.shutdown()                          # (once: a second call does nothing)
        end = time.monotonic() + STOP_TIMEOUT
        while True:
            if self.poll() is not None:
                return self.exit_code
            if time.monotonic() > end:
                os.kill(self.pid, signal.SIGKILL)
                os.waitpid(self.pid, 0)
                self.exit_code = -signal.SIGKILL
                return self.exit_code
            time.sleep(0.01)


def _serve_child(plant, link: LinkBus, rec_fd: int, reply_fd: int) -> None:
    """The child: serve (and write the record in the waits) until the link closes or SIGTERM, then finish the
    record; a failure is one line on stderr and exit 1. Leaves by os._exit: the parent's atexit handlers and
    buffers are the parent's."""
    from gateway.record.writer_process import WriterLoop
    code = 0
    signal.signal(signal.SIGINT, signal.SIG_IGN)     # Ctrl-C is the run's to handle; it closes the link
    signal.signal(signal.SIGTERM, lambda *_: plant._stop.set())
    writer = WriterLoop(rec_fd, os.fdopen(reply_fd, "wb", buffering=0))

    def write_a_little() -> bool:
        did = writer.step()
        if writer.done:
            link.idle = link.idle_fd = None
        return did
    link.idle, link.idle_fd = write_a_little, writer.fd
    try:
        plant.serve_until(lambda: link.peer_closed)
    except BaseException as exc:                      # noqa: BLE001 - the child's last word, then exit
        reason = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        sys.stderr.write(f"hil: error: plant process: {reason}\n")
        code = 1
    finally:
        try:
            link.idle = link.idle_fd = None
            writer.run()                               # what is left; closes the record if the run did not
            plant.close()
            link.shutdown()
        except BaseException:                         # noqa: BLE001 - ending anyway
            pass
        sys.stderr.flush()
        os._exit(code)
