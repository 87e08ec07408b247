"""can-utils, an independent SocketCAN peer, against python-can on vcan0: cansend -> python-can, and
python-can -> candump -L, whose log python-can's LogReader reads back equal."""
from __future__ import annotations

import subprocess
import time

import can
import pytest

from .can_peer import RECV_WAIT, LineReader, frame_to_json, key
from .conftest import PEER_WAIT

pytestmark = pytest.mark.socketcan


def frame(id, data="", *, ext=False, rtr=False, err=False, fd=False, brs=False, dlc=None):
    return {"id": id, "ext": ext, "rtr": rtr, "err": err, "fd": fd, "brs": brs,
            "dlc": len(data) // 2 if dlc is None else dlc, "data": data}


# cansend's syntax beside the frame it stands for: 3 hex digits are an 11-bit id, 8 a 29-bit one,
# R a remote request, ## an FD frame whose next digit holds its flags (1 = bit-rate switch).
CANSEND = [
    ("123#DEADBEEF", frame(0x123, "deadbeef")),
    ("1ABCDEF0#0102", frame(0x1ABCDEF0, "0102", ext=True)),
    ("00000005#", frame(0x5, ext=True)),
    ("7FF#R", frame(0x7FF, rtr=True, dlc=0)),
    ("005#11.22.33", frame(0x005, "112233")),
    ("321##1" + "a5" * 16, frame(0x321, "a5" * 16, fd=True, brs=True)),
    ("322##0" + "01" * 12, frame(0x322, "01" * 12, fd=True)),
]

TO_CANDUMP = [
    can.Message(arbitration_id=0x181, data=bytes([0x37, 0x06, 0x10, 0x27, 0, 0]), is_extended_id=False),
    can.Message(arbitration_id=0x18FF50E5, data=b"\x01\x02\x03", is_extended_id=True),
    can.Message(arbitration_id=0x701, is_remote_frame=True, dlc=1, is_extended_id=False),
    can.Message(arbitration_id=0x080, data=b"", is_extended_id=False),
    can.Message(arbitration_id=0x0A0, data=bytes(range(48)), is_fd=True, bitrate_switch=True,
                is_extended_id=False),
]
ERROR_FRAME = can.Message(arbitration_id=0x080, data=bytes(8), is_error_frame=True, is_extended_id=False)
PROBE_ID, END_ID = 0x7AB, 0x7AC


def test_cansend_frames_reach_python_can(vcan0, can_utils):
    with can.Bus(interface="socketcan", channel=vcan0, fd=True) as bus:
        for text, _ in CANSEND:
            done = subprocess.run([can_utils["cansend"], vcan0, text], capture_output=True, text=True,
                                  timeout=PEER_WAIT)
            assert done.returncode == 0, f"cansend {text}: {done.stderr}"
        got = [bus.recv(timeout=RECV_WAIT) for _ in CANSEND]
    assert None not in got
    assert [key(frame_to_json(m)) for m in got] == [key(expected) for _, expected in CANSEND]
    assert {m.channel for m in got} == {vcan0}


def test_candump_log_of_python_can_frames_reads_back_equal(vcan0, can_utils, tmp_path):
    started = time.time()
    # every data frame, and error frames too (#FFFFFFFF: the error mask)
    dump = subprocess.Popen([can_utils["candump"], "-L", f"{vcan0},0:0,#FFFFFFFF"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        lines = LineReader(dump.stdout)
        with can.Bus(interface="socketcan", channel=vcan0, fd=True) as bus:
            _wait_until_listening(bus, lines, dump)
            for msg in [*TO_CANDUMP, ERROR_FRAME]:
                bus.send(msg)
            bus.send(can.Message(arbitration_id=END_ID, is_extended_id=False))
            logged = _lines_until(lines, f"{END_ID:03X}#")
    finally:
        dump.terminate()
        dump.wait(timeout=PEER_WAIT)
    finished = time.time()

    log = tmp_path / "candump.log"
    log.write_text("".join(line + "\n" for line in logged))
    read = list(can.LogReader(log))

    assert len(read) == len(TO_CANDUMP) + 1
    assert [key(frame_to_json(m)) for m in read[:-1]] == [key(frame_to_json(m)) for m in TO_CANDUMP]
    assert {m.channel for m in read[:-1]} == {vcan0}
    assert read[-1].is_error_frame
    stamps = [m.timestamp for m in read]
    assert stamps == sorted(stamps) and started <= stamps[0] and stamps[-1] <= finished  # absolute, in order


def _wait_until_listening(bus, lines: LineReader, dump) -> None:
    """candump says nothing when its socket is bound: send a probe until it logs one, then drain to the last."""
    deadline = time.monotonic() + PEER_WAIT
    while time.monotonic() < deadline:
        bus.send(can.Message(arbitration_id=PROBE_ID, is_extended_id=False))
        line = lines.next(0.5)
        if line is not None and f" {PROBE_ID:03X}#" in line:
            bus.send(can.Message(arbitration_id=END_ID, is_extended_id=False))
            _lines_until(lines, f"{END_ID:03X}#")  # the probes still queued end before this marker
            return
        if dump.poll() is not None:
            pytest.fail(f"candump exited with {dump.returncode}: {dump.stderr.read().strip()}", pytrace=False)
    pytest.fail(f"candump logged no probe frame within {PEER_WAIT:g} s", pytrace=False)


def _lines_until(lines: LineReader, marker: str) -> list[str]:
    got = []
    while True:
        line = lines.next(PEER_WAIT)
        if line is None:
            pytest.fail(f"candump output ended or stalled before the frame {marker}", pytrace=False)
        if f" {marker}" in line:
            return got
        got.append(line)
