"""Decoding the seam sensor's two TPDOs: pairing, units, status bits, wrap-around, damaged frames."""
import math
import struct

import pytest

from gateway.tracking import SeamFrameDecoder

T1, T2 = 0x1A0, 0x2A0


def halves(lat_um, h_um, quality, status, seq, stamp_us, gap_um=0):
    return struct.pack("<hhBBH", lat_um, h_um, quality, status, seq), struct.pack("<IHH", stamp_us, seq, gap_um)


def test_a_frame_in_si_units():
    dec = SeamFrameDecoder(0x20)
    a, b = halves(1234, -567, 87, 0x03 | (3 << 4), 7, 1_500_000, 1200)
    assert dec.feed(T1, a, 0.1) is None
    f = dec.feed(T2, b, 0.1015)
    assert (f.lateral, f.height, f.quality, f.gap) == pytest.approx((1.234e-3, -0.567e-3, 0.87, 1.2e-3))
    assert f.valid and f.measuring and not f.out_of_view and not f.playback and f.joint_type == 3
    assert f.t_capture == pytest.approx(1.5) and f.rx_time == 0.1015 and f.seq == 7
    assert dec.take() == [f] and dec.take() == []


def test_invalid_frames_and_status_bits():
    dec = SeamFrameDecoder(0x20)
    a, b = halves(-32768, -32768, 0, 0x02 | 0x04, 1, 10)
    dec.feed(T1, a)
    f = dec.feed(T2, b)
    assert not f.valid and f.out_of_view and f.measuring and math.isnan(f.lateral) and math.isnan(f.height)
    # the "no value" marker wins over a valid bit
    a, b = halves(-32768, 100, 50, 0x03, 2, 20)
    dec.feed(T1, a)
    assert not dec.feed(T2, b).valid
    a, b = halves(0, 0, 0, 0x00, 3, 30)                         # the start-up frame: not measuring
    dec.feed(T1, a)
    assert not dec.feed(T2, b).measuring


def test_sequence_and_clock_keep_counting_over_their_wrap():
    dec = SeamFrameDecoder(0x20)
    seqs, times = [], []
    for k, (seq, stamp) in enumerate([(65534, 2**32 - 10_000), (65535, 2**32 - 5_000), (0, 0), (1, 5_000)]):
        a, b = halves(0, 0, 90, 0x03, seq, stamp)
        dec.feed(T1, a)
        f = dec.feed(T2, b)
        seqs.append(f.seq)
        times.append(f.t_capture)
    assert seqs == [65534, 65535, 65536, 65537]
    assert times == pytest.approx([(2**32 - 10_000) * 1e-6, (2**32 - 5_000) * 1e-6, 2**32 * 1e-6,
                                   (2**32 + 5_000) * 1e-6])


def test_damaged_frames_are_reported_and_skipped():
    dec = SeamFrameDecoder(0x20)
    assert dec.feed(T1, b"\x00" * 7) is None
    assert dec.feed(T2, halves(0, 0, 0, 3, 9, 0)[1]) is None            # its TPDO1 never came
    assert dec.feed(T2, b"\x00" * 6) is None
    assert dec.errors == ["node 32: TPDO1 of 7 bytes, expected 8", "node 32: TPDO2 of sequence 9 without its TPDO1",
                          "node 32: TPDO2 of 6 bytes, expected 8"]
    assert dec.feed(0x181, b"\x00" * 8) is None and dec.count == 0       # not the sensor's
