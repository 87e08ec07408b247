"""python-can's socketcan interface on vcan0 between two processes: ids, data, flags and error frames."""
from __future__ import annotations

import json

import can
import pytest

from gateway.bus import open_bus

from .can_peer import RECV_WAIT, LineReader, frame_from_json, frame_to_json, key
from .conftest import PEER_WAIT

pytestmark = pytest.mark.socketcan


def frame(id, data="", *, ext=False, rtr=False, err=False, fd=False, brs=False, dlc=None):
    return {"id": id, "ext": ext, "rtr": rtr, "err": err, "fd": fd, "brs": brs,
            "dlc": len(data) // 2 if dlc is None else dlc, "data": data}


CLASSIC = [
    frame(0x123, "0102030405060708"),
    frame(0x1ABCDEF0, "beef", ext=True),
    frame(0x000),
    frame(0x7FF, rtr=True, dlc=4),
    # an error frame of class bus error beside a data frame with the same 11 bits: the flag tells them apart
    frame(0x080, "0000000000000000", err=True),
    frame(0x080, "00"),
    frame(0x00000080, "11", ext=True),
]

FD = [
    frame(0x321, bytes(range(64)).hex(), fd=True, brs=True),
    frame(0x1FFFFFFF, "00112233445566778899aabb", ext=True, fd=True),
    frame(0x100, "aa", fd=False),  # classic frames still pass on an FD socket
]


def _send_from_peer(peer, channel, frames, *extra):
    sender = peer("send", channel, *extra)
    out, err = sender.communicate("".join(json.dumps(f) + "\n" for f in frames), timeout=PEER_WAIT)
    assert sender.returncode == 0, err
    assert out.strip() == f"sent {len(frames)}"


def test_frames_sent_by_another_process_arrive_intact(vcan0, peer):
    with open_bus(f"socketcan:{vcan0}") as bus:  # the project's own way of opening a bus, on real SocketCAN
        _send_from_peer(peer, vcan0, CLASSIC)
        got = [bus.recv(timeout=RECV_WAIT) for _ in CLASSIC]
    assert None not in got
    assert [key(frame_to_json(m)) for m in got] == [key(f) for f in CLASSIC]
    assert {m.channel for m in got} == {vcan0}
    stamps = [m.timestamp for m in got]
    assert stamps == sorted(stamps) and stamps[0] > 0  # kernel receive times, in order


def test_frames_sent_here_reach_another_process(vcan0, peer):
    receiver = peer("recv", vcan0, str(len(CLASSIC)))
    lines = LineReader(receiver.stdout)
    assert lines.next(PEER_WAIT) == "ready", receiver.stderr.read() if receiver.poll() is not None else ""
    with can.Bus(interface="socketcan", channel=vcan0) as bus:
        for f in CLASSIC:
            bus.send(frame_from_json(f))
    got = [lines.next(PEER_WAIT) for _ in CLASSIC]
    assert receiver.wait(timeout=PEER_WAIT) == 0, receiver.stderr.read()
    assert None not in got
    received = [json.loads(line) for line in got]
    assert [key(r) for r in received] == [key(f) for f in CLASSIC]
    assert {r["channel"] for r in received} == {vcan0}


def test_can_fd_frames_cross_processes(vcan0, peer):
    with can.Bus(interface="socketcan", channel=vcan0, fd=True) as bus:
        _send_from_peer(peer, vcan0, FD, "--fd")
        got = [bus.recv(timeout=RECV_WAIT) for _ in FD]
    assert None not in got
    assert [key(frame_to_json(m)) for m in got] == [key(f) for f in FD]


def test_a_classic_socket_does_not_see_fd_frames(vcan0, peer):
    with can.Bus(interface="socketcan", channel=vcan0, fd=False) as bus:
        _send_from_peer(peer, vcan0, FD, "--fd")
        first = bus.recv(timeout=RECV_WAIT)
    # the kernel gives FD frames only to sockets that asked for them (CAN_RAW_FD_FRAMES)
    assert first is not None and key(frame_to_json(first)) == key(FD[2])


def test_vcan1_is_a_separate_bus(vcan0, vcan1):
    with can.Bus(interface="socketcan", channel=vcan0) as bus0, \
            can.Bus(interface="socketcan", channel=vcan1) as bus1, \
            can.Bus(interface="socketcan", channel=vcan1) as listener1:
        bus0.send(can.Message(arbitration_id=0x66, data=b"\x03", is_extended_id=False))
        bus1.send(can.Message(arbitration_id=0x55, data=b"\x01\x02", is_extended_id=False))
        bus1.send(can.Message(arbitration_id=0x56, data=b"", is_extended_id=False))
        got = [listener1.recv(timeout=RECV_WAIT) for _ in range(2)]
    assert None not in got
    # vcan0's frame went first; had it leaked onto vcan1 it would be the first one here
    assert [(m.arbitration_id, bytes(m.data), m.channel) for m in got] == [(0x55, b"\x01\x02", vcan1),
                                                                          (0x56, b"", vcan1)]
