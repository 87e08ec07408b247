"""repair: an MCAP file left without its summary and footer (a crash, a full disk) → a complete file.

rosbags reads MCAP through the footer and summary, so it refuses a cut file. The ``mcap`` package's stream
reader walks the records from the start instead: we keep the header, every schema, channel and metadata
record, and every message of each chunk that is whole and passes its CRC, up to the first record that is
cut, then write them all again with the ``mcap`` package's own Writer (zstd chunks, indexes, summary).

    result = repair_mcap(Path("run/run.mcap"))   # writes run/run.mcap anew, keeps run/run.mcap.damaged
    print(result.describe())

Used by ``hil log repair run.mcap``. In a run folder the bag's metadata.yaml is written again once every
``run*.mcap`` in it is complete, so ``AnyReader([folder])`` opens the run.
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from mcap.records import Channel, Header, Message, Metadata, Schema
from mcap.writer import CompressionType, Writer

from gateway.recordings.salvage import McapWalk

from . import bagmeta
from .errors import RecordError, RepairError
from .mcap_writer import MAGIC


@dataclass
class RepairResult:
    source: Path                 # the file as found
    path: Path                   # the complete file
    backup: Path | None          # where the cut original was kept (None when nothing was done)
    messages: int = 0
    channels: int = 0
    lost_chunks: int = 0
    stop: str = ""               # where and why reading stopped
    complete_already: bool = False
    metadata: Path | None = None  # metadata.yaml written again, if the folder is a run

    def describe(self) -> str:
        if self.complete_already:
            return f"{self.source}: complete already (summary and footer present); nothing to repair"
        kept = f"{self.messages} messages on {self.channels} channels"
        lost = f", {self.lost_chunks} damaged chunk{'s' if self.lost_chunks != 1 else ''} dropped" if self.lost_chunks else ""
        return f"{self.path}: repaired, {kept}{lost} ({self.stop}); the cut file is kept as {self.backup.name}"


def is_complete(path: Path) -> bool:
    try:
        bagmeta.mcap_summary(path)
    except RecordError:
        return False
    return True


def repair(path: Path, out: Path | None = None) -> Path:
    """Rewrite a footer-less MCAP into a complete one; returns the complete file (see repair_mcap)."""
    return repair_mcap(path, out).path


def repair_mcap(path: Path, out: Path | None = None) -> RepairResult:
    """Repair path. out=None: in place, the cut original renamed to ``<name>.damaged``; else written to out.

    A file that is complete already is left alone. RepairError if the file is not MCAP, holds nothing
    that can be kept, or a target exists."""
    path = Path(path)
    if not path.is_file():
        raise RepairError(f"{path}: no such file")
    with path.open("rb") as f:
        if f.read(8) != MAGIC:
            raise RepairError(f"{path}: not an MCAP file (its first bytes are not the MCAP magic)")
    if is_complete(path):
        return RepairResult(path, path, None, complete_already=True)
    backup = None
    if out is None:
        backup = path.with_name(path.name + ".damaged")
        if backup.exists():
            raise RepairError(f"{backup}: exists already; move it away before repairing {path.name} again")
        target = path.with_name(path.name + ".repairing")
    else:
        target = Path(out)
        if target.exists():
            raise RepairError(f"{target}: exists already; repair writes a new file")
    salvaged = _salvage(path)
    if not salvaged.channels:
        raise RepairError(f"{path}: nothing to salvage ({salvaged.stop}, no channel records before the cut)")
    try:
        _rewrite(salvaged, target)
    except BaseException:
        target.unlink(missing_ok=True)
        raise
    if out is None:
        os.replace(path, backup)
        os.replace(target, path)
        target = path
    result = RepairResult(path, target, backup, len(salvaged.messages), len(salvaged.channels),
                          salvaged.lost_chunks, salvaged.stop)
    result.metadata = _refresh_bag(target.parent) if out is None else None
    return result


@dataclass
class _Salvaged:
    header: Header | None
    schemas: dict
    channels: dict
    metadata: list
    messages: list
    lost_chunks: int
    stop: str


def _salvage(path: Path) -> _Salvaged:
    s = _Salvaged(None, {}, {}, [], [], 0, "")
    with path.open("rb") as f:
        walk = McapWalk(f, path.stat().st_size)
        for rec in walk:
            _take(rec, s)
    s.lost_chunks, s.stop = walk.lost_chunks, walk.stop
    return s


def _take(rec, s: _Salvaged) -> None:
    if isinstance(rec, Header):
        s.header = rec
    elif isinstance(rec, Schema):
        s.schemas.setdefault(rec.id, rec)
    elif isinstance(rec, Channel):
        s.channels.setdefault(rec.id, rec)
    elif isinstance(rec, Metadata):
        s.metadata.append(rec)
    elif isinstance(rec, Message) and rec.channel_id in s.channels:
        s.messages.append(rec)


def _rewrite(s: _Salvaged, target: Path) -> None:
    with target.open("xb") as f:
        w = Writer(f, compression=CompressionType.ZSTD)
        w.start(profile=s.header.profile if s.header else "ros2",
                library=(s.header.library if s.header else "") + " (repaired by hil-gateway)")
        schema_ids = {sid: w.register_schema(sc.name, sc.encoding, sc.data) for sid, sc in s.schemas.items()}
        channel_ids = {cid: w.register_channel(ch.topic, ch.message_encoding, schema_ids.get(ch.schema_id, 0),
                                               dict(ch.metadata)) for cid, ch in s.channels.items()}
        for md in s.metadata:
            w.add_metadata(md.name, dict(md.metadata))
        for m in sorted(s.messages, key=lambda m: m.log_time):
            w.add_message(channel_ids[m.channel_id], m.log_time, m.data, m.publish_time, m.sequence)
        w.finish()
        f.flush()
        os.fsync(f.fileno())


def _refresh_bag(folder: Path) -> Path | None:
    """metadata.yaml for a run folder whose record files are all complete now."""
    files = sorted(folder.glob("run*.mcap"))
    if not files or not all(is_complete(p) for p in files):
        return None
    if (folder / "run.mcap").exists() and len(files) > 1:
        files = [folder / "run.mcap"]
    return bagmeta.write_metadata(folder, files)
