"""Opening recordings: ROS 1 ``.bag``, ROS 2 folders (sqlite3, MCAP, split), single ``.mcap``/``.db3`` files.

``open_recording(path)`` returns a :class:`Recording`: the topics it can decode, what it had to skip and
why, and notes on what it did to open a damaged recording. The normal way in is rosbags' ``AnyReader``;
where it refuses the whole recording the opening degrades step by step, and says so:

- a type definition rosbags cannot parse (service-event topics) or an unknown type: the other topics are
  opened with rosbags' per-format readers and a typestore built topic by topic (``Recording.skipped``);
- a rosbag2 folder without ``metadata.yaml`` (a crashed recorder): its storage files are opened one by one
  (``Recording.notes``);
- an MCAP file without footer (truncated, or left by a crash): what the ``mcap`` stream reader can read is
  salvaged (``Recording.notes``), which rosbags cannot do.

Everything else that is damaged raises :class:`RecordingError` with one line naming the file and problem.
"""
from __future__ import annotations

import heapq
import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Iterator, Sequence

from rosbags.highlevel import AnyReader, AnyReaderError
from rosbags.interfaces import MessageDefinitionFormat
from rosbags.rosbag1 import Reader as Reader1, ReaderError as Reader1Error
from rosbags.rosbag2 import Reader as Reader2, ReaderError as Reader2Error
from rosbags.typesys import Stores, TypesysError, get_types_from_idl, get_types_from_msg, get_typestore

from .errors import RecordingError
from .msgtypes import typestore as seam_typestore

ROS1_SUFFIXES = (".bag",)
ROS2_SUFFIXES = (".mcap", ".db3")
_IDL_SEP = "=" * 80 + "\n"


@dataclass(frozen=True)
class Channel:
    """A topic that can be decoded: its type and how many messages the container holds."""
    topic: str
    msgtype: str
    count: int


@dataclass(frozen=True)
class Skipped:
    """A topic left out, and why (one line)."""
    topic: str
    msgtype: str
    count: int
    reason: str

    def __str__(self) -> str:
        return f"{self.topic} ({self.msgtype}, {self.count} msgs): {self.reason}"


@dataclass(frozen=True)
class Message:
    """One raw message: topic, log time (ns, the recorder's receive time) and serialized bytes."""
    topic: str
    log_ns: int
    raw: bytes | memoryview
    msgtype: str


