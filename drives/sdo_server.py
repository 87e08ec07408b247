"""SDO server of one node (CiA 301 §7.2.4): expedited, segmented and block transfers, both directions.

The server holds only the transfer in progress; the objects are the node's. It talks to them through
three methods of ``access`` (the Device):
    sdo_upload(index, sub) -> bytes                 value to upload, or raise SdoAbort
    sdo_check_download(index, sub, size | None)     before data arrives: exists, writable, length
    sdo_download(index, sub, data, exact)           store it (type, range, hooks), or raise SdoAbort
Responses go out through ``send(data)`` on 0x580 + node id. Frames whose length is not 8 are ignored, as
CiA 301 devices do. Block transfers use the CRC exactly when the client asks for it (the server supports it,
and CiA 301 uses it when both do), so the answer's sc bit echoes the request's cc bit. A transfer left waiting longer than ``timeout`` seconds (the node's clock, see
``tick``) is aborted with 0x05040000.
"""
from __future__ import annotations

import logging
import struct

from gateway.protocol import abort as ab
from gateway.protocol import sdo as p
from gateway.protocol.abort import SdoAbort

log = logging.getLogger(__name__)

IDLE, DOWN_SEG, UP_SEG, BLK_DOWN, BLK_DOWN_END, BLK_UP_START, BLK_UP_ACK, BLK_UP_END = range(8)
STATE_NAMES = ("idle", "segmented download", "segmented upload", "block download", "block download end",
               "block upload start", "block upload", "block upload end")
MAX_TRANSFER = 1 << 20   # bytes one download may carry; more is "out of memory"

_EXP_UP = struct.Struct("<BHB4s")
_U32 = struct.Struct("<I")


