"""`hil run PROGRAM --bus socketcan:vcan0 --no-bag` alone: the rig starts the drives in a process of their own
(`python -m gateway.cli drives ...`), runs the program against them over vcan0 and stops them afterwards.

Which processes are the run's own is told by a mark in their environment, which children inherit: the plant
must be seen as a separate `gateway.cli drives` process while the run goes on, and no marked process may be
left once `hil run` has returned. A plant process that cannot open its bus is refused in one line with its own
reason (this one runs in the main suite, on any machine: no such link exists anywhere)."""
from __future__ import annotations

import json
import shutil
import subprocess
import time
import uuid
from pathlib import Path

import can
import pytest

from .conftest import HIL_WAIT, PEER_WAIT, PROBE_ID, HilProcess, processes_marked

PROGRAM = Path(__file__).parent / "programs" / "short_movl.yaml"
NODES = range(1, 7)
PLAYED = 3000


@pytest.mark.socketcan
def test_hil_run_starts_and_stops_its_own_plant_process(vcan0, tmp_path):
    mark = uuid.uuid4().hex
    out = tmp_path / "run"
    run = HilProcess(["run", PROGRAM, "--bus", f"socketcan:{vcan0}", "--no-bag", "--out", out, "-q"], tmp_path,
                     env={"HIL_TEST_MARK": mark}, name="run")

    plants: list[tuple[int, list[str]]] = []
    end = time.monotonic() + HIL_WAIT
    while run.proc.poll() is None and time.monotonic() < end:
        if not plants:
            plants = [(pid, argv) for pid, argv in processes_marked(mark)
                      if pid != run.pid and "gateway.cli" in argv and "drives" in argv]
        time.sleep(0.5)
    code = run.wait(timeout=max(1.0, end - time.monotonic()))

    assert code == 0, run.describe()
    assert plants, "no `gateway.cli drives` process of the run's own was seen while it ran"
    pid, argv = plants[0]
    assert argv[argv.index("--bus") + 1] == f"socketcan:{vcan0}"
    assert argv[argv.index("--nodes") + 1] == "1,2,3,4,5,6"
    assert processes_marked(mark) == [], "processes of the run still alive after `hil run` returned"

    report = json.loads((out / "report.json").read_text())
    assert report["totals"]["stop_reason"] is None and report["summary"]["stop_reason"] is None, report["summary"]
    assert report["summary"]["bus"] == f"socketcan:{vcan0}"
    assert [m["kind"] for m in report["moves"]] == ["MOVJ", "MOVL"]
    # the plant answered on the wire: each node's boot-up after the master's NMT reset, and TPDO1s
    frames = list(can.LogReader(out / "can.log"))
    bootups = {f.arbitration_id - 0x700 for f in frames
               if 0x701 <= f.arbitration_id <= 0x77F and bytes(f.data) == b"\x00"}
    assert bootups >= set(NODES)
    tpdo_nodes = {f.arbitration_id - 0x180 for f in frames if 0x181 <= f.arbitration_id <= 0x1FF}
    assert tpdo_nodes == set(NODES)
    _canplayer_plays(out / "can.log", frames, vcan0, tmp_path)


def _canplayer_plays(log: Path, frames: list[can.Message], vcan0: str, tmp_path: Path) -> None:
    """can-utils' canplayer reads the run's can.log and puts its frames back on vcan0, as candump sees them:
    the log is in canplayer's format, not only in python-can's. The log's first PLAYED lines (boot, SDO
    configuration, NMT and cyclic traffic; this canplayer has no -n), 1 ms apart (-t -g 1); candump with a
    32 MB socket buffer (-r), since in the VM its writes to the 9p-shared file are slower than that and the
    default buffer overflows after ~100 frames."""
    canplayer, candump = shutil.which("canplayer"), shutil.which("candump")
    assert canplayer and candump, "can-utils is needed (apt-get install can-utils)"
    lines = log.read_text().splitlines(keepends=True)[:PLAYED]
    channel = lines[0].split(maxsplit=2)[1]
    wanted = frames[:PLAYED]
    head = tmp_path / "head.log"
    head.write_text("".join(lines))
    seen = tmp_path / "played.log"
    with open(seen, "w") as sink:
        dump = subprocess.Popen([candump, "-r", str(32 << 20), "-L", vcan0], stdout=sink,
                                stderr=subprocess.PIPE, text=True)
        _until_listening(seen, vcan0)
        played = subprocess.run([canplayer, "-t", "-g", "1", "-I", str(head),
                                 f"{vcan0}={channel}"], capture_output=True, text=True, timeout=HIL_WAIT)
        time.sleep(2.0)
        dump.terminate()
        dump.wait(timeout=60)
    assert played.returncode == 0, played.stderr
    got = [m for m in can.LogReader(seen) if m.arbitration_id != PROBE_ID]

    def content(m: can.Message):
        return m.arbitration_id, m.is_extended_id, m.is_remote_frame, bytes(m.data)
    assert [content(m) for m in got] == [content(m) for m in wanted]


def _until_listening(seen: Path, vcan0: str) -> None:
    """candump says nothing when its socket is bound: send probes until one is in its log."""
    end = time.monotonic() + PEER_WAIT
    with can.Bus(interface="socketcan", channel=vcan0) as bus:
        while time.monotonic() < end:
            bus.send(can.Message(arbitration_id=PROBE_ID, is_extended_id=False))
            time.sleep(0.5)
            if f" {PROBE_ID:03X}#" in seen.read_text():
                return
    pytest.fail(f"candump logged no probe frame within {PEER_WAIT:g} s", pytrace=False)


def test_a_plant_process_that_cannot_open_its_bus_is_refused_with_its_reason(tmp_path):
    mark = uuid.uuid4().hex
    run = HilProcess(["run", PROGRAM, "--bus", "socketcan:nosuch0", "--no-bag", "--out", tmp_path / "run", "-q"],
                     tmp_path, env={"HIL_TEST_MARK": mark}, name="run")
    code = run.wait(HIL_WAIT)
    lines = run.errors().strip().splitlines()
    assert code == 1 and len(lines) == 1, run.describe()
    assert lines[0].startswith("hil: error: the plant process (hil drives) ended with exit 1 before serving: ")
    assert "bus socketcan:nosuch0: cannot open" in lines[0] and lines[0].count("hil: error:") == 1
    assert processes_marked(mark) == []