@dataclass
class Recording:
    """An open recording. Use as a context manager, or call :meth:`close`.

    ``channels`` maps each decodable topic to its :class:`Channel`; ``skipped`` lists the topics left out;
    ``notes`` says what was done to open a damaged recording (empty for a healthy one).
    """
    path: Path
    files: tuple[Path, ...]
    storage: str                      # "ros1", "rosbag2-mcap", "rosbag2-sqlite3", "mcap-salvaged"
    ros_version: int
    channels: dict[str, Channel]
    skipped: tuple[Skipped, ...] = ()
    notes: tuple[str, ...] = ()
    _backend: "_Backend | None" = field(default=None, repr=False)

    # -- reading -------------------------------------------------------------------------------------
    def messages(self, topics: Iterable[str] | None = None) -> Iterator[Message]:
        """Messages of the given topics (default: all decodable ones) in log-time order."""
        self._check_open()
        wanted = set(self.channels) if topics is None else set(topics)
        if unknown := wanted - set(self.channels):
            raise RecordingError(f"{self.path}: no decodable topic {sorted(unknown)[0]!r} "
                                 f"(it has: {', '.join(sorted(self.channels)) or 'none'})")
        try:
            yield from self._backend.messages(wanted)
        except Exception as err:  # noqa: BLE001
            # the readers are rosbags'; whatever they trip over (asserts, seeks past the end, bad chunks)
            # is damage in the file, and the user gets one line saying so
            raise RecordingError(f"{self.path}: damaged data while reading messages: {_one_line(err)}") from None

    def decode(self, msg: Message) -> object:
        """Deserialize one message into a rosbags message object."""
        self._check_open()
        try:
            if self.ros_version == 1:
                return self._backend.store.deserialize_ros1(msg.raw, msg.msgtype)
            return self._backend.store.deserialize_cdr(msg.raw, msg.msgtype)
        except Exception as err:  # noqa: BLE001  (a corrupt payload can fail anywhere in the generated code)
            raise RecordingError(f"{self.path}: {msg.topic}: a {msg.msgtype} message at log time "
                                 f"{msg.log_ns} ns does not decode: {_one_line(err)}") from None

    def has_header(self, msgtype: str) -> bool:
        """True when the type's first field is a std_msgs/Header (so its stamp can be read cheaply)."""
        fields = self._backend.store.fielddefs.get(msgtype, ((), ()))[1]
        return bool(fields) and fields[0][0] == "header" and fields[0][1][1] == "std_msgs/msg/Header"

    def header_stamp_ns(self, msg: Message) -> int | None:
        """The header stamp of a header-first message, read from the raw bytes; None without a header."""
        if not self.has_header(msg.msgtype):
            return None
        raw = bytes(msg.raw[:12])
        try:
            if self.ros_version == 1:          # uint32 seq, uint32 secs, uint32 nsecs
                _, sec, nsec = struct.unpack_from("<III", raw, 0)
            else:                              # 4-byte CDR encapsulation, then int32 sec, uint32 nanosec
                endian = "<" if raw[1] & 1 else ">"
                sec, nsec = struct.unpack_from(endian + "iI", raw, 4)
        except struct.error:
            raise RecordingError(f"{self.path}: {msg.topic}: a {msg.msgtype} message at log time "
                                 f"{msg.log_ns} ns is too short ({len(msg.raw)} bytes) for its header") from None
        return sec * 1_000_000_000 + nsec

    @property
    def typestore(self):
        """The typestore the messages are decoded with (the bag's own definitions where it has them)."""
        return self._backend.store

    # -- life cycle ----------------------------------------------------------------------------------
    def close(self) -> None:
        if self._backend is not None:
            self._backend.close()
            self._backend = None

    def __enter__(self) -> "Recording":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _check_open(self) -> None:
        if self._backend is None:
            raise RecordingError(f"{self.path}: recording is closed")

    def describe_topics(self) -> str:
        """One line listing the topics with types, for messages that must say what a bag holds."""
        items = [f"{c.topic} ({c.msgtype}, {c.count})" for c in self.channels.values()]
        return ", ".join(items) if items else "no decodable topics"


def open_recording(path: "str | Path | Sequence[str | Path]") -> Recording:
    """Open a recording for reading; see the module docstring for what is accepted and how damage is handled.

    ``path``: a ``.bag`` file, several ROS 1 split ``.bag`` files (a sequence, or a folder holding them),
    a rosbag2 folder (with or without ``metadata.yaml``), or a single ``.mcap``/``.db3`` file.
    Raises RecordingError (one line) when nothing usable can be opened.
    """
    files, label, notes = _resolve(path)
    ros1 = files[0].suffix == ".bag"
    ros_version = 1 if ros1 else 2
    try:
        backend, storage, skipped = _open_any(files, ros_version, label)
    except _NeedsSalvage as why:
        backend, storage, skipped, salvage_notes = _open_salvaged(label, why.files, why.reason)
        notes = notes + salvage_notes
    channels, skipped = _channels(backend, skipped)
    return Recording(label, tuple(files), storage, ros_version, channels, tuple(skipped), tuple(notes), backend)


# ---------------------------------------------------------------------------------------------------
# what to open


