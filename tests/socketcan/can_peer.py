"""A python-can peer in its own process, for tests that need two processes on one bus.

    python can_peer.py recv CHANNEL COUNT [--fd]   prints `ready`, then COUNT received frames as JSON lines
    python can_peer.py send CHANNEL [--fd]         sends each JSON frame read from stdin, then prints `sent N`

A frame as JSON: {"id", "ext", "rtr", "err", "fd", "brs", "dlc", "data" (hex), and on receipt "channel", "t"}.
"""
from __future__ import annotations

import json
import queue
import sys
import threading
from pathlib import Path

PEER_SCRIPT = Path(__file__).resolve()
RECV_WAIT = 60.0  # s for each frame; only a bound for a broken test, the VM is slow


def frame_to_json(msg) -> dict:
    return {"id": msg.arbitration_id, "ext": msg.is_extended_id, "rtr": msg.is_remote_frame,
            "err": msg.is_error_frame, "fd": msg.is_fd, "brs": msg.bitrate_switch, "dlc": msg.dlc,
            "data": bytes(msg.data).hex(), "channel": msg.channel, "t": msg.timestamp}


def frame_from_json(d: dict):
    import can
    return can.Message(arbitration_id=d["id"], is_extended_id=d["ext"], is_remote_frame=d["rtr"],
                       is_error_frame=d["err"], is_fd=d["fd"], bitrate_switch=d["brs"], dlc=d["dlc"],
                       data=bytes.fromhex(d["data"]) if not d["rtr"] else None)


def key(d: dict) -> tuple:
    """What must survive the trip: identifier, its kind, the flags, length and bytes."""
    return (d["id"], d["ext"], d["rtr"], d["err"], d["fd"], d["brs"], d["dlc"], d["data"])


class LineReader:
    """Lines of a child's stdout as they come, each with a bound on the wait (a thread does the blocking)."""

    def __init__(self, stream):
        self._lines: queue.Queue = queue.Queue()
        threading.Thread(target=self._pump, args=(stream,), daemon=True).start()

    def _pump(self, stream) -> None:
        for line in stream:
            self._lines.put(line.rstrip("\n"))
        self._lines.put(None)  # end of output

    def next(self, timeout: float) -> str | None:
        """The next line; None at the end of the output or when nothing came within timeout (s)."""
        try:
            return self._lines.get(timeout=timeout)
        except queue.Empty:
            return None


def _bus(channel: str, fd: bool):
    import can
    return can.Bus(interface="socketcan", channel=channel, fd=fd)


def _recv(channel: str, count: int, fd: bool) -> int:
    with _bus(channel, fd) as bus:
        print("ready", flush=True)
        for _ in range(count):
            msg = bus.recv(timeout=RECV_WAIT)
            if msg is None:
                print(f"can_peer: nothing received on {channel} within {RECV_WAIT:g} s", file=sys.stderr)
                return 1
            print(json.dumps(frame_to_json(msg)), flush=True)
    return 0


def _send(channel: str, fd: bool) -> int:
    sent = 0
    with _bus(channel, fd) as bus:
        for line in sys.stdin:
            if line.strip():
                bus.send(frame_from_json(json.loads(line)))
                sent += 1
    print(f"sent {sent}", flush=True)
    return 0


def main(argv: list[str]) -> int:
    fd = "--fd" in argv
    args = [a for a in argv if a != "--fd"]
    if len(args) == 3 and args[0] == "recv":
        return _recv(args[1], int(args[2]), fd)
    if len(args) == 2 and args[0] == "send":
        return _send(args[1], fd)
    print("usage: can_peer.py recv CHANNEL COUNT [--fd] | send CHANNEL [--fd]", file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
