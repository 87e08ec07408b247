"""Codecs of gateway/protocol against independently computed expectations."""
import struct

import pytest

from gateway.protocol import abort, emcy, nmt, pdo, sdo


def crc_bitwise(data: bytes) -> int:
    """CRC-16 x^16+x^12+x^5+1, initial 0, MSB first, as CiA 301 §7.2.4.3.16 defines it, bit by bit."""
    crc = 0
    for byte in data:
        for i in range(7, -1, -1):
            bit = (byte >> i) & 1
            top = (crc >> 15) & 1
            crc = (crc << 1) & 0xFFFF
            if top ^ bit:
                crc ^= 0x1021
    return crc


@pytest.mark.parametrize("data", [b"", b"123456789", bytes(range(256)), b"HIL servo drive SD-402"])
def test_crc16_matches_bitwise_definition(data):
    assert sdo.crc16(data) == crc_bitwise(data)
    # running CRC over two pieces equals the CRC of the whole
    half = len(data) // 2
    assert sdo.crc16(data[half:], sdo.crc16(data[:half])) == crc_bitwise(data)


def test_crc16_check_value():
    assert crc_bitwise(b"123456789") == 0x31C3   # CRC-16/XMODEM check value


def test_abort_text_and_exception():
    e = abort.SdoAbort(0x06090031)
    assert str(e) == "0x06090031 value of parameter written too high"
    assert e.code == 0x06090031
    assert abort.lookup(0x05040004) == "CRC error"
    assert abort.lookup(0x12345678) == "unknown abort code"
    for code in (0x05030000, 0x05040000, 0x05040001, 0x05040002, 0x05040003, 0x05040004, 0x06010001,
                 0x06010002, 0x06020000, 0x06040041, 0x06040042, 0x06070010, 0x06070012, 0x06070013,
                 0x06090011, 0x06090030, 0x06090031, 0x06090032, 0x08000020, 0x08000022):
        assert code in abort.TEXTS


def test_expedited_frames():
    f = sdo.initiate_download_request(0x6040, 0, b"\x06\x00")
    assert f == bytes([0x2B, 0x40, 0x60, 0x00, 0x06, 0x00, 0x00, 0x00])
    f = sdo.initiate_download_request(0x607A, 0, struct.pack("<i", -5))
    assert f[0] == 0x23 and struct.unpack_from("<i", f, 4)[0] == -5
    assert sdo.initiate_upload_request(0x1018, 4) == bytes([0x40, 0x18, 0x10, 0x04, 0, 0, 0, 0])
    r = sdo.expedited_upload_response(0x1001, 0, b"\x11")
    assert r[0] == 0x4F
    assert sdo.parse_upload_response(r) == (0x1001, 0, b"\x11", 1)
    r = sdo.segmented_upload_response(0x1008, 0, 22)
    assert r[0] == 0x41 and sdo.parse_upload_response(r) == (0x1008, 0, None, 22)
    assert sdo.abort_frame(0x6072, 0, 0x06090031) == bytes([0x80, 0x72, 0x60, 0, 0x31, 0, 0x09, 0x06])
    assert sdo.parse_abort(sdo.abort_frame(0x6072, 1, 0x06090031)) == (0x6072, 1, 0x06090031)


def test_segment_frames():
    f = sdo.segment_download_request(1, b"abc", True)
    # ccs 0, toggle set, 4 bytes unused (n = 4 in bits 3..1), last
    assert f[0] == 0x10 | 4 << 1 | 1 and f[1:4] == b"abc" and len(f) == 8
    assert sdo.parse_segment(f) == (0x10, b"abc", True)
    r = sdo.upload_segment_response(0, b"1234567", False)
    assert r[0] == 0x00 and sdo.parse_segment(r) == (0, b"1234567", False)


def test_block_frames():
    f = sdo.block_download_initiate_request(0x1008, 0, 30)
    assert f[0] == 0xC6 and struct.unpack_from("<I", f, 4)[0] == 30
    f = sdo.block_upload_initiate_request(0x1008, 0, 127, 4)
    assert f[0] == 0xA4 and f[4] == 127 and f[5] == 4
    assert sdo.block_segment(3, b"x", True)[0] == 0x83
    with pytest.raises(sdo.SdoFrameError):
        sdo.block_segment(0, b"", False)
    end = sdo.block_upload_end_response(5, 0xBEEF)
    assert end[0] == 0xC0 | 5 << 2 | 1 and sdo.parse_block_end(end) == (5, 0xBEEF)


def test_nmt_codec():
    assert nmt.command_frame(nmt.START, 3) == b"\x01\x03"
    assert nmt.parse_command(b"\x82\x00") == (0x82, 0)
    assert nmt.heartbeat_frame(nmt.PRE_OPERATIONAL) == b"\x7f"
    assert nmt.parse_heartbeat(b"\x05") == nmt.OPERATIONAL
    assert nmt.parse_heartbeat(b"\x84") == nmt.STOPPED        # toggle bit ignored
    with pytest.raises(nmt.NmtError):
        nmt.parse_heartbeat(b"\x33")
    with pytest.raises(nmt.NmtError):
        nmt.command_frame(0x55, 1)


def test_emcy_codec():
    f = emcy.encode(0x8611, 0x21, b"\x01\x02")
    assert f == bytes([0x11, 0x86, 0x21, 0x01, 0x02, 0, 0, 0])
    d = emcy.decode(f)
    assert (d.code, d.register, d.manufacturer) == (0x8611, 0x21, b"\x01\x02\x00\x00\x00")
    assert d.name == "following error"
    assert emcy.register_bits_for(0x2310) == emcy.GENERIC | emcy.CURRENT
    assert emcy.register_bits_for(0x3210) == emcy.GENERIC | emcy.VOLTAGE
    assert emcy.register_bits_for(0x8130) == emcy.GENERIC | emcy.COMMUNICATION
    assert emcy.register_bits_for(0x0000) == 0
    with pytest.raises(emcy.EmcyError):
        emcy.encode(0x1000, 1, b"123456")
    with pytest.raises(emcy.EmcyError):
        emcy.decode(b"\x00")


def test_pdo_entry_and_layout():
    assert pdo.pack_entry(0x6041, 0, 16) == 0x60410010
    assert pdo.unpack_entry(0x607A0020) == (0x607A, 0, 32)
    lay = pdo.PdoLayout([pdo.MappedEntry((0x6041, 0), 0x06, 16), pdo.MappedEntry((0x6064, 0), 0x04, 32)])
    values = {(0x6041, 0): 0x1237, (0x6064, 0): -123456}
    data = lay.pack(values)
    assert data == struct.pack("<Hi", 0x1237, -123456) and lay.size == 6
    assert lay.unpack(data) == [((0x6041, 0), 0x1237), ((0x6064, 0), -123456)]
    dummy = pdo.PdoLayout([pdo.MappedEntry(None, 0x05, 8), pdo.MappedEntry((0x6060, 0), 0x02, 8)])
    assert dummy.unpack(b"\xff\x08") == [((0x6060, 0), 8)]
    with pytest.raises(pdo.PdoMappingError):
        pdo.PdoLayout([pdo.MappedEntry((0x6064, 0), 0x04, 32)] * 3)      # 96 bits
    with pytest.raises(pdo.PdoMappingError):
        pdo.PdoLayout([pdo.MappedEntry((0x6064, 0), 0x04, 16)])          # wrong size for INTEGER32
