"""can.log of a run: candump -l lines that python-can's LogReader reads back to the frames the tap was given."""
from __future__ import annotations

import re
import shutil
import subprocess

import can
import pytest

from gateway.record import RecordError
from gateway.record.canlog import CanLog
from gateway.record.synthetic import SyntheticSpec, record_synthetic

EPOCH = 1_700_000_000
# can-utils' log line: "(sec.usec) iface ID#DATA" plus the optional direction of candump -x / log2asc
LINE = re.compile(r"^\((\d+)\.(\d{6})\) (\S+) ([0-9A-F]{3}|[0-9A-F]{8})#([0-9A-F]{0,16}) ([RT])$")


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    folder, fed = record_synthetic(tmp_path_factory.mktemp("canlog") / "run", SyntheticSpec(cycles=600),
                                   bitrate=1_000_000, epoch=EPOCH, plots=False)
    return folder, fed


def test_log_reads_back_equal_to_the_frames_given(run):
    folder, fed = run
    got = list(can.LogReader(folder / "can.log"))
    given = fed["frame"]
    assert len(got) == len(given) > 600 * 13
    for m, (msg, rx) in zip(got, given):
        assert m.arbitration_id == msg.arbitration_id
        assert m.is_extended_id == msg.is_extended_id
        assert bytes(m.data) == bytes(msg.data)
        assert m.is_rx == rx
        assert m.channel == "can0"
        # the epoch plus the run's time, to the microsecond candump writes
        assert m.timestamp == pytest.approx(EPOCH + msg.timestamp, abs=0.6e-6)


def test_lines_have_the_can_utils_log_format_and_monotonic_time(run):
    folder, fed = run
    assert all(a[0].timestamp <= b[0].timestamp for a, b in zip(fed["frame"], fed["frame"][1:]))
    text = (folder / "can.log").read_text()
    assert text.endswith("\n")
    last = -1
    directions = set()
    for line in text.splitlines():
        m = LINE.match(line)
        assert m, line
        us = int(m[1]) * 1_000_000 + int(m[2])
        assert us >= last
        last = us
        directions.add(m[6])
    assert directions == {"R", "T"}


def test_log2asc_of_can_utils_reads_every_line(run, tmp_path):
    # log2asc parses the log with canplayer's line format and keeps the direction (Rx/Tx)
    folder, fed = run
    tool = shutil.which("log2asc")
    assert tool, "can-utils' log2asc is needed (apt-get install can-utils)"
    out = tmp_path / "run.asc"
    subprocess.run([tool, "-I", str(folder / "can.log"), "-O", str(out), "can0"], check=True, timeout=60)
    rows = [ln for ln in out.read_text().splitlines() if re.match(r"^\s*\d+\.\d+\s+\d+\s+[0-9A-Fa-f]+x?\s+(Rx|Tx)", ln)]
    assert len(rows) == len(fed["frame"])
    assert sum(" Rx " in r for r in rows) == sum(rx for _, rx in fed["frame"])


def test_frames_stamped_backwards_are_held_and_counted(tmp_path):
    log = CanLog(tmp_path / "can.log", epoch_us=0, flush_seconds=0.0)
    for ts in (1.0, 1.0005, 0.9, 1.001):
        log.frame(can.Message(timestamp=ts, arbitration_id=0x181, is_extended_id=False, data=b"\x01"), True)
    log.close()
    stamps = [m.timestamp for m in can.LogReader(tmp_path / "can.log")]
    assert stamps == pytest.approx([1.0, 1.0005, 1.0005, 1.001], abs=1e-7)
    assert log.clamped == 1


def test_remote_fd_and_extended_frames_round_trip(tmp_path):
    frames = [
        (can.Message(timestamp=0.1, arbitration_id=0x701, is_extended_id=False, is_remote_frame=True, dlc=1), False),
        (can.Message(timestamp=0.2, arbitration_id=0x1ABCDEF0, is_extended_id=True, data=b"\xde\xad"), True),
        (can.Message(timestamp=0.3, arbitration_id=0x123, is_extended_id=False, is_fd=True, bitrate_switch=True,
                     data=bytes(range(12))), False),
        (can.Message(timestamp=0.4, arbitration_id=0x080, is_extended_id=False, data=b""), False),
    ]
    log = CanLog(tmp_path / "can.log", channel="vcan0", epoch_us=0)
    for msg, rx in frames:
        log.frame(msg, rx)
    log.close()
    got = list(can.LogReader(tmp_path / "can.log"))
    assert len(got) == 4
    assert got[0].is_remote_frame and got[0].dlc == 1 and got[0].arbitration_id == 0x701 and not got[0].is_rx
    assert got[1].is_extended_id and got[1].arbitration_id == 0x1ABCDEF0 and bytes(got[1].data) == b"\xde\xad"
    assert got[2].is_fd and got[2].bitrate_switch and bytes(got[2].data) == bytes(range(12))
    assert got[3].arbitration_id == 0x080 and got[3].dlc == 0
    assert all(m.channel == "vcan0" for m in got)