def _resolve(path) -> tuple[list[Path], Path, tuple[str, ...]]:
    """The storage paths to open (a rosbag2 folder stays one path), the label for messages, and notes."""
    if isinstance(path, (list, tuple)):
        paths = [Path(p) for p in path]
        if not paths:
            raise RecordingError("no recording given (empty list of paths)")
        for p in paths:
            if not p.exists():
                raise RecordingError(f"{p}: no such file")
        if len(paths) > 1 and not all(p.suffix == ".bag" for p in paths):
            raise RecordingError(f"{paths[0]}: only ROS 1 .bag files can be opened together; "
                                 "a split ROS 2 bag is opened by its folder")
        return paths, paths[0], ()
    p = Path(path)
    if not p.exists():
        raise RecordingError(f"{p}: no such file or folder")
    if p.is_dir():
        if (p / "metadata.yaml").exists():
            return [p], p, ()
        storage = sorted(x for x in p.iterdir() if x.suffix in ROS2_SUFFIXES)
        bags = sorted(x for x in p.iterdir() if x.suffix == ".bag")
        if bags and not storage:
            return bags, p, ((f"{p.name}: opened {len(bags)} ROS 1 bag files together",) if len(bags) > 1 else ())
        if not storage:
            raise RecordingError(f"{p}: not a recording (no metadata.yaml, no .mcap, .db3 or .bag files)")
        if len({x.suffix for x in storage}) > 1:
            raise RecordingError(f"{p}: no metadata.yaml and a mix of .mcap and .db3 files: open one file at a time")
        note = (f"{p.name}: metadata.yaml is missing (a recorder that crashed?); opened its {len(storage)} "
                f"{storage[0].suffix} file{'s' if len(storage) > 1 else ''} one by one instead")
        return storage, p, (note,)
    if p.suffix in ROS1_SUFFIXES + ROS2_SUFFIXES:
        return [p], p, ()
    if p.name == "metadata.yaml":
        return _resolve(p.parent)
    hint = " (a SICK Ranger .dat/.xml? convert it with tools/ranger_to_bag.py)" if p.suffix in (".dat", ".xml") else ""
    raise RecordingError(f"{p}: not a recording: expected a .bag, .mcap or .db3 file or a rosbag2 folder{hint}")


# ---------------------------------------------------------------------------------------------------
# backends: something that yields raw messages of connections and holds the typestore


class _Backend:
    store = None
    conns: list  # (topic, msgtype, count, handle)

    def messages(self, topics: set[str]) -> Iterator[Message]:
        raise NotImplementedError

    def close(self) -> None:
        pass


class _AnyBackend(_Backend):
    """rosbags' AnyReader, opened."""

    def __init__(self, reader: AnyReader):
        self.reader = reader
        self.store = reader.typestore
        self.conns = [(c.topic, c.msgtype, c.msgcount, c) for c in reader.connections]

    def messages(self, topics):
        conns = [h for t, _, _, h in self.conns if t in topics]
        if not conns:
            return
        for conn, ts, raw in self.reader.messages(connections=conns):
            yield Message(conn.topic, ts, raw, conn.msgtype)

    def close(self):
        self.reader.close()


class _PerTopicBackend(_Backend):
    """rosbags' per-format readers with a typestore built topic by topic (what AnyReader refused)."""

    def __init__(self, readers, store, conns):
        self.readers = readers
        self.store = store
        self.conns = conns

    def messages(self, topics):
        gens = []
        for reader in self.readers:
            conns = [h for t, _, _, h in self.conns if t in topics and h.owner is _owner(reader)]
            if conns:
                gens.append(reader.messages(connections=conns))
        for conn, ts, raw in heapq.merge(*gens, key=lambda m: m[1]):
            yield Message(conn.topic, ts, raw, conn.msgtype)

    def close(self):
        for reader in self.readers:
            reader.close()


class _SalvagedBackend(_Backend):
    """Messages salvaged from footerless MCAP files, held in memory."""

    def __init__(self, store, conns, messages: list[Message]):
        self.store = store
        self.conns = conns
        self._messages = messages

    def messages(self, topics):
        for m in self._messages:
            if m.topic in topics:
                yield m


def _owner(reader):
    # rosbag2.Reader wraps a storage (the connections' owner); rosbag1.Reader owns its connections
    return getattr(reader, "storage", reader)


class _NeedsSalvage(Exception):
    def __init__(self, files: list[Path], reason: str):
        self.files, self.reason = files, reason


def _open_any(files: list[Path], ros_version: int, label: Path):
    default = seam_typestore(ros_version)
    reader = None
    try:
        reader = AnyReader(files, default_typestore=default)
        reader.open()
        return _AnyBackend(reader), _storage_name(files, reader), []
    except AnyReaderError as err:
        text = _one_line(err)
        if _is_type_problem(text):
            return _open_per_topic(files, ros_version, label, text)
        _diagnose(files, label, text)
    except FileNotFoundError as err:
        raise RecordingError(f"{label}: {_one_line(err)}") from None
    except (RecordingError, _NeedsSalvage):
        raise
    except Exception as err:  # noqa: BLE001  (damage makes rosbags fail in many ways: one line for all)
        _diagnose(files, label, _one_line(err))
    raise AssertionError("unreachable")


