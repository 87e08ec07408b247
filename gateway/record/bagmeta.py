"""metadata.yaml beside the MCAP files, so a run folder is also a rosbag2 bag.

rosbags' AnyReader (and ``ros2 bag info/play``) open a folder through its metadata.yaml; the figures in it
(topics, types, counts, times) are read back from the MCAP summaries, so they always match the files.
"""
from __future__ import annotations

from pathlib import Path

import yaml
from mcap.exceptions import McapError
from mcap.reader import make_reader

from .errors import RecordError
from .messages import type_hash

BAG_VERSION = 8            # rosbag2 metadata version (Iron and newer; rosbags reads it)


def mcap_summary(path: Path):
    """The summary of a complete MCAP file (RecordError if it has none)."""
    try:
        with Path(path).open("rb") as f:
            summary = make_reader(f).get_summary()
    except (McapError, OSError, ValueError, EOFError) as err:
        raise RecordError(f"{path}: cannot read its MCAP summary: {err}") from None
    if summary is None or summary.statistics is None:
        raise RecordError(f"{path}: no MCAP summary (cut by a crash? run `hil log repair {path}`)")
    return summary


def write_metadata(folder: Path, files: list[Path], custom: dict | None = None) -> Path:
    topics: dict[str, dict] = {}
    entries = []
    start, end, total = None, None, 0
    for path in files:
        s = mcap_summary(path)
        st = s.statistics
        for cid, ch in s.channels.items():
            schema = s.schemas.get(ch.schema_id)
            t = topics.setdefault(ch.topic, {"type": schema.name if schema else "", "count": 0})
            t["count"] += st.channel_message_counts.get(cid, 0)
        if st.message_count:
            start = st.message_start_time if start is None else min(start, st.message_start_time)
            end = st.message_end_time if end is None else max(end, st.message_end_time)
        total += st.message_count
        entries.append({"path": path.name,
                        "starting_time": {"nanoseconds_since_epoch": int(st.message_start_time)},
                        "duration": {"nanoseconds": int(st.message_end_time - st.message_start_time)},
                        "message_count": int(st.message_count)})
    start = start or 0
    info = {
        "version": BAG_VERSION,
        "storage_identifier": "mcap",
        "duration": {"nanoseconds": int((end or start) - start)},
        "starting_time": {"nanoseconds_since_epoch": int(start)},
        "message_count": int(total),
        "topics_with_message_count": [
            {"topic_metadata": {"name": name, "type": t["type"], "serialization_format": "cdr",
                                "offered_qos_profiles": "", "type_description_hash": type_hash(t["type"])},
             "message_count": int(t["count"])}
            for name, t in topics.items()],
        "compression_format": "",
        "compression_mode": "",
        "relative_file_paths": [p.name for p in files],
        "files": entries,
        "custom_data": {str(k): str(v) for k, v in (custom or {}).items()},
        "ros_distro": "humble",
    }
    out = Path(folder) / "metadata.yaml"
    out.write_text(yaml.safe_dump({"rosbag2_bagfile_information": info}, sort_keys=False))
    return out
