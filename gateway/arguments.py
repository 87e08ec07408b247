"""Argument types the `hil` commands share (argparse ``type=`` callables): each refuses a bad value with one line."""
from __future__ import annotations

import argparse
import math
import re


def node_id(text: str) -> int:
    """'3', '0x20' → a CANopen node id 1..127."""
    try:
        n = int(text, 0)
    except ValueError:
        raise argparse.ArgumentTypeError(f"node id {text!r} is not a number") from None
    if not 1 <= n <= 127:
        raise argparse.ArgumentTypeError(f"node id {n} is outside 1..127")
    return n


def node_list(text: str) -> tuple[int, ...]:
    """'1-6', '1,2,3', '1-3,5' → node ids."""
    nodes: list[int] = []
    for part in text.split(","):
        m = re.fullmatch(r"(\d+)(?:-(\d+))?", part.strip())
        if not m:
            raise argparse.ArgumentTypeError(f"{text!r}: nodes are ids or ranges, e.g. 1-6 or 1,2,5")
        a, b = int(m[1]), int(m[2] or m[1])
        if not (1 <= a <= b <= 127):
            raise argparse.ArgumentTypeError(f"{text!r}: node ids must lie in 1..127, ranges low-high")
        nodes.extend(range(a, b + 1))
    return tuple(sorted(set(nodes)))


def duration(text: str) -> float:
    """'1ms', '2 ms', '500us', '0.001', '0.001s' → seconds (> 0)."""
    m = re.fullmatch(r"\s*(\d+(?:\.\d+)?)\s*(ms|us|µs|s)?\s*", text)
    if not m:
        raise argparse.ArgumentTypeError(f"{text!r} is not a duration (e.g. 1ms, 2ms, 500us, 0.001)")
    value = float(m[1]) * {None: 1.0, "s": 1.0, "ms": 1e-3, "us": 1e-6, "µs": 1e-6}[m[2]]
    if value <= 0:
        raise argparse.ArgumentTypeError(f"{text!r} must be > 0")
    return value


def positive(what: str, unit: str, maximum: float = math.inf):
    """A positive number of ``unit`` (at most ``maximum``), named ``what`` in its refusal."""
    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{what} {text!r} is not a number of {unit}") from None
        if not (math.isfinite(v) and v > 0):
            raise argparse.ArgumentTypeError(f"{what} {text} {unit} must be positive")
        if v > maximum:
            raise argparse.ArgumentTypeError(f"{what} {v:g} {unit} is outside 0..{maximum:g} {unit}")
        return v
    return parse


def bitrate(text: str) -> int:
    from gateway.bus import BusSpecError, parse_bitrate
    try:
        return parse_bitrate(text)
    except BusSpecError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def bus_spec(text: str) -> str:
    from gateway.bus import BusSpec, BusSpecError
    try:
        return str(BusSpec.parse(text))
    except BusSpecError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