class SdoServer:
    def __init__(self, access, send, *, timeout: float = 1.0, block_size: int = p.MAX_BLOCK_SIZE):
        self.access = access
        self.send = send
        self.timeout = timeout
        self.block_size = block_size
        self.state = IDLE
        self._index = self._sub = 0
        self._deadline = float("inf")
        self._buf = bytearray()
        self._size = None
        self._toggle = 0
        self._pos = 0
        self._crc = False
        self._blksize = 0
        self._ackseq = 0
        self._sent = 0
        self._last = False

    @property
    def busy(self) -> bool:
        return self.state != IDLE

    def reset(self) -> None:
        """Forget any transfer in progress without a frame (NMT reset, STOPPED)."""
        self.state = IDLE
        self._buf = bytearray()
        self._deadline = float("inf")

    def tick(self, now: float) -> None:
        if self.state != IDLE and now > self._deadline:
            self._abort(ab.TIMED_OUT)

    def handle(self, data: bytes, now: float) -> None:
        if len(data) != 8:
            return
        state = self.state
        cmd = data[0]
        try:
            if state == BLK_DOWN and cmd != p.ABORT:
                self._block_segment(data)
            else:
                ccs = cmd >> 5
                if ccs == p.CCS_INITIATE_UPLOAD:
                    self._initiate_upload(data)
                elif ccs == p.CCS_INITIATE_DOWNLOAD:
                    self._initiate_download(data)
                elif ccs == p.CCS_ABORT:
                    self.reset()        # the client gave up: no answer
                    return
                elif ccs == p.CCS_SEGMENT_DOWNLOAD and state == DOWN_SEG:
                    self._download_segment(data)
                elif ccs == p.CCS_SEGMENT_UPLOAD and state == UP_SEG:
                    self._upload_segment(cmd)
                elif ccs == p.CCS_BLOCK_DOWNLOAD:
                    self._block_download(data)
                elif ccs == p.CCS_BLOCK_UPLOAD:
                    self._block_upload(data)
                else:
                    if state == IDLE:      # no transfer: the frame's bytes 1..3 are no multiplexer
                        self._index = self._sub = 0
                    raise SdoAbort(ab.UNKNOWN_COMMAND, f"ccs {ccs} in state {STATE_NAMES[state]}")
        except SdoAbort as exc:
            self._abort(exc.code)
            return
        except Exception:   # a hook's bug must not kill the bus loop; the client sees a general error
            log.exception("SDO server: request 0x%04X:%02X failed", self._index, self._sub)
            self._abort(ab.GENERAL_ERROR)
            return
        self._deadline = now + self.timeout if self.state != IDLE else float("inf")

    # ---- expedited / segmented ----

    def _initiate_upload(self, data):
        index = data[1] | data[2] << 8
        sub = data[3]
        self._index, self._sub = index, sub
        self.state = IDLE
        self._start_upload(index, sub, self.access.sdo_upload(index, sub))

    def _start_upload(self, index, sub, value):
        n = len(value)
        if 0 < n <= 4:
            self.send(_EXP_UP.pack(0x43 | (4 - n) << 2, index, sub, value))
            return
        self._buf = bytearray(value)
        self._pos = 0
        self._toggle = 0
        self.state = UP_SEG
        self.send(p.segmented_upload_response(index, sub, n))

    def _upload_segment(self, cmd):
        if cmd & p.TOGGLE != self._toggle:
            raise SdoAbort(ab.TOGGLE_NOT_ALTERNATED)
        chunk = self._buf[self._pos:self._pos + 7]
        self._pos += 7
        last = self._pos >= len(self._buf)
        frame = p.upload_segment_response(self._toggle, chunk, last)
        self._toggle ^= p.TOGGLE
        if last:
            self.reset()
        self.send(frame)

    def _initiate_download(self, data):
        cmd = data[0]
        index, sub = p.multiplexer(data)
        self._index, self._sub = index, sub
        self.state = IDLE
        if cmd & p.EXPEDITED:
            if cmd & p.SIZE_INDICATED:
                payload, exact = bytes(data[4:8 - (cmd >> 2 & 3)]), True
            else:
                payload, exact = bytes(data[4:8]), False
            self.access.sdo_download(index, sub, payload, exact)
            self.send(p.download_response(index, sub))
            return
        size = _U32.unpack_from(data, 4)[0] if cmd & p.SIZE_INDICATED else None
        if size is not None and size > MAX_TRANSFER:
            raise SdoAbort(ab.OUT_OF_MEMORY)
        self.access.sdo_check_download(index, sub, size)
        self._size = size
        self._buf = bytearray()
        self._toggle = 0
        self.state = DOWN_SEG
        self.send(p.download_response(index, sub))

    def _download_segment(self, data):
        toggle, chunk, last = p.parse_segment(data)
        if toggle != self._toggle:
            raise SdoAbort(ab.TOGGLE_NOT_ALTERNATED)
        self._buf += chunk
        if len(self._buf) > MAX_TRANSFER:
            raise SdoAbort(ab.OUT_OF_MEMORY)
        if last:
            if self._size is not None and len(self._buf) != self._size:
                raise SdoAbort(ab.LENGTH_MISMATCH, f"{len(self._buf)} bytes sent, {self._size} announced")
            data = bytes(self._buf)
            self.reset()
            self.access.sdo_download(self._index, self._sub, data, True)
        else:
            self._toggle ^= p.TOGGLE
        self.send(p.download_segment_response(toggle))

    # ---- block download ----

    def _block_download(self, data):
        cmd = data[0]
        cs = cmd & 1
        if cs == p.BLOCK_INITIATE:
            index, sub = p.multiplexer(data)
            self._index, self._sub = index, sub
            self.state = IDLE
            size = _U32.unpack_from(data, 4)[0] if cmd & p.BLOCK_SIZE_INDICATED else None
            if size is not None and size > MAX_TRANSFER:
                raise SdoAbort(ab.OUT_OF_MEMORY)
            self.access.sdo_check_download(index, sub, size)
            self._size = size
            self._crc = bool(cmd & p.BLOCK_CRC)
            self._buf = bytearray()
            self._blksize = self.block_size
            self._ackseq = 0
            self._last = False
            self.state = BLK_DOWN
            self.send(p.block_download_initiate_response(index, sub, self._blksize, self._crc))
            return
        if self.state != BLK_DOWN_END:
            raise SdoAbort(ab.UNKNOWN_COMMAND, "block download end without a transfer")
        unused, crc = p.parse_block_end(data)
        if unused > len(self._buf):
            raise SdoAbort(ab.LENGTH_MISMATCH)
        if unused:
            del self._buf[-unused:]
        if self._size is not None and len(self._buf) != self._size:
            raise SdoAbort(ab.LENGTH_MISMATCH, f"{len(self._buf)} bytes sent, {self._size} announced")
        if self._crc and p.crc16(self._buf) != crc:
            raise SdoAbort(ab.CRC_ERROR)
        payload = bytes(self._buf)
        self.reset()
        self.access.sdo_download(self._index, self._sub, payload, True)
        self.send(p.block_download_end_response())

    def _block_segment(self, data):
        cmd = data[0]
        seq = cmd & 0x7F
        if seq == 0 or seq > self._blksize:
            raise SdoAbort(ab.INVALID_SEQUENCE, f"sequence number {seq}, block size {self._blksize}")
        if seq == self._ackseq + 1 and not self._last:
            self._ackseq = seq
            self._buf += data[1:8]
            if len(self._buf) > MAX_TRANSFER:
                raise SdoAbort(ab.OUT_OF_MEMORY)
            self._last = bool(cmd & p.LAST_BLOCK_SEGMENT)
        # an out-of-order segment is dropped: the acknowledgement asks for everything after ackseq again
        if seq == self._blksize or cmd & p.LAST_BLOCK_SEGMENT:
            ack = self._ackseq
            self._ackseq = 0
            if self._last:
                self.state = BLK_DOWN_END
            self.send(p.block_ack(p.SCS_BLOCK_DOWNLOAD, ack, self._blksize))

    # ---- block upload ----

    def _block_upload(self, data):
        cmd = data[0]
        cs = cmd & 3
        if cs == p.BLOCK_INITIATE:
            index, sub = p.multiplexer(data)
            self._index, self._sub = index, sub
            self.state = IDLE
            blksize, pst = data[4], data[5]
            if not 1 <= blksize <= p.MAX_BLOCK_SIZE:
                raise SdoAbort(ab.INVALID_BLOCK_SIZE, f"block size {blksize}")
            value = self.access.sdo_upload(index, sub)
            if pst and len(value) <= pst:     # protocol switch threshold: plain upload is cheaper
                self._start_upload(index, sub, value)
                return
            self._buf = bytearray(value)
            self._blksize = blksize
            self._crc = bool(cmd & p.BLOCK_CRC)
            self._pos = 0
            self.state = BLK_UP_START
            self.send(p.block_upload_initiate_response(index, sub, len(value), self._crc))
        elif cs == p.BLOCK_START_UPLOAD and self.state == BLK_UP_START:
            self.state = BLK_UP_ACK
            self._send_sub_block()
        elif cs == p.BLOCK_ACK and self.state == BLK_UP_ACK:
            ackseq, blksize = data[1], data[2]
            if ackseq > self._sent:
                raise SdoAbort(ab.INVALID_SEQUENCE, f"acknowledged {ackseq} of {self._sent} segments")
            if not 1 <= blksize <= p.MAX_BLOCK_SIZE:
                raise SdoAbort(ab.INVALID_BLOCK_SIZE, f"block size {blksize}")
            self._blksize = blksize
            self._pos += 7 * ackseq
            if ackseq == self._sent and self._last:
                n = len(self._buf)
                unused = (7 - n % 7) % 7 if n else 7
                crc = p.crc16(self._buf) if self._crc else 0
                self.state = BLK_UP_END
                self.send(p.block_upload_end_response(unused, crc))
            else:
                self._send_sub_block()
        elif cs == p.BLOCK_END and self.state == BLK_UP_END:
            self.reset()
        else:
            raise SdoAbort(ab.UNKNOWN_COMMAND, f"block upload sub-command {cs} in state {STATE_NAMES[self.state]}")

    def _send_sub_block(self):
        buf, pos, n = self._buf, self._pos, len(self._buf)
        seq = 0
        self._last = False
        while seq < self._blksize:
            seq += 1
            chunk = buf[pos:pos + 7]
            pos += 7
            last = pos >= n
            self.send(p.block_segment(seq, chunk, last))
            if last:
                self._last = True
                break
        self._sent = seq

    def _abort(self, code: int) -> None:
        index, sub = self._index, self._sub
        self.reset()
        self.send(p.abort_frame(index, sub, code))
