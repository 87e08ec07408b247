"""SDO frame codec (CiA 301 §7.2.4.3): command specifiers, builders and parsers for expedited,
segmented and block transfers, and the block-transfer CRC.

Every SDO frame has 8 data bytes. Byte 0 is the command: bits 7..5 the client (ccs) or server (scs)
command specifier, the rest depends on it. Both sides of the bus use these; no I/O here.
"""
from __future__ import annotations

import binascii
import struct

TX_BASE = 0x580   # server -> client (0x580 + node id)
RX_BASE = 0x600   # client -> server (0x600 + node id)

# client command specifiers (ccs, bits 7..5 of byte 0)
CCS_SEGMENT_DOWNLOAD = 0
CCS_INITIATE_DOWNLOAD = 1
CCS_INITIATE_UPLOAD = 2
CCS_SEGMENT_UPLOAD = 3
CCS_ABORT = 4
CCS_BLOCK_UPLOAD = 5
CCS_BLOCK_DOWNLOAD = 6
# server command specifiers (scs)
SCS_SEGMENT_UPLOAD = 0
SCS_SEGMENT_DOWNLOAD = 1
SCS_INITIATE_UPLOAD = 2
SCS_INITIATE_DOWNLOAD = 3
SCS_ABORT = 4
SCS_BLOCK_DOWNLOAD = 5
SCS_BLOCK_UPLOAD = 6

# bits of byte 0
TOGGLE = 0x10
EXPEDITED = 0x02
SIZE_INDICATED = 0x01
LAST_SEGMENT = 0x01          # c bit of segmented transfers
BLOCK_CRC = 0x04             # cc / sc: CRC supported
BLOCK_SIZE_INDICATED = 0x02  # s of block transfers
LAST_BLOCK_SEGMENT = 0x80    # c bit of a block sub-segment (byte 0 = c | seqno)
# cs / ss sub-commands of block transfers (bits 1..0)
BLOCK_INITIATE = 0
BLOCK_END = 1
BLOCK_ACK = 2
BLOCK_START_UPLOAD = 3       # client -> server, block upload only

MAX_BLOCK_SIZE = 127
ABORT = 0x80                  # byte 0 of an abort frame, both directions

_HEAD = struct.Struct("<BHB")
_HEAD_U32 = struct.Struct("<BHBL")
_HEAD_4S = struct.Struct("<BHB4s")


class SdoFrameError(ValueError):
    """A frame that is not a valid SDO frame."""


def crc16(data: bytes, crc: int = 0) -> int:
    """CRC of block transfers: CRC-16-CCITT, polynomial x^16 + x^12 + x^5 + 1, initial value 0
    (CiA 301 §7.2.4.3.16); ``crc`` continues a running CRC."""
    return binascii.crc_hqx(data, crc)


def command_specifier(data: bytes) -> int:
    return data[0] >> 5


def multiplexer(data: bytes) -> tuple[int, int]:
    """(index, sub) in bytes 1..3 of an initiate or abort frame."""
    return data[1] | data[2] << 8, data[3]


# ---- expedited / segmented: client requests ------------------------------------------------------------

def initiate_upload_request(index: int, sub: int) -> bytes:
    return _HEAD_U32.pack(CCS_INITIATE_UPLOAD << 5, index, sub, 0)


def segment_upload_request(toggle: int) -> bytes:
    return bytes((CCS_SEGMENT_UPLOAD << 5 | (TOGGLE if toggle else 0), 0, 0, 0, 0, 0, 0, 0))


def initiate_download_request(index: int, sub: int, data: bytes | None = None, size: int | None = None) -> bytes:
    """Expedited when ``data`` (1..4 bytes) is given, else the initiation of a segmented download
    announcing ``size`` (None: size not indicated)."""
    if data is not None:
        n = len(data)
        if not 1 <= n <= 4:
            raise SdoFrameError(f"expedited download carries 1..4 bytes, not {n}")
        cmd = CCS_INITIATE_DOWNLOAD << 5 | (4 - n) << 2 | EXPEDITED | SIZE_INDICATED
        return _HEAD_4S.pack(cmd, index, sub, bytes(data).ljust(4, b"\x00"))
    if size is None:
        return _HEAD_U32.pack(CCS_INITIATE_DOWNLOAD << 5, index, sub, 0)
    return _HEAD_U32.pack(CCS_INITIATE_DOWNLOAD << 5 | SIZE_INDICATED, index, sub, size)


def segment_download_request(toggle: int, chunk: bytes, last: bool) -> bytes:
    n = len(chunk)
    if not 0 <= n <= 7:
        raise SdoFrameError(f"a segment carries 0..7 bytes, not {n}")
    cmd = CCS_SEGMENT_DOWNLOAD << 5 | (TOGGLE if toggle else 0) | (7 - n) << 1 | (LAST_SEGMENT if last else 0)
    return bytes((cmd,)) + bytes(chunk).ljust(7, b"\x00")


def abort_frame(index: int, sub: int, code: int) -> bytes:
    return _HEAD_U32.pack(ABORT, index, sub, code)


def parse_abort(data: bytes) -> tuple[int, int, int]:
    """(index, sub, code) of an abort frame."""
    _, index, sub, code = _HEAD_U32.unpack(bytes(data[:8]).ljust(8, b"\x00"))
    return index, sub, code


# ---- expedited / segmented: server responses -----------------------------------------------------------

