"""A small MCAP writer for whole chunks at a time (https://mcap.dev/spec).

The ``mcap`` package's Writer takes one message per call (~5 µs each); at six topics and 1 kHz that alone
would cost a third of the recorder's budget. Here the caller hands over a chunk's message records already
laid out (numpy blocks, see ``layout.py``) with their per-channel indexes, and the file gets: header,
schemas and channels as they are added (outside chunks, so a stream reader meets them first), chunks
each followed by their message indexes and flushed at once, and at ``finish`` the data end, a summary
(schemas, channels, statistics, chunk and metadata indexes, summary offsets) and the footer.

A file cut anywhere (crash) keeps every chunk written before the cut; ``repair`` rebuilds the summary.
"""
from __future__ import annotations

import os
import struct
import zlib
from pathlib import Path

import numpy as np

MAGIC = b"\x89MCAP0\r\n"
OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK = 0x01, 0x02, 0x03, 0x04, 0x05, 0x06
OP_MESSAGE_INDEX, OP_CHUNK_INDEX, OP_STATISTICS, OP_METADATA = 0x07, 0x08, 0x0B, 0x0C
OP_METADATA_INDEX, OP_SUMMARY_OFFSET, OP_DATA_END = 0x0D, 0x0E, 0x0F
MESSAGE_HEADER = 1 + 8 + 2 + 4 + 8 + 8     # opcode, length, channel id, sequence, log time, publish time
COMPRESSIONS = ("zstd", "lz4", "")


def record(op: int, body: bytes) -> bytes:
    return struct.pack("<BQ", op, len(body)) + body


def mstr(text: str) -> bytes:
    data = text.encode("utf-8")
    return struct.pack("<I", len(data)) + data


def mbytes(data: bytes) -> bytes:
    return struct.pack("<I", len(data)) + data


def mmap(items: dict) -> bytes:
    body = b"".join(mstr(k) + mstr(v) for k, v in sorted(items.items()))
    return struct.pack("<I", len(body)) + body


def message_record(channel: int, sequence: int, log_ns: int, data: bytes, publish_ns: int | None = None) -> bytes:
    """One Message record (for the odd message outside the per-cycle blocks)."""
    pub = log_ns if publish_ns is None else publish_ns
    return record(OP_MESSAGE, struct.pack("<HIQQ", channel, sequence, log_ns, pub) + data)


def _compressor(name: str, level: int):
    if name == "zstd":
        import zstandard
        ctx = zstandard.ZstdCompressor(level=level)
        return ctx.compress
    if name == "lz4":
        import lz4.frame
        return lambda data: lz4.frame.compress(data, compression_level=level)
    return None


