"""The master's SDO client (CiA 301 §7.2.4): expedited, segmented and block transfers, no threads.

``BusFrameIO`` sits on the master's one python-can bus: ``recv(cob_id, timeout)`` waits for a frame of one
COB-ID and hands every other frame to ``on_other`` (the master's NMT / EMCY / heartbeat handling), so SDO
traffic never loses the rest of the bus. ``SdoClient`` is one client channel to one node.
"""
from __future__ import annotations

import time
from typing import Callable

import can

from gateway.protocol import abort as ab
from gateway.protocol import sdo as p
from gateway.protocol.abort import SdoAbort


class SdoError(Exception):
    """An SDO transfer that failed; the message is one line naming node and object."""


class SdoAbortedError(SdoError, SdoAbort):
    """The server (or this client) aborted the transfer: ``code`` with the standard text."""

    def __init__(self, code: int, node_id: int = 0, index: int = 0, sub: int = 0, by: str = "server"):
        self.code = code
        self.detail = ""
        self.node_id, self.index, self.sub, self.by = node_id, index, sub, by
        Exception.__init__(self, f"node {node_id} 0x{index:04X}:{sub:02X}: SDO aborted by {by}: {ab.describe(code)}")


class SdoTimeoutError(SdoError):
    def __init__(self, node_id: int, index: int, sub: int, timeout: float, what: str = "response"):
        self.node_id, self.index, self.sub = node_id, index, sub
        super().__init__(f"node {node_id} 0x{index:04X}:{sub:02X}: no SDO {what} within {timeout:g} s")


class SdoProtocolError(SdoError):
    """The server answered something the protocol does not allow at that point (the client aborted)."""


class BusFrameIO:
    def __init__(self, bus: can.BusABC, on_other: Callable[[can.Message], None] | None = None):
        self.bus = bus
        self.on_other = on_other

    def send(self, cob_id: int, data: bytes) -> None:
        self.bus.send(can.Message(arbitration_id=cob_id, data=data, is_extended_id=False,
                                  timestamp=time.time(), check=False))

    def recv(self, cob_id: int, timeout: float) -> bytes | None:
        end = time.monotonic() + timeout
        recv = self.bus.recv
        left = timeout
        while True:
            msg = recv(left)
            if msg is None:
                return None
            if msg.arbitration_id == cob_id and not msg.is_extended_id and not msg.is_remote_frame:
                return bytes(msg.data)
            if self.on_other is not None:
                self.on_other(msg)
            left = end - time.monotonic()
            if left <= 0:
                left = 0.0


