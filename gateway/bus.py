"""Bus specs and opening python-can buses.

A bus spec is ``INTERFACE:CHANNEL[@BITRATE]`` (``virtual:rig0``, ``socketcan:vcan0``,
``pcan:PCAN_USBBUS1@500000``). It is parsed here and nowhere else; every command and API takes one.
"""
from __future__ import annotations

import re
from dataclasses import dataclass

import can

WALL_CLOCK = 1e9          # s: a frame's timestamp above this is the wall clock (2001 on), below it simulated time
_SPEC = re.compile(r"^(?P<interface>[A-Za-z0-9_]+):(?P<channel>[^@]+?)(?:@(?P<bitrate>[^@]*))?$")
_SI = {"": 1, "k": 1_000, "K": 1_000, "M": 1_000_000}


class BusSpecError(ValueError):
    """A bus spec that cannot be parsed or opened; the message is one line for the user."""


@dataclass(frozen=True)
class BusSpec:
    interface: str
    channel: str
    bitrate: int | None = None

    @classmethod
    def parse(cls, text: "str | BusSpec") -> "BusSpec":
        if isinstance(text, BusSpec):
            return text
        m = _SPEC.match(str(text).strip())
        if not m:
            raise BusSpecError(
                f"bus spec {text!r}: expected INTERFACE:CHANNEL[@BITRATE], e.g. virtual:rig0 or socketcan:vcan0@1000000")
        interface = m["interface"].lower()
        if interface not in can.VALID_INTERFACES:
            known = ", ".join(sorted(can.VALID_INTERFACES))
            raise BusSpecError(f"bus spec {text!r}: unknown interface {interface!r} (python-can knows: {known})")
        bitrate = None
        if m["bitrate"] is not None:
            bitrate = parse_bitrate(m["bitrate"], f"bus spec {text!r}: ")
        return cls(interface, m["channel"], bitrate)

    def __str__(self) -> str:
        return f"{self.interface}:{self.channel}" + (f"@{self.bitrate}" if self.bitrate else "")


def parse_bitrate(raw: str, where: str = "") -> int:
    """'1000000', '500k', '1M' → bit/s; ``where`` prefixes the refusal (e.g. the bus spec it came in)."""
    m = re.fullmatch(r"(\d+(?:\.\d+)?)([kKM]?)(?:bit/s|bps)?", raw.strip())
    if not m:
        raise BusSpecError(f"{where}bitrate {raw!r} is not a number (e.g. 1000000, 500k, 1M)")
    value = int(round(float(m[1]) * _SI[m[2]]))
    if not 5_000 <= value <= 8_000_000:
        raise BusSpecError(f"{where}bitrate {value} bit/s is outside 5 kbit/s .. 8 Mbit/s")
    return value


class FrameSender:
    """Sends frames through one Message object it reuses: every bus copies or serialises a frame inside send(),
    and building a Message per frame was a measurable share of a lockstep cycle."""

    def __init__(self, bus: can.BusABC):
        self.bus = bus
        self.msg = can.Message(is_extended_id=False, check=False)

    def send(self, cob_id: int, data: bytes, timestamp: float) -> can.Message:
        msg = self.msg
        msg.arbitration_id = cob_id
        msg.data = data
        msg.dlc = len(data)
        msg.timestamp = timestamp
        self.bus.send(msg)
        return msg


def open_bus(spec: "str | BusSpec", *, receive_own_messages: bool = False, wire_clock: str = "wall",
             stuffing: str = "exact", **kwargs) -> can.BusABC:
    """Open a python-can bus for a spec.

    On ``virtual``, timestamps given by the sender are kept (``preserve_timestamps``) so lockstep runs stamp
    frames in simulated time: every frame sent through such a bus must carry its timestamp. A bitrate on
    ``virtual`` adds the wire-time model (gateway.wire) on ``wire_clock`` ("sim" in lockstep, "wall" in real
    time); elsewhere the bitrate goes to the interface.
    """
    spec = BusSpec.parse(spec)
    options = dict(kwargs)
    if spec.interface == "virtual":
        options.setdefault("preserve_timestamps", True)
    elif spec.bitrate is not None:
        options.setdefault("bitrate", spec.bitrate)
    try:
        if spec.interface == "virtual":
            from gateway.lean_virtual import LeanVirtualBus
            bus = LeanVirtualBus(channel=spec.channel, receive_own_messages=receive_own_messages, **options)
        else:
            bus = can.Bus(interface=spec.interface, channel=spec.channel,
                          receive_own_messages=receive_own_messages, **options)
        if spec.interface == "virtual" and spec.bitrate:
            from gateway.wire import WiredBus, wire_for
            bus = WiredBus(bus, wire_for(spec.channel, spec.bitrate, stuffing, wire_clock))
        return bus
    except (can.CanError, OSError, ImportError, ValueError, NotImplementedError) as exc:
        reason = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise BusSpecError(f"bus {spec}: cannot open: {reason}{_hint(spec, exc)}") from exc


def _hint(spec: BusSpec, exc: Exception) -> str:
    import errno
    code = getattr(exc, "errno", None) or getattr(exc.__cause__, "errno", None)
    if spec.interface == "socketcan":
        if code == errno.EAFNOSUPPORT:
            return " (this kernel has no SocketCAN: run inside the VM, python tools/vcan_vm.py -- hil ...)"
        if code == errno.ENODEV:
            return (f" (no interface {spec.channel}: sudo ip link add dev {spec.channel} type vcan && "
                    f"sudo ip link set up {spec.channel})")
    return ""
