"""`hil replay`: a log onto a bus with its timing and filters, and a run's can.log against the plant alone."""
import threading

import can
import pytest

from gateway.cli import main
from gateway.replay import ReplayOptions, is_master_frame, is_tpdo, replay
from gateway.rig import Rig, RunOptions
from programs import program
from shared_recordings import SHARED


SHORT = program("short", """
  - MOVJ: {pose: {xyz: [1100, -100, 450], rpy: [180, -25, 180]}}
  - MOVL: {pose: {xyz: [1100, -60, 450], rpy: [180, -25, 180]}, speed: 100}
""")


@pytest.fixture(scope="module")
def run_log(tmp_path_factory):
    """The can.log of a short run (both tests below replay it; neither changes it)."""
    folder = tmp_path_factory.mktemp("replay")
    program = folder / "short.yaml"
    program.write_text(SHORT)
    result = Rig(RunOptions(program=program, out=folder / "run", extra_cycles=50)).run()
    assert result.stop_reason is None
    return folder / "run" / "can.log"


def test_a_runs_can_log_replayed_against_the_plant_reproduces_the_drives_tpdos(run_log, capsys):
    log = run_log
    code = main(["replay", str(log), "--plant", "--compare"])
    out = capsys.readouterr().out
    assert code == 0, out
    assert "TPDOs of nodes 1–6 identical to the log" in out
    # and independently: the TPDOs of the log, frame for frame
    original = [(m.arbitration_id, bytes(m.data)) for m in can.LogReader(str(log)) if is_tpdo(m.arbitration_id)]
    again = replay(ReplayOptions(log=log, plant=True)).tpdos
    assert len(original) > 6 * 1000
    assert sorted(original) == sorted(again)


def test_tpdos_of_devices_the_plant_has_not_are_left_out_of_the_comparison_and_counted(run_log, tmp_path, capsys):
    # a tracked run's log also holds the seam sensor's TPDOs (node 0x20): the replayed plant has the drives only
    lines = run_log.read_text().splitlines(keepends=True)
    channel = lines[0].split()[1]
    mixed, sensor = [], 0
    for k, line in enumerate(lines):
        mixed.append(line)
        if k >= 100 and k % 50 == 0:           # a sensor frame stamped as the frame before it
            mixed.append(f"{line.split()[0]} {channel} 1A0#0080008000000000 R\n")
            sensor += 1
    log = tmp_path / "with_sensor.log"
    log.write_text("".join(mixed))
    original = [(m.arbitration_id, bytes(m.data)) for m in can.LogReader(str(log))
                if is_tpdo(m.arbitration_id) and m.arbitration_id != 0x1A0]
    code = main(["replay", str(log), "--plant", "--compare"])
    out = capsys.readouterr().out
    assert code == 0, out
    assert f"all {len(original)} TPDOs of nodes 1–6 identical to the log" in out
    assert f"the log's TPDOs {sensor} of node 32 (0x20)" in out


def test_replay_onto_a_bus_keeps_order_filters_and_spacing():
    asc = SHARED / "can" / "python-can__issue_1256.asc"
    frames = [m for m in can.ASCReader(str(asc), relative_timestamp=False) if not m.is_error_frame]
    ids = sorted({m.arbitration_id for m in frames})
    keep = ids[0]
    listener = can.Bus(interface="virtual", channel="replay-test")
    got = []
    stop = threading.Event()

    def listen():
        while not stop.is_set():
            m = listener.recv(0.05)
            if m is not None:
                got.append(m)
    th = threading.Thread(target=listen)
    th.start()
    try:
        # the first 0.5 s of the log at 2x speed, only one COB-ID
        result = replay(ReplayOptions(log=asc, bus="virtual:replay-test", speed=2.0, include=((keep, keep),)))
    finally:
        stop.set()
        th.join()
        listener.shutdown()
    want = [m for m in frames if m.arbitration_id == keep]
    assert result.frames == len(want) == len(got)
    assert [bytes(m.data) for m in got] == [bytes(m.data) for m in want]
    # spacing: the log's intervals, halved (scheduling slack allowed, but no bunching)
    span_log = want[-1].timestamp - want[0].timestamp
    span_rx = got[-1].timestamp - got[0].timestamp
    assert 0.4 * span_log <= span_rx <= 0.7 * span_log


def test_master_side_is_what_a_canopen_master_sends():
    assert all(is_master_frame(c) for c in (0x000, 0x080, 0x201, 0x37F, 0x401, 0x57F, 0x601, 0x67F))
    assert not any(is_master_frame(c) for c in (0x081, 0x181, 0x281, 0x381, 0x481, 0x581, 0x701, 0x1A0))