class SdoClient:
    """SDO client to node ``node_id``; ``timeout`` (s) per response. ``od`` (an OdModel) types read/write."""

    block_size = p.MAX_BLOCK_SIZE
    protocol_switch_threshold = 0   # block upload: let the server answer plainly for objects up to this size

    def __init__(self, io: BusFrameIO, node_id: int, timeout: float = 0.5, od=None):
        if not 1 <= node_id <= 127:
            raise ValueError(f"SDO client: node id {node_id} is outside 1..127")
        self.io = io
        self.node_id = node_id
        self.timeout = timeout
        self.od = od
        self.rx = p.RX_BASE + node_id   # requests
        self.tx = p.TX_BASE + node_id   # responses

    # ---- typed access for scripts ----

    def _entry(self, index, sub):
        if self.od is None:
            raise SdoError(f"node {self.node_id}: read/write by value needs an object dictionary (od=)")
        if isinstance(index, str):
            return self.od.find(index if sub is None else f"{index}:{sub}" if _is_index(index) else index)
        return self.od.entry(index, sub or 0)

    def read(self, index, sub=None):
        """Upload and decode through ``od``; ``index`` may be a number or anything OdModel.find takes."""
        e = self._entry(index, sub)
        data = self.upload(e.index, e.sub)
        if e.size is not None and len(data) != e.size // 8:
            raise SdoProtocolError(f"node {self.node_id} 0x{e.index:04X}:{e.sub:02X}: {len(data)} bytes "
                                   f"uploaded, {e.qualname} is {e.type_name}")
        return e.decode(data)

    def write(self, index, sub=None, value=None):
        """Encode through ``od`` and download. ``write("Controlword", value=6)`` or ``write(0x6040, 0, 6)``."""
        if value is None:
            raise SdoError(f"node {self.node_id}: write() needs a value")
        e = self._entry(index, sub)
        self.download(e.index, e.sub, e.encode(value))

    # ---- raw transfers ----

    def upload(self, index: int, sub: int, block: bool = False) -> bytes:
        if block:
            return self._block_upload(index, sub)
        r = self._request(p.initiate_upload_request(index, sub), index, sub)
        return self._finish_upload(r, index, sub)

    def download(self, index: int, sub: int, data: bytes, block: bool = False) -> None:
        data = bytes(data)
        if block:
            return self._block_download(index, sub, data)
        if 1 <= len(data) <= 4:
            r = self._request(p.initiate_download_request(index, sub, data), index, sub)
            self._expect(r, p.SCS_INITIATE_DOWNLOAD, index, sub)
            return
        r = self._request(p.initiate_download_request(index, sub, size=len(data)), index, sub)
        self._expect(r, p.SCS_INITIATE_DOWNLOAD, index, sub)
        toggle = 0
        pos = 0
        while True:
            chunk = data[pos:pos + 7]
            pos += 7
            last = pos >= len(data)
            r = self._request(p.segment_download_request(toggle, chunk, last), index, sub)
            self._expect(r, p.SCS_SEGMENT_DOWNLOAD, index, sub)
            if (r[0] & p.TOGGLE) != (p.TOGGLE if toggle else 0):
                self._fail(ab.TOGGLE_NOT_ALTERNATED, index, sub, "toggle bit not alternated by the server")
            toggle ^= 1
            if last:
                return

    # ---- internals ----

    def _request(self, frame: bytes, index: int, sub: int) -> bytes:
        self.io.send(self.rx, frame)
        return self._response(index, sub)

    def _response(self, index: int, sub: int) -> bytes:
        r = self.io.recv(self.tx, self.timeout)
        if r is None:
            self.io.send(self.rx, p.abort_frame(index, sub, ab.TIMED_OUT))
            raise SdoTimeoutError(self.node_id, index, sub, self.timeout)
        if len(r) != 8:
            self._fail(ab.UNKNOWN_COMMAND, index, sub, f"SDO response of {len(r)} bytes")
        if r[0] == p.ABORT:
            raise SdoAbortedError(p.parse_abort(r)[2], self.node_id, index, sub)
        return r

    def _expect(self, r: bytes, scs: int, index: int, sub: int, initiate: bool = True) -> None:
        if r[0] >> 5 != scs:
            self._fail(ab.UNKNOWN_COMMAND, index, sub, f"unexpected SDO response 0x{r[0]:02X}")
        if initiate and scs in (p.SCS_INITIATE_DOWNLOAD, p.SCS_INITIATE_UPLOAD) and p.multiplexer(r) != (index, sub):
            i, s = p.multiplexer(r)
            self._fail(ab.GENERAL_ERROR, index, sub, f"response for 0x{i:04X}:{s:02X} (another client on this channel?)")

    def _fail(self, code: int, index: int, sub: int, why: str):
        self.io.send(self.rx, p.abort_frame(index, sub, code))
        raise SdoProtocolError(f"node {self.node_id} 0x{index:04X}:{sub:02X}: {why}; aborted with {ab.describe(code)}")

    def _finish_upload(self, r: bytes, index: int, sub: int) -> bytes:
        self._expect(r, p.SCS_INITIATE_UPLOAD, index, sub)
        _, _, data, size = p.parse_upload_response(r)
        if data is not None:
            return data
        out = bytearray()
        toggle = 0
        while True:
            r = self._request(p.segment_upload_request(toggle), index, sub)
            self._expect(r, p.SCS_SEGMENT_UPLOAD, index, sub)
            t, chunk, last = p.parse_segment(r)
            if t != (p.TOGGLE if toggle else 0):
                self._fail(ab.TOGGLE_NOT_ALTERNATED, index, sub, "toggle bit not alternated by the server")
            out += chunk
            toggle ^= 1
            if last:
                break
        if size is not None and len(out) != size:
            raise SdoProtocolError(f"node {self.node_id} 0x{index:04X}:{sub:02X}: {len(out)} bytes uploaded, "
                                   f"{size} announced")
        return bytes(out)

    def _block_upload(self, index: int, sub: int) -> bytes:
        blksize = self.block_size
        r = self._request(p.block_upload_initiate_request(index, sub, blksize, self.protocol_switch_threshold), index, sub)
        if r[0] >> 5 == p.SCS_INITIATE_UPLOAD:
            # the server switched to a plain upload (threshold, or it has no block upload: canopen.LocalNode)
            return self._finish_upload(r, index, sub)
        if r[0] >> 5 != p.SCS_BLOCK_UPLOAD or r[0] & 1 != p.BLOCK_INITIATE:   # bit 1 is s here
            self._fail(ab.UNKNOWN_COMMAND, index, sub, f"unexpected block upload response 0x{r[0]:02X}")
        crc = bool(r[0] & p.BLOCK_CRC)
        size = int.from_bytes(r[4:8], "little") if r[0] & p.BLOCK_SIZE_INDICATED else None
        self.io.send(self.rx, p.block_upload_start_request())
        out = bytearray()
        while True:
            ackseq = 0
            last_seen = False
            while True:
                seg = self._response(index, sub)
                seq = seg[0] & 0x7F
                if seq == ackseq + 1:
                    ackseq = seq
                    out += seg[1:8]
                    last_seen = bool(seg[0] & p.LAST_BLOCK_SEGMENT)
                if last_seen or seq >= blksize:
                    break
            self.io.send(self.rx, p.block_ack(p.CCS_BLOCK_UPLOAD, ackseq, blksize))
            if last_seen:
                break
        r = self._response(index, sub)
        if r[0] >> 5 != p.SCS_BLOCK_UPLOAD or r[0] & 3 != p.BLOCK_END:
            self._fail(ab.UNKNOWN_COMMAND, index, sub, f"expected block upload end, got 0x{r[0]:02X}")
        unused, server_crc = p.parse_block_end(r)
        if unused:
            del out[-unused:]
        if crc and p.crc16(out) != server_crc:
            self._fail(ab.CRC_ERROR, index, sub, "CRC of the uploaded block does not match")
        if size is not None and len(out) != size:
            self._fail(ab.LENGTH_MISMATCH, index, sub, f"{len(out)} bytes uploaded, {size} announced")
        self.io.send(self.rx, p.block_upload_end_request())
        return bytes(out)

    def _block_download(self, index: int, sub: int, data: bytes) -> None:
        r = self._request(p.block_download_initiate_request(index, sub, len(data)), index, sub)
        if r[0] >> 5 != p.SCS_BLOCK_DOWNLOAD or r[0] & 3 != p.BLOCK_INITIATE:
            self._fail(ab.UNKNOWN_COMMAND, index, sub, f"unexpected block download response 0x{r[0]:02X}")
        crc = bool(r[0] & p.BLOCK_CRC)
        blksize = r[4]
        if not 1 <= blksize <= p.MAX_BLOCK_SIZE:
            self._fail(ab.INVALID_BLOCK_SIZE, index, sub, f"server block size {blksize}")
        pos = 0
        n = len(data)
        while True:
            start = pos
            seq = 0
            last = False
            while seq < blksize and not last:
                seq += 1
                chunk = data[pos:pos + 7]
                pos += 7
                last = pos >= n
                self.io.send(self.rx, p.block_segment(seq, chunk, last))
            r = self._response(index, sub)
            if r[0] >> 5 != p.SCS_BLOCK_DOWNLOAD or r[0] & 3 != p.BLOCK_ACK:
                self._fail(ab.UNKNOWN_COMMAND, index, sub, f"expected a block acknowledgement, got 0x{r[0]:02X}")
            ackseq, new_size = r[1], r[2]
            if ackseq > seq:
                self._fail(ab.INVALID_SEQUENCE, index, sub, f"server acknowledged {ackseq} of {seq} segments")
            if not 1 <= new_size <= p.MAX_BLOCK_SIZE:
                self._fail(ab.INVALID_BLOCK_SIZE, index, sub, f"server block size {new_size}")
            blksize = new_size
            pos = start + 7 * ackseq      # resend what was not acknowledged
            if ackseq == seq and last:
                break
        unused = (7 - n % 7) % 7 if n else 7
        r = self._request(p.block_download_end_request(unused, p.crc16(data) if crc else 0), index, sub)
        if r[0] >> 5 != p.SCS_BLOCK_DOWNLOAD or r[0] & 3 != p.BLOCK_END:
            self._fail(ab.UNKNOWN_COMMAND, index, sub, f"expected block download end, got 0x{r[0]:02X}")


def _is_index(text: str) -> bool:
    t = text.strip().lower()
    return t.startswith("0x") and ":" not in t or (len(t) == 4 and all(c in "0123456789abcdef" for c in t))
