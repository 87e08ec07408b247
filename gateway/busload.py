"""Bus load of a cyclic configuration, from its PDO maps and the frame-length formula (DESIGN.md §2)."""
from __future__ import annotations

from dataclasses import dataclass

from gateway.pdo_layout import Layout
from gateway.protocol.framelen import frame_bits

# SYNC without counter (0 bytes), heartbeats of 1 byte
SYNC_BYTES = 0
HEARTBEAT_BYTES = 1


@dataclass(frozen=True)
class BusLoad:
    axes: int
    cycle: float              # s
    bitrate: int              # bit/s
    frames: tuple[tuple[str, int, int], ...]   # (what, data bytes, count per cycle)
    heartbeat_period: float   # s, 0 = none
    bits_nominal: float       # per cycle, heartbeats averaged in
    bits_worst: float

    @property
    def load_nominal(self) -> float:
        return self.bits_nominal / (self.bitrate * self.cycle)

    @property
    def load_worst(self) -> float:
        return self.bits_worst / (self.bitrate * self.cycle)

    @property
    def fits(self) -> bool:
        """Every frame of a cycle, worst-case stuffing, inside the cycle."""
        return self.load_worst <= 1.0

    def max_axes(self) -> int:
        n = 0
        while n < 64 and _with_axes(self, n + 1).fits:
            n += 1
        return n


def compute(layout: Layout, axes: int, cycle: float, bitrate: int, heartbeat_period: float = 0.1) -> BusLoad:
    rx, tx = layout.frames_per_cycle()
    frames = [("SYNC", SYNC_BYTES, 1)]
    frames += [(f"RPDO{p.number}", p.length, axes) for p in layout.rpdos]
    frames += [(f"TPDO{p.number}", p.length, axes) for p in layout.tpdos]
    return _load(axes, cycle, bitrate, tuple(frames), heartbeat_period)


def _load(axes, cycle, bitrate, frames, heartbeat_period) -> BusLoad:
    hb = axes * cycle / heartbeat_period if heartbeat_period > 0 else 0.0
    nominal = sum(frame_bits(n) * c for _, n, c in frames) + hb * frame_bits(HEARTBEAT_BYTES)
    worst = sum(frame_bits(n, stuffing=True) * c for _, n, c in frames) \
        + hb * frame_bits(HEARTBEAT_BYTES, stuffing=True)
    return BusLoad(axes, cycle, bitrate, frames, heartbeat_period, nominal, worst)


def _with_axes(load: BusLoad, axes: int) -> BusLoad:
    frames = tuple((name, n, 1 if name == "SYNC" else axes) for name, n, _ in load.frames)
    return _load(axes, load.cycle, bitrate=load.bitrate, frames=frames, heartbeat_period=load.heartbeat_period)


def _with(load: BusLoad, *, cycle=None, axes=None) -> BusLoad:
    base = _with_axes(load, axes) if axes is not None else load
    return _load(base.axes, cycle or base.cycle, base.bitrate, base.frames, base.heartbeat_period)


def render(load: BusLoad) -> str:
    """The table and verdict `hil busload` prints."""
    us = 1e6 / load.bitrate
    lines = [f"{load.axes} axes, cycle {load.cycle * 1e3:g} ms, {load.bitrate / 1e3:g} kbit/s",
             f"{'frame':<10}{'bytes':>6}{'count':>7}{'bits':>7}{'worst':>7}{'µs/cycle':>10}{'worst µs':>10}"]
    for name, n, count in load.frames:
        b, w = frame_bits(n), frame_bits(n, stuffing=True)
        lines.append(f"{name:<10}{n:>6}{count:>7}{b:>7}{w:>7}{b * count * us:>10.1f}{w * count * us:>10.1f}")
    if load.heartbeat_period > 0:
        lines.append(f"{'heartbeat':<10}{HEARTBEAT_BYTES:>6}{'':>7}{frame_bits(1):>7}{frame_bits(1, stuffing=True):>7}"
                     f"   every {load.heartbeat_period * 1e3:g} ms per node, averaged in")
    lines.append(f"per cycle: {load.bits_nominal:.0f} bits nominal = {load.load_nominal:.0%} of the cycle, "
                 f"{load.bits_worst:.0f} bits with worst-case stuffing = {load.load_worst:.0%}")
    if load.fits:
        lines.append("fits: every frame of a cycle is on the wire within the cycle, even with worst-case stuffing")
    else:
        lines.append(f"does NOT fit: the cycle needs {load.bits_worst * us / 1e3:.2f} ms of wire in the worst case; "
                     f"this bus carries {load.max_axes()} axes at this cycle. Ways out:")
        for factor in (2, 4):
            alt = _with(load, cycle=load.cycle * factor)
            lines.append(f"  - a {alt.cycle * 1e3:g} ms cycle (the drives interpolate between set-points, 0x60C2): "
                         f"{alt.load_worst:.0%} worst case" + ("" if alt.fits else ", still too much"))
        half = (load.axes + 1) // 2
        alt = _with(load, axes=half)
        lines.append(f"  - two buses of {half} axes: {alt.load_worst:.0%} worst case each"
                     + ("" if alt.fits else ", still too much"))
    return "\n".join(lines)