def _is_type_problem(text: str) -> bool:
    return any(k in text for k in ("Could not parse", "hash mismatch", "no type definitions",
                                   "already present with different definition"))


def _storage_name(files: list[Path], reader) -> str:
    if files[0].suffix == ".bag":
        return "ros1"
    suffixes = {f.suffix for f in files}
    if files[0].is_dir():
        meta = (files[0] / "metadata.yaml").read_text(errors="replace")
        return "rosbag2-sqlite3" if "sqlite3" in meta else "rosbag2-mcap"
    return "rosbag2-sqlite3" if ".db3" in suffixes else "rosbag2-mcap"


def _open_per_topic(files, ros_version, label, why: str):
    """Open with the per-format readers; register each connection's types on its own, skip failures."""
    readers = []
    try:
        for f in files:
            r = Reader1(f) if ros_version == 1 else Reader2(f)
            r.open()
            readers.append(r)
    except (Reader1Error, Reader2Error) as err:
        for r in readers:
            r.close()
        _diagnose(files, label, _one_line(err))
    store = get_typestore(Stores.EMPTY)
    default = seam_typestore(ros_version)
    conns, skipped, bad_types = [], [], {}
    for reader in readers:
        for c in reader.connections:
            reason = bad_types.get(c.msgtype)
            if reason is None and c.msgtype not in store.fielddefs:
                reason = _register(store, c, default, ros_version)
                if reason:
                    bad_types[c.msgtype] = reason
            if reason:
                skipped.append(Skipped(c.topic, c.msgtype, c.msgcount, reason))
            else:
                conns.append((c.topic, c.msgtype, c.msgcount, c))
    backend = _PerTopicBackend(readers, store, conns)
    storage = _storage_name(files, None)
    return backend, storage, skipped


def _register(store, conn, default, ros_version) -> str | None:
    """Register the types of one connection; the reason it cannot be decoded, or None."""
    msgtype = conn.msgtype
    kind = "a service-event type" if "/srv/" in msgtype else "its type"
    if getattr(conn, "unsupported", ""):
        return conn.unsupported
    try:
        fmt, text = conn.msgdef.format, conn.msgdef.data
        if fmt == MessageDefinitionFormat.MSG:
            types = get_types_from_msg(text, msgtype)
        elif fmt == MessageDefinitionFormat.IDL:
            types = {}
            parts = text.split(_IDL_SEP)[1:] if text.startswith(_IDL_SEP + "IDL: ") else [text]
            for part in parts:
                types.update(get_types_from_idl(part.split("\n", 1)[1] if part.startswith("IDL: ") else part))
        elif msgtype in default.fielddefs:
            types = {name: default.fielddefs[name] for name in _closure(default, msgtype)}
        else:
            return f"{kind} is not defined in the recording and is not a standard type"
        store.register(types)
    except Exception as err:  # noqa: BLE001  (a definition rosbags cannot take, whatever the reason)
        text = _one_line(err)
        if "Could not parse" in text:
            text = "rosbags cannot parse its definition"
        return f"{kind} cannot be registered: {text}"
    if msgtype not in store.fielddefs:
        return f"{kind} is not among the types its definition declares"
    if conn.digest:
        try:
            have = store.hash_rihs01(msgtype) if ros_version == 2 else store.generate_msgdef(msgtype)[1]
        except (TypesysError, KeyError) as err:
            return f"{kind} cannot be hashed: {_one_line(err)}"
        if have != conn.digest:
            return f"its definition does not match its hash ({have} != {conn.digest})"
    return None


def _closure(store, msgtype: str) -> set[str]:
    """msgtype and every type its fields use (from a typestore's fielddefs)."""
    out, todo = set(), [msgtype]
    while todo:
        name = todo.pop()
        if name in out or name not in store.fielddefs:
            continue
        out.add(name)
        for _, (kind, detail) in store.fielddefs[name][1]:
            todo.extend(_names_in(detail))
    return out


