"""Fixtures for the socketcan tests: the vcan channels, and a peer in another process."""
from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from .can_peer import PEER_SCRIPT

# Inside the VM code runs ~35x slower and a Python process takes seconds to import python-can:
# bounds here are for a hung peer, never for speed.
PEER_WAIT = 60.0


def _need_link(name: str) -> str:
    if not Path("/sys/class/net", name).exists():
        pytest.fail(f"{name} does not exist: run these tests with `python tools/socketcan_tests.py`", pytrace=False)
    return name


@pytest.fixture
def vcan0() -> str:
    return _need_link("vcan0")


@pytest.fixture
def vcan1() -> str:
    return _need_link("vcan1")


@pytest.fixture
def can_utils() -> dict[str, str]:
    tools = {name: shutil.which(name) for name in ("cansend", "candump")}
    missing = [name for name, path in tools.items() if path is None]
    if missing:
        pytest.fail(f"{', '.join(missing)} not found: apt-get install -y can-utils", pytrace=False)
    return tools


@pytest.fixture
def peer():
    """Start `can_peer.py ARGS...` in another process; every one started is stopped at the end."""
    started: list[subprocess.Popen] = []

    def start(*args: str) -> subprocess.Popen:
        proc = subprocess.Popen([sys.executable, str(PEER_SCRIPT), *args], stdin=subprocess.PIPE,
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                env={**os.environ, "PYTHONUNBUFFERED": "1"})
        started.append(proc)
        return proc

    yield start
    for proc in started:
        if proc.poll() is None:
            proc.kill()
        proc.communicate()


# ---- the product across processes (test_product_*.py) --------------------------------------------------------
# A `hil` process in the VM spends ~10-25 s importing (python-can, pinocchio, fmpy) before it does anything, and
# `hil run` of a ~1 s program takes minutes there (the report's plots included): bounds for a hung one only.
HIL_WAIT = 900.0
PROBE_ID, END_ID = 0x7AD, 0x7AE     # marker frames of Candump: no CANopen node of ours uses them


class HilProcess:
    """`python -m gateway.cli ARGS...` in its own process, its output in files (a pipe nobody reads would
    fill up and stall it); the environment is this one's plus ``env``."""

    def __init__(self, args, folder: Path, env: dict[str, str] | None = None, name: str = "hil"):
        self.args = [str(a) for a in args]
        self.stdout_path = folder / f"{name}.stdout"
        self.stderr_path = folder / f"{name}.stderr"
        with open(self.stdout_path, "w") as out, open(self.stderr_path, "w") as err:
            self.proc = subprocess.Popen([sys.executable, "-m", "gateway.cli", *self.args], stdout=out, stderr=err,
                                         stdin=subprocess.DEVNULL,
                                         env={**os.environ, "PYTHONUNBUFFERED": "1", **(env or {})})

    @property
    def pid(self) -> int:
        return self.proc.pid

    def output(self) -> str:
        return self.stdout_path.read_text(errors="replace")

    def errors(self) -> str:
        return self.stderr_path.read_text(errors="replace")

    def describe(self) -> str:
        """What it said, for a failing assertion."""
        return (f"`hil {' '.join(self.args)}` exit {self.proc.poll()}\n--- stdout\n{self.output()[-3000:]}"
                f"\n--- stderr\n{self.errors()[-3000:]}")

    def wait_for_output(self, text: str, timeout: float = HIL_WAIT) -> None:
        """Until ``text`` appears on its stdout; fails the test if it exits or stays silent for ``timeout`` s."""
        end = time.monotonic() + timeout
        while text not in self.output():
            if self.proc.poll() is not None:
                pytest.fail(f"exited before saying {text!r}: {self.describe()}", pytrace=False)
            if time.monotonic() > end:
                pytest.fail(f"did not say {text!r} within {timeout:g} s: {self.describe()}", pytrace=False)
            time.sleep(0.2)

    def wait(self, timeout: float = HIL_WAIT) -> int:
        try:
            return self.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
            pytest.fail(f"still running after {timeout:g} s, killed: {self.describe()}", pytrace=False)

    def stop(self, sig=signal.SIGTERM, timeout: float = 120.0) -> int:
        """Ask it to stop (as a service manager would) and wait; kill it if it will not."""
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
        return self.wait(timeout)


def processes_marked(mark: str) -> list[tuple[int, list[str]]]:
    """(pid, argv) of the live processes whose environment holds HIL_TEST_MARK=mark (children inherit it)."""
    found = []
    needle = f"HIL_TEST_MARK={mark}".encode()
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            if needle not in (entry / "environ").read_bytes().split(b"\0"):
                continue
            argv = (entry / "cmdline").read_bytes().split(b"\0")
            state = (entry / "stat").read_text().rsplit(")", 1)[1].split()[0]
        except OSError:
            continue                      # gone meanwhile, or not ours to read
        if state != "Z":                  # a zombie has ended; it only waits for its parent
            found.append((int(entry.name), [a.decode(errors="replace") for a in argv if a]))
    return found


