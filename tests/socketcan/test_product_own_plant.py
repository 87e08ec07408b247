"""`hil run PROGRAM --bus socketcan:vcan0 --no-bag` alone: the rig starts the drives in a process of their own
(`python -m gateway.cli drives ...`), runs the program against them over vcan0 and stops them afterwards.

Which processes are the run's own is told by a mark in their environment, which children inherit: the plant
must be seen as a separate `gateway.cli drives` process while the run goes on, and no marked process may be
left once `hil run` has returned. A plant process that cannot open its bus is refused in one line with its own
reason (this one runs in the main suite, on any machine: no such link exists anywhere)."""
from __future__ import annotations

import json
import time
import uuid
from pathlib import Path

import can
import pytest

from .conftest import HIL_WAIT, HilProcess, processes_marked

PROGRAM = Path(__file__).parent / "programs" / "short_movl.yaml"
NODES = range(1, 7)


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