def _names_in(detail) -> list[str]:
    if isinstance(detail, str):
        return [detail]
    if isinstance(detail, tuple):
        found = []
        for d in detail:
            if isinstance(d, tuple) and len(d) == 2 and hasattr(d[0], "name"):
                found.extend(_names_in(d[1]))
            elif isinstance(d, str) and "/" in d:
                found.append(d)
        return found
    return []


def _channels(backend: _Backend, skipped: list[Skipped]) -> tuple[dict[str, Channel], list[Skipped]]:
    """Group connections by topic; a topic whose connections disagree on the type, or whose type the
    typestore lacks, is skipped."""
    by_topic: dict[str, list] = {}
    for topic, msgtype, count, _ in backend.conns:
        by_topic.setdefault(topic, []).append((msgtype, count))
    channels = {}
    skipped = list(skipped)
    keep = []
    for topic, items in sorted(by_topic.items()):
        types = {t for t, _ in items}
        count = sum(c for _, c in items)
        if len(types) > 1:
            skipped.append(Skipped(topic, "/".join(sorted(types)), count,
                                   f"recorded with {len(types)} different types"))
            continue
        msgtype = types.pop()
        if msgtype not in backend.store.fielddefs:
            skipped.append(Skipped(topic, msgtype, count, "its type is unknown (no definition in the recording, not a standard ROS type)"))
            continue
        channels[topic] = Channel(topic, msgtype, count)
        keep.append(topic)
    backend.conns = [c for c in backend.conns if c[0] in channels]
    return channels, skipped


# ---------------------------------------------------------------------------------------------------
# damaged files: a clear diagnosis, or salvage for MCAP


def _diagnose(files: list[Path], label: Path, text: str):
    """Turn a reader's refusal into one clear line (or into a salvage, for MCAP without footer)."""
    mcaps = [f for f in files if f.suffix == ".mcap"]
    if files[0].is_dir():
        mcaps = _folder_storage(files[0], ".mcap")
    if "end magic" in text or "Invalid MCAP footer" in text or "summary offset" in text:
        bad = [f for f in mcaps if not _mcap_has_footer(f)]
        if bad:
            where = "" if label.is_file() else f" in {', '.join(f.name for f in bad)}"
            raise _NeedsSalvage(mcaps, f"no MCAP footer{where}")
    for f in (files if not files[0].is_dir() else _folder_storage(files[0], None)):
        if f.suffix == ".bag":
            _check_ros1(f, text)
        elif f.suffix == ".db3":
            _check_sqlite(f, text)
        elif f.suffix == ".mcap":
            _check_mcap_start(f, text)
    if "database files are missing" in text:
        names = ", ".join(Path(x).name for x in text.split("[", 1)[-1].strip("]").replace("'", "").split(", "))
        raise RecordingError(f"{label}: files that metadata.yaml lists are missing: {names}")
    if "metadata" in text or "A metadata key" in text:
        raise RecordingError(f"{label}: damaged metadata.yaml: {text}")
    raise RecordingError(f"{label}: cannot be read: {text}")


def _folder_storage(folder: Path, suffix: str | None) -> list[Path]:
    return sorted(x for x in folder.iterdir() if x.suffix in ((suffix,) if suffix else ROS2_SUFFIXES))


def _mcap_has_footer(path: Path) -> bool:
    size = path.stat().st_size
    if size < 8 + 9 + 20 + 8:
        return False
    with path.open("rb") as f:
        f.seek(size - 8 - 29)
        tail = f.read(37)
    return tail[0] == 0x02 and tail[-8:] == b"\x89MCAP0\r\n"


def _check_mcap_start(path: Path, text: str) -> None:
    size, magic = _head(path, 8)
    if magic != b"\x89MCAP0\r\n":
        raise RecordingError(f"{path}: not an MCAP file (its first bytes are not the MCAP magic)")


def _check_ros1(path: Path, text: str) -> None:
    size, head = _head(path, 4096)
    if not head.startswith(b"#ROSBAG V2.0\n"):
        raise RecordingError(f"{path}: not a ROS 1 bag (version 2.0 magic missing)")
    index_pos = _ros1_index_pos(head[13:])
    if index_pos is None:
        raise RecordingError(f"{path}: truncated file: its bag header record is cut ({size} bytes)")
    if index_pos == 0:
        raise RecordingError(f"{path}: the bag was never closed (no index; a recorder that crashed?): "
                             "rebuild it with `rosbag reindex`")
    if index_pos >= size:
        raise RecordingError(f"{path}: truncated file: {size} bytes, but its index starts at byte {index_pos} "
                             "(rebuild it with `rosbag reindex`)")
    raise RecordingError(f"{path}: damaged ROS 1 bag: {text}")


