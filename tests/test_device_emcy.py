"""EMCY frames, error register 0x1001 and the pre-defined error field 0x1003 of our device."""
import struct

import pytest

from device_rig import DeviceRig

NODE = 4


@pytest.fixture
def rig():
    r = DeviceRig(NODE, "emcy")
    r.dev.power_on()
    r.frames()
    yield r.dev, r.frames, r.sdo, r.clock
    r.close()


def history(dev):
    n = dev.values[(0x1003, 0)]
    return [dev.values[(0x1003, s)] for s in range(1, n + 1)]


def test_emcy_frames_register_and_history(rig):
    dev, frames, sdo, _ = rig
    dev.emcy(0x8611, b"\x01\x02")
    assert frames() == [(0x084, bytes([0x11, 0x86, 0x21, 0x01, 0x02, 0, 0, 0]))]   # generic + device profile
    dev.emcy(0x3210)
    assert frames() == [(0x084, bytes([0x10, 0x32, 0x25, 0, 0, 0, 0, 0]))]         # + voltage
    assert dev.values[(0x1001, 0)] == 0x25
    assert history(dev) == [0x3210, 0x8611]                                           # newest first
    # the history as a master reads it
    assert sdo([0x40, 0x03, 0x10, 0x01, 0, 0, 0, 0]) == [
        (0x584, bytes([0x43, 0x03, 0x10, 0x01]) + struct.pack("<I", 0x3210))]
    dev.emcy_clear()
    assert frames() == [(0x084, bytes(8))]                                            # error reset / no error
    assert dev.values[(0x1001, 0)] == 0 and history(dev) == [0x3210, 0x8611]        # history stays
    assert sdo([0x2F, 0x03, 0x10, 0x00, 0, 0, 0, 0]) == [(0x584, bytes([0x60, 0x03, 0x10, 0, 0, 0, 0, 0]))]
    assert history(dev) == [] and dev.values[(0x1003, 1)] == 0


def test_history_keeps_the_newest_eight(rig):
    dev, frames, _, _ = rig
    codes = [0x2310, 0x3210, 0x3220, 0x4210, 0x5441, 0x6320, 0x7300, 0x8130, 0x8611, 0x8612]
    for c in codes:
        dev.emcy(c)
    assert history(dev) == codes[::-1][:8]
    assert len(frames()) == len(codes)


def test_emcy_inhibit_time(rig):
    dev, frames, sdo, clock = rig
    sdo([0x2B, 0x15, 0x10, 0, 50, 0, 0, 0])           # 0x1015 = 50 x 100 us = 5 ms
    dev.emcy(0x2310)
    dev.emcy(0x3210)
    assert [f[1][:2] for f in frames()] == [b"\x10\x23"]
    clock.t += 0.004
    dev.tick(clock.t)
    assert frames() == []
    clock.t += 0.0011
    dev.tick(clock.t)
    assert [f[1][:2] for f in frames()] == [b"\x10\x32"]


def test_no_emcy_frame_when_stopped_or_disabled(rig):
    dev, frames, sdo, _ = rig
    dev.handle(0x000, bytes([0x02, NODE]))
    frames()
    dev.emcy(0x8611)
    assert frames() == [] and history(dev) == [0x8611] and dev.values[(0x1001, 0)] & 0x01
    dev.handle(0x000, bytes([0x80, NODE]))
    frames()
    sdo([0x23, 0x14, 0x10, 0, 0x84, 0, 0, 0x80])      # 0x1014 bit 31: EMCY off
    dev.emcy(0x8611)
    assert frames() == []
    assert sdo([0x23, 0x14, 0x10, 0, 0x99, 0, 0, 0x00])[0][1][:1] == b"\x60"   # new COB-ID while off: ok
    dev.emcy(0x7300)
    assert frames() == [(0x099, bytes([0x00, 0x73, 0x21, 0, 0, 0, 0, 0]))]