def expedited_upload_response(index: int, sub: int, data: bytes) -> bytes:
    n = len(data)
    cmd = SCS_INITIATE_UPLOAD << 5 | (4 - n) << 2 | EXPEDITED | SIZE_INDICATED
    return _HEAD_4S.pack(cmd, index, sub, bytes(data))


def segmented_upload_response(index: int, sub: int, size: int) -> bytes:
    return _HEAD_U32.pack(SCS_INITIATE_UPLOAD << 5 | SIZE_INDICATED, index, sub, size)


def upload_segment_response(toggle: int, chunk: bytes, last: bool) -> bytes:
    n = len(chunk)
    cmd = SCS_SEGMENT_UPLOAD << 5 | (TOGGLE if toggle else 0) | (7 - n) << 1 | (LAST_SEGMENT if last else 0)
    return bytes((cmd,)) + bytes(chunk).ljust(7, b"\x00")


def download_response(index: int, sub: int) -> bytes:
    return _HEAD_U32.pack(SCS_INITIATE_DOWNLOAD << 5, index, sub, 0)


def download_segment_response(toggle: int) -> bytes:
    return bytes((SCS_SEGMENT_DOWNLOAD << 5 | (TOGGLE if toggle else 0), 0, 0, 0, 0, 0, 0, 0))


def parse_upload_response(data: bytes) -> tuple[int, int, bytes | None, int | None]:
    """(index, sub, expedited data or None, indicated size or None) of an initiate-upload response."""
    cmd = data[0]
    index, sub = multiplexer(data)
    if cmd & EXPEDITED:
        if cmd & SIZE_INDICATED:
            n = 4 - (cmd >> 2 & 3)
            return index, sub, bytes(data[4:4 + n]), n
        return index, sub, bytes(data[4:8]), None
    if cmd & SIZE_INDICATED:
        return index, sub, None, int.from_bytes(data[4:8], "little")
    return index, sub, None, None


def parse_segment(data: bytes) -> tuple[int, bytes, bool]:
    """(toggle, chunk, last) of a segment (either direction): n in bits 3..1, c in bit 0."""
    cmd = data[0]
    n = 7 - (cmd >> 1 & 7)
    return cmd & TOGGLE, bytes(data[1:1 + n]), bool(cmd & LAST_SEGMENT)


# ---- block transfers ----------------------------------------------------------------------------------

def block_download_initiate_request(index: int, sub: int, size: int | None, crc: bool = True) -> bytes:
    cmd = CCS_BLOCK_DOWNLOAD << 5 | (BLOCK_CRC if crc else 0) | (BLOCK_SIZE_INDICATED if size is not None else 0)
    return _HEAD_U32.pack(cmd, index, sub, size or 0)


def block_download_initiate_response(index: int, sub: int, blksize: int, crc: bool) -> bytes:
    cmd = SCS_BLOCK_DOWNLOAD << 5 | (BLOCK_CRC if crc else 0) | BLOCK_INITIATE
    return struct.pack("<BHBB3x", cmd, index, sub, blksize)


def block_segment(seqno: int, chunk: bytes, last: bool) -> bytes:
    if not 1 <= seqno <= MAX_BLOCK_SIZE:
        raise SdoFrameError(f"block sequence number {seqno} is outside 1..127")
    return bytes((seqno | (LAST_BLOCK_SEGMENT if last else 0),)) + bytes(chunk).ljust(7, b"\x00")


def block_ack(scs_or_ccs: int, ackseq: int, blksize: int) -> bytes:
    """Sub-block acknowledgement: server's in a download (scs 5), client's in an upload (ccs 5)."""
    return bytes((scs_or_ccs << 5 | BLOCK_ACK, ackseq, blksize, 0, 0, 0, 0, 0))


def block_download_end_request(unused: int, crc: int) -> bytes:
    return struct.pack("<BH5x", CCS_BLOCK_DOWNLOAD << 5 | unused << 2 | BLOCK_END, crc)


def block_download_end_response() -> bytes:
    return bytes((SCS_BLOCK_DOWNLOAD << 5 | BLOCK_END, 0, 0, 0, 0, 0, 0, 0))


def block_upload_initiate_request(index: int, sub: int, blksize: int, pst: int = 0, crc: bool = True) -> bytes:
    cmd = CCS_BLOCK_UPLOAD << 5 | (BLOCK_CRC if crc else 0) | BLOCK_INITIATE
    return struct.pack("<BHBBB2x", cmd, index, sub, blksize, pst)


def block_upload_initiate_response(index: int, sub: int, size: int, crc: bool) -> bytes:
    cmd = SCS_BLOCK_UPLOAD << 5 | (BLOCK_CRC if crc else 0) | BLOCK_SIZE_INDICATED | BLOCK_INITIATE
    return _HEAD_U32.pack(cmd, index, sub, size)


def block_upload_start_request() -> bytes:
    return bytes((CCS_BLOCK_UPLOAD << 5 | BLOCK_START_UPLOAD, 0, 0, 0, 0, 0, 0, 0))


def block_upload_end_response(unused: int, crc: int) -> bytes:
    return struct.pack("<BH5x", SCS_BLOCK_UPLOAD << 5 | unused << 2 | BLOCK_END, crc)


def block_upload_end_request() -> bytes:
    return bytes((CCS_BLOCK_UPLOAD << 5 | BLOCK_END, 0, 0, 0, 0, 0, 0, 0))


def parse_block_end(data: bytes) -> tuple[int, int]:
    """(bytes of the last segment without data, CRC) of a block end frame (either direction)."""
    return data[0] >> 2 & 7, data[1] | data[2] << 8