def _head(path: Path, n: int) -> tuple[int, bytes]:
    """(size, first n bytes) of a file that is not empty."""
    size = path.stat().st_size
    if size == 0:
        raise RecordingError(f"{path}: empty file (0 bytes)")
    with path.open("rb") as f:
        return size, f.read(n)


def _ros1_index_pos(rec: bytes) -> int | None:
    """index_pos from the ROS 1 bag header record (op 0x03), or None if the record is cut."""
    if len(rec) < 4:
        return None
    (hlen,) = struct.unpack_from("<I", rec, 0)
    if len(rec) < 4 + hlen:
        return None
    pos, end = 4, 4 + hlen
    fields = {}
    while pos + 4 <= end:
        (flen,) = struct.unpack_from("<I", rec, pos)
        name, _, value = rec[pos + 4:pos + 4 + flen].partition(b"=")
        fields[name] = value
        pos += 4 + flen
    value = fields.get(b"index_pos")
    if value is None or len(value) != 8:
        return None
    return struct.unpack("<Q", value)[0]


def _check_sqlite(path: Path, text: str) -> None:
    size, head = _head(path, 100)
    if not head.startswith(b"SQLite format 3\x00"):
        raise RecordingError(f"{path}: not an SQLite database (rosbag2 .db3 expected)")
    if len(head) == 100:
        (page,) = struct.unpack_from(">H", head, 16)
        page = 65536 if page == 1 else page
        (pages,) = struct.unpack_from(">I", head, 28)
        if pages and size < page * pages:
            raise RecordingError(f"{path}: truncated file: {size} bytes, but its header declares "
                                 f"{pages} pages of {page} bytes ({pages * page} bytes)")
    raise RecordingError(f"{path}: damaged SQLite database: {text}")


def _open_salvaged(label: Path, files: list[Path], reason: str):
    from .salvage import salvage_mcap

    store = get_typestore(Stores.EMPTY)
    default = seam_typestore(2)
    conns, skipped, messages, notes, stops = [], [], [], [], []
    bad_types: dict[str, str] = {}
    registered: set[str] = set()
    for f in files:
        part = salvage_mcap(f)
        notes.append(part.note)
        stops.append(f"{f.name}: {part.stop}")
        for ch in part.channels.values():
            reason_t = bad_types.get(ch.msgtype)
            if reason_t is None and ch.msgtype not in registered:
                reason_t = _register(store, ch, default, 2)
                if reason_t:
                    bad_types[ch.msgtype] = reason_t
                else:
                    registered.add(ch.msgtype)
            if reason_t:
                skipped.append(Skipped(ch.topic, ch.msgtype, ch.msgcount, reason_t))
            else:
                conns.append((ch.topic, ch.msgtype, ch.msgcount, ch))
        messages.extend(part.messages)
    messages = [m for m in messages if m.msgtype in registered]
    messages.sort(key=lambda m: m.log_ns)
    if not messages and not conns:
        raise RecordingError(f"{label}: {reason} (truncated, or left by a crash), and the mcap stream reader "
                             f"salvaged no message from it ({'; '.join(stops)})")
    return _SalvagedBackend(store, conns, messages), "mcap-salvaged", skipped, tuple(notes)


def _one_line(err: BaseException, limit: int = 200) -> str:
    """The first line of an exception's text (its type name if it has none), at most ``limit`` characters."""
    if isinstance(err, (Reader1Error, Reader2Error, AnyReaderError)) and err.args:
        text = " ".join(str(a) for a in err.args)
    else:
        text = str(err)
    text = text.strip().splitlines()[0].strip() if text.strip() else ""
    text = text.rstrip(".: ") or type(err).__name__
    if not isinstance(err, (Reader1Error, Reader2Error, AnyReaderError, RecordingError)):
        text = f"{type(err).__name__}: {text}" if text != type(err).__name__ else text
    return text if len(text) <= limit else text[:limit - 3] + "..."