class McapWriter:
    """An MCAP file being written chunk by chunk. Not thread-safe; one writer per file."""

    def __init__(self, path: Path, *, profile: str = "ros2", library: str = "hil-gateway",
                 compression: str = "zstd", level: int = 1) -> None:
        if compression not in COMPRESSIONS:
            raise ValueError(f"MCAP chunk compression {compression!r}: expected one of zstd, lz4 or ''")
        self.path = Path(path)
        self._f = self.path.open("xb")
        self._pos = 0
        self.compression = compression
        self._compress = _compressor(compression, level)
        self._schemas: list[bytes] = []          # record bodies, repeated in the summary
        self._channels: list[bytes] = []
        self._chunk_indexes: list[bytes] = []
        self._metadata_indexes: list[bytes] = []
        self._counts: dict[int, int] = {}
        self._start = 2**64 - 1
        self._end = 0
        self._messages = 0
        self._next_schema = 1
        self._next_channel = 0
        self.finished = False
        self._write(MAGIC + record(OP_HEADER, mstr(profile) + mstr(library)), flush=True)

    # --- records outside chunks ----------------------------------------------------------------------------
    def _write(self, data: bytes, flush: bool = False) -> None:
        self._f.write(data)
        self._pos += len(data)
        if flush:
            self._f.flush()

    def add_schema(self, name: str, encoding: str, data: str | bytes) -> int:
        sid = self._next_schema
        self._next_schema += 1
        raw = data.encode("utf-8") if isinstance(data, str) else bytes(data)
        body = struct.pack("<H", sid) + mstr(name) + mstr(encoding) + mbytes(raw)
        self._schemas.append(body)
        self._write(record(OP_SCHEMA, body), flush=True)
        return sid

    def add_channel(self, topic: str, schema_id: int, message_encoding: str = "cdr",
                    metadata: dict | None = None) -> int:
        cid = self._next_channel
        self._next_channel += 1
        body = struct.pack("<HH", cid, schema_id) + mstr(topic) + mstr(message_encoding) + mmap(metadata or {})
        self._channels.append(body)
        self._counts[cid] = 0
        self._write(record(OP_CHANNEL, body), flush=True)
        return cid

    def add_metadata(self, name: str, items: dict) -> None:
        start = self._pos
        rec = record(OP_METADATA, mstr(name) + mmap({str(k): str(v) for k, v in items.items()}))
        self._write(rec, flush=True)
        self._metadata_indexes.append(struct.pack("<QQ", start, len(rec)) + mstr(name))

    # --- chunks --------------------------------------------------------------------------------------------
    def write_chunk(self, records: bytes, index: dict[int, tuple[np.ndarray, np.ndarray]]) -> None:
        """Write one chunk of message records; index: channel → (log times ns, byte offsets in records)."""
        if not records:
            return
        starts = [int(t.min()) for t, _ in index.values() if len(t)]
        ends = [int(t.max()) for t, _ in index.values() if len(t)]
        t0, t1 = min(starts), max(ends)
        crc = zlib.crc32(records)
        packed = self._compress(records) if self._compress else records
        body = (struct.pack("<QQQI", t0, t1, len(records), crc) + mstr(self.compression)
                + struct.pack("<Q", len(packed)) + packed)
        chunk = record(OP_CHUNK, body)
        chunk_start = self._pos
        parts = [chunk]
        offsets = []
        pos = chunk_start + len(chunk)
        for cid in sorted(index):
            times, offs = index[cid]
            if not len(times):
                continue
            pairs = np.empty((len(times), 2), dtype="<u8")
            pairs[:, 0] = times
            pairs[:, 1] = offs
            rec = record(OP_MESSAGE_INDEX, struct.pack("<HI", cid, pairs.nbytes) + pairs.tobytes())
            offsets.append(struct.pack("<HQ", cid, pos))
            pos += len(rec)
            parts.append(rec)
            self._counts[cid] = self._counts.get(cid, 0) + len(times)
            self._messages += len(times)
        index_len = pos - chunk_start - len(chunk)
        self._chunk_indexes.append(
            struct.pack("<QQQQ", t0, t1, chunk_start, len(chunk)) + mbytes(b"".join(offsets))
            + struct.pack("<Q", index_len) + mstr(self.compression) + struct.pack("<QQ", len(packed), len(records)))
        self._start = min(self._start, t0)
        self._end = max(self._end, t1)
        self._write(b"".join(parts), flush=True)

    # --- the end -------------------------------------------------------------------------------------------
    def finish(self, fsync: bool = True) -> None:
        """Data end, summary, footer; closes the file."""
        if self.finished:
            return
        self._write(record(OP_DATA_END, struct.pack("<I", 0)))   # 0: data section CRC not computed
        summary_start = self._pos
        groups = []
        out = bytearray()

        def group(op: int, bodies) -> None:
            if not bodies:
                return
            start = summary_start + len(out)
            for b in bodies:
                out.extend(record(op, b))
            groups.append((op, start, summary_start + len(out) - start))

        group(OP_SCHEMA, self._schemas)
        group(OP_CHANNEL, self._channels)
        counts = b"".join(struct.pack("<HQ", cid, n) for cid, n in sorted(self._counts.items()))
        start, end = (self._start, self._end) if self._messages else (0, 0)
        stats = (struct.pack("<QHIIIIQQ", self._messages, len(self._schemas), len(self._channels), 0,
                             len(self._metadata_indexes), len(self._chunk_indexes), start, end) + mbytes(counts))
        group(OP_STATISTICS, [stats])
        group(OP_CHUNK_INDEX, self._chunk_indexes)
        group(OP_METADATA_INDEX, self._metadata_indexes)
        offsets_start = summary_start + len(out)
        for op, gstart, glen in groups:
            out.extend(record(OP_SUMMARY_OFFSET, struct.pack("<BQQ", op, gstart, glen)))
        footer_head = struct.pack("<BQQQ", OP_FOOTER, 20, summary_start, offsets_start)
        crc = zlib.crc32(bytes(out) + footer_head)
        self._write(bytes(out) + footer_head + struct.pack("<I", crc) + MAGIC)
        self._f.flush()
        if fsync:
            os.fsync(self._f.fileno())
        self._f.close()
        self.finished = True

    def abandon(self) -> None:
        """Close without a summary (the state a crash leaves; for tests and error paths)."""
        if not self.finished:
            self._f.close()
            self.finished = True

    @property
    def message_count(self) -> int:
        return self._messages

    @property
    def channel_counts(self) -> dict[int, int]:
        return dict(self._counts)

    @property
    def time_range(self) -> tuple[int, int]:
        return (self._start, self._end) if self._messages else (0, 0)
