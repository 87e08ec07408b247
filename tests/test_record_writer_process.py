"""The run record written by a process of its own (gateway/record/writer_process.py): the same run folder as in
the run's process, the writer's refusals and faults reaching the run in one line, and a run killed with kill -9
leaving a record the writer closed."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
import uuid

import can
import numpy as np
import pytest
from mcap.reader import make_reader

from gateway.record import CycleSample, RecordError, RunRecorder
from gateway.record.writer_process import RecorderProcess
from gateway.rig import Rig, RunOptions
from programs import SHORT_WELD, program
from robots import Pose

SHORT = program("short", SHORT_WELD)
LONG = program("long", """
  - MOVJ: {pose: {xyz: [1100, -100, 450], rpy: [180, -25, 180]}}
  - MOVL: {pose: {xyz: [1100, 100, 450], rpy: [180, -25, 180]}, speed: 5}
""")


def _frames(folder):
    return [(m.arbitration_id, bytes(m.data), m.is_rx) for m in can.LogReader(str(folder / "can.log"))]


def _cyclic(frames):
    """Each PDO's and SYNC's stream (their order among heartbeats and SDO answers follows the wall clock)."""
    streams = {}
    for cob, data, rx in frames:
        if cob == 0x080 or 0x181 <= cob <= 0x57F:
            streams.setdefault((cob, rx), []).append(data)
    return streams


def test_the_writer_process_writes_the_run_folder_the_run_process_would(tmp_path):
    path = tmp_path / "short.yaml"
    path.write_text(SHORT)
    runs = {}
    for own in (True, False):
        out = tmp_path / ("writer" if own else "inline")
        result = Rig(RunOptions(program=path, out=out, extra_cycles=50, record_process=own)).run()
        assert result.stop_reason is None
        runs[own] = out
    assert _cyclic(_frames(runs[True])) == _cyclic(_frames(runs[False]))
    a, b = (json.loads((runs[k] / "report.json").read_text()) for k in (True, False))
    assert a["totals"]["following_error_rad"] == b["totals"]["following_error_rad"]
    assert a["totals"]["torque_Nm"] == b["totals"]["torque_Nm"]
    # a cycle's bus bits count what it logged: a heartbeat stamped by the wall clock may fall into either cycle
    assert a["totals"]["bus"]["load_mean"] == pytest.approx(b["totals"]["bus"]["load_mean"], rel=1e-3)
    assert a["moves"] == b["moves"]              # incl. the actual TCP's deviations: FK done by the writer
    with open(runs[True] / "run.mcap", "rb") as f:
        topics = {ch.topic for ch in make_reader(f).get_summary().channels.values()}
    assert {"/joint_states", "/tcp/actual", "/tcp/command", "/drives/status"} <= topics


def _sample(t, q=None):
    q = np.zeros(6) if q is None else q
    pose = Pose.identity()
    return CycleSample(t=t, q_cmd=q, q_act=q, qd_act=q, tau_act=q, statusword=[0x1237] * 6, mode=[8] * 6,
                       following_error=q, tcp_cmd=pose, tcp_act=None, kind="MOVJ", segment="joint")


def test_a_folder_the_writer_refuses_is_one_line_before_the_run(tmp_path):
    out = tmp_path / "run"
    RunRecorder(out, robot="weld6", nodes=range(1, 7)).close()
    writer = RecorderProcess(out, robot="weld6", nodes=range(1, 7))
    with pytest.raises(RecordError, match=r"holds a run already \(can.log\); choose a new folder$"):
        writer.wait_ready()


def test_a_fault_in_the_writer_reaches_the_run_with_its_reason(tmp_path):
    writer = RecorderProcess(tmp_path / "run", robot="weld6", nodes=range(1, 7), batch_cycles=1)
    writer.wait_ready()
    writer.boot_done()
    writer.cycle(_sample(0.001))
    writer.cycle(_sample(0.0005))            # back in time: the recorder refuses it, in the writer
    with pytest.raises(RecordError, match=r"t=0.0005 s: not after the previous cycle"):
        end = time.monotonic() + 60
        while time.monotonic() < end:
            writer.cycle(_sample(0.01))
            time.sleep(0.05)
    folder = writer.close()                  # closed already: the first reason stood
    assert (folder / "can.log").is_file()


def _marked(mark: str) -> list[int]:
    pids = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/environ", "rb") as f:
                    if f"HIL_TEST_MARK={mark}".encode() in f.read().split(b"\0"):
                        pids.append(int(entry))
            except OSError:
                pass
    return pids


def test_a_run_killed_mid_run_leaves_a_record_its_writer_closed(tmp_path):
    path = tmp_path / "long.yaml"
    path.write_text(LONG)
    out = tmp_path / "run"
    mark = uuid.uuid4().hex
    run = subprocess.Popen([sys.executable, "-m", "gateway.cli", "run", str(path), "--no-bag", "--out", str(out),
                            "-q"], env=dict(os.environ, HIL_TEST_MARK=mark),
                           stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        end = time.monotonic() + 120
        log = out / "can.log"
        while not (log.is_file() and log.stat().st_size > 2e6):      # some thousand cycles in
            assert run.poll() is None, run.stderr.read().decode()
            assert time.monotonic() < end, "the run wrote no 2 MB of can.log within 120 s"
            time.sleep(0.05)
        os.kill(run.pid, signal.SIGKILL)     # the run only, as a crash would: its writer goes on alone
        run.wait(timeout=30)
        end = time.monotonic() + 120
        while _marked(mark) and time.monotonic() < end:
            time.sleep(0.1)
        assert _marked(mark) == [], "the writer is still running after its run was killed"
    finally:
        if run.poll() is None:
            run.kill()
    report = json.loads((out / "report.json").read_text())
    assert report["totals"]["stop_reason"].startswith("aborted: the run's process ended before it closed")
    with open(out / "run.mcap", "rb") as f:                 # closed: opens as it is, no repair needed
        summary = make_reader(f).get_summary()
    assert summary is not None and summary.statistics.message_count > 0
    lines = (out / "can.log").read_text().splitlines()
    assert len(_frames(out)) == len(lines) > 10000
    assert report["totals"]["cycles"] > 500