def test_lines_reach_the_file_only_when_a_flush_is_due(tmp_path):
    path = tmp_path / "can.log"
    log = CanLog(path, flush_seconds=0.01)
    msg = can.Message(timestamp=0.0, arbitration_id=0x181, is_extended_id=False, data=b"\x00")
    sizes = []
    for k in range(25):
        msg.timestamp = k * 1e-3
        log.frame(msg, True)
        log.mark(k * 1e-3)
        sizes.append(path.stat().st_size)
    # written at t = 0, 10 and 20 ms (the first mark, then every 10 ms of run time), whole lines each time
    grows = [k for k in range(25) if sizes[k] != (sizes[k - 1] if k else 0)]
    assert grows == [0, 10, 20]
    assert path.read_text().count("\n") == 21
    log.close()
    assert path.read_text().count("\n") == 25


def test_bad_options_are_one_line_errors(tmp_path):
    with pytest.raises(RecordError, match="channel"):
        CanLog(tmp_path / "a.log", channel="can 0")
    with pytest.raises(RecordError, match="flush interval"):
        CanLog(tmp_path / "b.log", flush_seconds=-1)
    (tmp_path / "c.log").write_text("")
    with pytest.raises(RecordError, match="cannot create"):
        CanLog(tmp_path / "c.log")


def test_wall_clock_boot_frames_come_before_the_run_clock_cycles(tmp_path):
    import time
    # a master stamps its boot-up SDO traffic by the wall clock and its cycles by simulated time
    log = CanLog(tmp_path / "can.log")
    now = time.time()
    for k in range(3):
        log.frame(can.Message(timestamp=now + 0.01 * k, arbitration_id=0x601, is_extended_id=False, data=bytes(8)),
                  False)
    for k in range(3):
        log.frame(can.Message(timestamp=0.001 * k, arbitration_id=0x080, is_extended_id=False, data=b""), False)
    log.close()
    got = [m.timestamp for m in can.LogReader(tmp_path / "can.log")]
    epoch = log.epoch_us / 1e6
    assert epoch == int(epoch) and epoch >= now + 0.02            # whole seconds, after the boot-up
    assert got[:3] == pytest.approx([now, now + 0.01, now + 0.02], abs=1e-6)
    assert got[3:] == pytest.approx([epoch, epoch + 0.001, epoch + 0.002], abs=1e-6)
    assert log.clamped == 0


def test_flagged_rows_log_as_the_frames_they_stand_for(tmp_path):
    msgs = [(can.Message(timestamp=0.001, arbitration_id=0x201, is_extended_id=False, data=bytes(range(8))), False),
            (can.Message(timestamp=0.001, arbitration_id=0x080, is_extended_id=False, data=b""), False),
            (can.Message(timestamp=0.001, arbitration_id=0x181, is_extended_id=False, data=b"\x37\x12"), True),
            (can.Message(timestamp=0.002, arbitration_id=0x1ABCDEF0, is_extended_id=True, data=b"\x01"), True)]
    one, rows = CanLog(tmp_path / "a.log", epoch_us=0), CanLog(tmp_path / "b.log", epoch_us=0)
    for msg, rx in msgs:
        one.frame(msg, rx)
    EXT, RX = 1, 2
    rows.frames_flagged([(m.timestamp, m.arbitration_id, (EXT if m.is_extended_id else 0) | (RX if rx else 0), m.dlc,
                          bytes(m.data).ljust(8, b"\0")) for m, rx in msgs], EXT, RX)
    assert rows.take_cycle_counts() == one.take_cycle_counts()
    one.close()
    rows.close()
    assert (tmp_path / "b.log").read_text() == (tmp_path / "a.log").read_text()
