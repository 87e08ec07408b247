"""Salvaging an MCAP file that has no footer (truncated, or left by a recorder that crashed).

rosbags reads MCAP through its summary and footer, so it refuses such a file. The ``mcap`` package's
stream reader walks the records from the start instead; we keep every schema, channel and message up to
the first record that is cut or fails its CRC, and say how far we got.
"""
from __future__ import annotations

import struct
from dataclasses import dataclass, field
from pathlib import Path

from mcap.exceptions import EndOfFile, McapError, RecordLengthLimitExceeded
from mcap.records import Channel as McapChannel, Chunk, Message as McapMessage, Schema
from mcap.stream_reader import StreamReader, breakup_chunk
from rosbags.interfaces import MessageDefinition, MessageDefinitionFormat

from .errors import RecordingError

_FORMATS = {"ros2msg": MessageDefinitionFormat.MSG, "ros2idl": MessageDefinitionFormat.IDL}


@dataclass
class SalvagedChannel:
    """Shaped like the parts of a rosbags Connection the type registration needs."""
    topic: str
    msgtype: str
    msgdef: MessageDefinition
    digest: str = ""                  # not checked: MCAP channels do not carry the rosbag2 type hash
    msgcount: int = 0
    unsupported: str = ""             # why it cannot be decoded, if known before registering types


@dataclass
class SalvagedFile:
    path: Path
    channels: dict[int, SalvagedChannel] = field(default_factory=dict)
    messages: list = field(default_factory=list)   # bag.Message
    stop: str = ""     # where and why reading stopped
    note: str = ""


def salvage_mcap(path: Path) -> SalvagedFile:
    """Read what can be read from an MCAP file front to back. Raises RecordingError if it is not MCAP."""
    from .bag import Message

    out = SalvagedFile(path)
    schemas: dict[int, Schema] = {}
    raw_channels: dict[int, McapChannel] = {}
    size = path.stat().st_size
    with path.open("rb") as f:
        head = f.read(8)
        if head != b"\x89MCAP0\r\n":
            raise RecordingError(f"{path}: not an MCAP file (its first bytes are not the MCAP magic)")
        f.seek(0)
        walk = McapWalk(f, size)
        for record in walk:
            _take(record, schemas, raw_channels, out, Message)
    out.stop = stop = walk.stop
    kept = sum(ch.msgcount for ch in out.channels.values())
    out.note = (f"{path.name}: no MCAP footer (truncated, or left by a crash); salvaged {kept} messages on "
                f"{len(out.channels)} channels with the mcap stream reader ({stop})")
    return out


class McapWalk:
    """The records of an MCAP stream front to back, those inside chunks broken out, up to the first record that is
    cut or damaged. Iterate it; then ``stop`` says where and why it ended, ``lost_chunks`` how many chunks were
    left out (whatever fails inside a chunk, cut, CRC or decompression, loses that chunk only)."""

    def __init__(self, f, size: int):
        self.f, self.size = f, size
        self.stop = ""
        self.lost_chunks = 0

    def __iter__(self):
        f, size = self.f, self.size
        records = StreamReader(f, emit_chunks=True, record_size_limit=max(size, 1)).records
        while True:
            start = f.tell()
            try:
                record = next(records)
            except StopIteration:
                self.stop = "read up to its footer"
                return
            except (EndOfFile, RecordLengthLimitExceeded, struct.error):
                # a record longer than what is left of the file: the file was cut inside it
                self.stop = (f"ends after the last complete record, at byte {start}" if start >= size
                             else f"the file is cut inside a record starting at byte {start} of {size}")
                return
            except (McapError, ValueError, UnicodeDecodeError) as err:
                self.stop = f"a damaged record at byte {start}: {err}"
                return
            if isinstance(record, Chunk):
                try:
                    inner = _chunk_records(record)
                except Exception:  # noqa: BLE001
                    self.lost_chunks += 1
                    continue
                yield from inner
            else:
                yield record


def _chunk_records(chunk: Chunk):
    if chunk.compression == "" and len(chunk.data) != chunk.uncompressed_size:
        raise EndOfFile()
    return breakup_chunk(chunk, validate_crc=True)


def _take(record, schemas, raw_channels, out: SalvagedFile, Message) -> None:
    if isinstance(record, Schema):
        schemas[record.id] = record
    elif isinstance(record, McapChannel):
        raw_channels[record.id] = record
        schema = schemas.get(record.schema_id)
        if schema is None:
            return
        fmt = _FORMATS.get(schema.encoding, MessageDefinitionFormat.NONE)
        text = schema.data.decode("utf-8", errors="replace") if fmt != MessageDefinitionFormat.NONE else ""
        ch = SalvagedChannel(record.topic, schema.name, MessageDefinition(fmt, text))
        if record.message_encoding != "cdr":
            ch.unsupported = f"message encoding {record.message_encoding!r} is not CDR"
        out.channels.setdefault(record.id, ch)
    elif isinstance(record, McapMessage):
        ch = out.channels.get(record.channel_id)
        if ch is None:
            return
        ch.msgcount += 1
        out.messages.append(Message(ch.topic, record.log_time, record.data, ch.msgtype))
