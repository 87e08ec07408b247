"""Seam frames from the bus: the seam sensor's two TPDOs decoded into SensorFrame (SI units).

    decoder = SeamFrameDecoder(node=0x20)
    decoder.listen(master)                  # master.listen on TPDO1 and TPDO2 of the sensor
    sync_sensor_clock(master, 0x20)         # after master.start(): capture times on the master's clock
    for frame in decoder.take(): ...

The layout is the sensor's default mapping (drives/seam_sensor.py, drives/eds/seam_sensor.eds): TPDO1
lateral INT16 µm, height INT16 µm, quality U8 %, status U8, sequence U16; TPDO2 capture time U32 µs,
sequence U16, gap U16 µm. A frame is complete when both halves with the same sequence are in. The
sequence (16 bit) and the capture time (32 bit µs) are unwrapped, so they keep counting over hours.
"""
from __future__ import annotations

import struct
from dataclasses import dataclass

from drives.seam_sensor import (JOINT_SHIFT, NO_VALUE, STATUS_MEASURING, STATUS_OUT_OF_VIEW, STATUS_PLAYBACK,
                                STATUS_VALID)

_T1 = struct.Struct("<hhBBH")
_T2 = struct.Struct("<IHH")


class SeamFrameError(ValueError):
    """A seam-sensor frame that does not match the layout; one line."""


@dataclass(frozen=True)
class SensorFrame:
    """One decoded seam frame; lengths in m, times in s."""
    seq: int                  # unwrapped profile counter
    t_capture: float          # s, the sensor clock at capture (the master's clock once synchronised)
    rx_time: float            # s, timestamp of the second half on the bus
    lateral: float            # m, measuring frame y (nan if invalid)
    height: float             # m, measuring frame z (nan if invalid)
    quality: float            # 0..1
    valid: bool
    measuring: bool           # False: the sensor was not measuring (start-up frame, laser off)
    out_of_view: bool
    playback: bool
    joint_type: int
    gap: float                # m


class SeamFrameDecoder:
    """Pairs the sensor's TPDO1 and TPDO2 into SensorFrames. Keeps what is complete until ``take()``."""

    def __init__(self, node: int = 0x20, *, cob_ids: tuple[int, int] | None = None):
        self.node = node
        self.cob_ids = cob_ids or (0x180 + node, 0x280 + node)
        self._half: dict[int, tuple] = {}     # seq16 -> TPDO1 fields
        self._ready: list[SensorFrame] = []
        self._seq_base = None
        self._seq_last = None
        self._t_last = None                   # last raw capture time (µs) and its unwrapped value
        self._t_unwrapped = 0
        self.errors: list[str] = []
        self.count = 0

    def listen(self, master) -> "SeamFrameDecoder":
        master.listen(self.cob_ids[0], lambda msg: self.feed(msg.arbitration_id, bytes(msg.data), msg.timestamp))
        master.listen(self.cob_ids[1], lambda msg: self.feed(msg.arbitration_id, bytes(msg.data), msg.timestamp))
        return self

    def feed(self, cob_id: int, data: bytes, timestamp: float = 0.0) -> SensorFrame | None:
        """One CAN frame of the sensor; returns the SensorFrame it completes, if any. A frame of the wrong
        length is kept in ``errors`` (one line each) and skipped."""
        if cob_id == self.cob_ids[0]:
            if len(data) != _T1.size:
                self.errors.append(f"node {self.node}: TPDO1 of {len(data)} bytes, expected {_T1.size}")
                return None
            lat, h, qual, status, seq = _T1.unpack(data)
            self._half[seq] = (lat, h, qual, status)
            return None
        if cob_id != self.cob_ids[1]:
            return None
        if len(data) != _T2.size:
            self.errors.append(f"node {self.node}: TPDO2 of {len(data)} bytes, expected {_T2.size}")
            return None
        stamp, seq, gap = _T2.unpack(data)
        first = self._half.pop(seq, None)
        if first is None:
            self.errors.append(f"node {self.node}: TPDO2 of sequence {seq} without its TPDO1")
            return None
        if len(self._half) > 8:               # halves whose partner never came
            self._half.clear()
        lat, h, qual, status = first
        valid = bool(status & STATUS_VALID) and lat != NO_VALUE and h != NO_VALUE
        frame = SensorFrame(
            seq=self._unwrap_seq(seq), t_capture=self._unwrap_time(stamp) * 1e-6, rx_time=float(timestamp),
            lateral=lat * 1e-6 if valid else float("nan"), height=h * 1e-6 if valid else float("nan"),
            quality=qual / 100.0, valid=valid, measuring=bool(status & STATUS_MEASURING),
            out_of_view=bool(status & STATUS_OUT_OF_VIEW), playback=bool(status & STATUS_PLAYBACK),
            joint_type=status >> JOINT_SHIFT, gap=gap * 1e-6)
        self._ready.append(frame)
        self.count += 1
        return frame

    def _unwrap_seq(self, seq: int) -> int:
        if self._seq_last is None:
            self._seq_last = self._seq_base = seq
            return seq
        step = (seq - self._seq_last) & 0xFFFF
        if step > 0x8000:                     # an older frame (reordered): count it back
            step -= 0x10000
        self._seq_last = seq
        self._seq_base += step
        return self._seq_base

    def _unwrap_time(self, stamp: int) -> int:
        if self._t_last is None:
            self._t_last, self._t_unwrapped = stamp, stamp
            return stamp
        step = (stamp - self._t_last) & 0xFFFFFFFF
        if step > 0x80000000:
            step -= 0x100000000
        self._t_last = stamp
        self._t_unwrapped += step
        return self._t_unwrapped

    def take(self) -> list[SensorFrame]:
        """The frames completed since the last call, in arrival order."""
        out, self._ready = self._ready, []
        return out


def sync_sensor_clock(master, node: int = 0x20) -> None:
    """Set the sensor's clock (0x1013) to the master's time, so capture times read on the master's clock.

    Call it between cycles after ``master.start()``: in lockstep no SYNC passes during the SDO write, so
    both clocks stand still and the offset is exact; in real time it is off by the SDO round trip.
    """
    from gateway.sdo_client import SdoError

    us = int(round(master.t * 1e6)) & 0xFFFFFFFF
    try:
        master.sdo(node).download(0x1013, 0, struct.pack("<I", us))
    except SdoError as exc:
        raise SeamFrameError(f"node {node}: setting the seam sensor clock 0x1013: {exc}") from None