class Candump:
    """can-utils' candump -L in its own process, from the moment it listens until ``stop()``; ``stop()``
    returns what it logged as python-can reads it (can.LogReader), in the order candump saw it.

    ``ids``: only these 11-bit identifiers (candump's own filters); None: every frame."""

    def __init__(self, candump: str, channel: str, folder: Path, ids=None, name: str = "candump"):
        from .can_peer import LineReader
        self.channel = channel
        self.path = folder / f"{name}.log"
        spec = channel
        if ids is not None:
            spec += "".join(f",{i:03X}:7FF" for i in (*ids, PROBE_ID, END_ID))
        self.proc = subprocess.Popen([candump, "-L", spec], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                     text=True)
        self.lines = LineReader(self.proc.stdout)
        self.logged: list[str] = []       # its lines since it listened, markers left out
        self.bus = None
        import can
        self.bus = can.Bus(interface="socketcan", channel=channel)
        self._listening()

    def _listening(self) -> None:
        """candump says nothing when its socket is bound: probe until it logs a probe, then drain to a marker."""
        import can
        end = time.monotonic() + PEER_WAIT
        while time.monotonic() < end:
            self.bus.send(can.Message(arbitration_id=PROBE_ID, is_extended_id=False))
            line = self.lines.next(0.5)
            if line is not None and f" {PROBE_ID:03X}#" in line:
                self._until_end()
                return
            if self.proc.poll() is not None:
                self.close()
                pytest.fail(f"candump exited with {self.proc.returncode}: {self.proc.stderr.read().strip()}",
                            pytrace=False)
        self.close()
        pytest.fail(f"candump logged no probe frame within {PEER_WAIT:g} s", pytrace=False)

    def _until_end(self) -> list[str]:
        import can
        self.bus.send(can.Message(arbitration_id=END_ID, is_extended_id=False))
        got = []
        while True:
            line = self.lines.next(PEER_WAIT)
            if line is None:
                self.close()
                pytest.fail(f"candump output ended or stalled before the marker {END_ID:03X}", pytrace=False)
            if f" {END_ID:03X}#" in line:
                return got
            if f" {PROBE_ID:03X}#" not in line:
                got.append(line)

    def wait_for(self, accept, timeout: float = PEER_WAIT):
        """The next frame candump logs for which ``accept(msg)`` is true (what comes before it is kept too)."""
        import io
        import can
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            line = self.lines.next(min(1.0, max(0.0, end - time.monotonic())))
            if line is None:
                if self.proc.poll() is not None:
                    break
                continue
            if f" {PROBE_ID:03X}#" in line or f" {END_ID:03X}#" in line:
                continue
            self.logged.append(line)
            msg = next(iter(can.CanutilsLogReader(io.StringIO(line + "\n"))))
            if accept(msg):
                return msg
        self.close()
        pytest.fail(f"candump logged no such frame within {timeout:g} s (got: {self.logged[-5:]})", pytrace=False)

    def stop(self) -> list:
        """Everything logged since it listened (up to an end marker sent now)."""
        import can
        self.logged += self._until_end()
        self.close()
        self.path.write_text("".join(line + "\n" for line in self.logged))
        return list(can.LogReader(self.path))

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
        try:
            self.proc.wait(timeout=PEER_WAIT)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        if self.bus is not None:
            self.bus.shutdown()
            self.bus = None


@pytest.fixture
def candump(can_utils, tmp_path):
    """Start a ``Candump(channel, ids=None)`` listening on a channel; every one started is closed at the end."""
    started: list[Candump] = []

    def start(channel: str, ids=None) -> Candump:
        dump = Candump(can_utils["candump"], channel, tmp_path, ids=ids, name=f"candump{len(started) or ''}")
        started.append(dump)
        return dump

    yield start
    for dump in started:
        dump.close()


@pytest.fixture(scope="module")
def drives_process(tmp_path_factory):
    """`hil drives --bus socketcan:vcan0 --nodes 1-6 --robot weld6` in its own process for a whole module (it
    takes long to start in the VM), with its stored parameters in a fresh folder; stopped by SIGTERM after."""
    _need_link("vcan0")
    folder = tmp_path_factory.mktemp("drives")
    plant = HilProcess(["drives", "--bus", "socketcan:vcan0", "--nodes", "1-6", "--robot", "weld6",
                        "--storage", folder / "parameters"], folder, name="drives")
    try:
        plant.wait_for_output("serving 6 drive(s)")
        yield plant
    finally:
        code = plant.stop()
    assert code == 0, f"hil drives did not stop cleanly on SIGTERM: {plant.describe()}"
