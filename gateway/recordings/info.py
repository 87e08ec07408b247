"""What a recording holds, per topic: type, count, rate, intervals, gaps, time going backwards.

Rates and intervals are taken on the log time (when the recorder received each message, which is the
order rosbags yields them in). Time going backwards is looked for in the header stamps (the capture
times the sensors wrote), where it happens in practice; the mean lag of log time behind the stamps is
reported too, because it decides which clock a replay should follow.
"""
from __future__ import annotations

from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from .bag import Skipped, open_recording

GAP_FACTOR = 3.0   # an interval longer than this many median intervals is a gap


@dataclass(frozen=True)
class Gap:
    after_ns: int        # log time of the message before the gap
    length_s: float


@dataclass(frozen=True)
class Backwards:
    index: int           # message index (0-based, in log order) whose stamp is earlier than the one before
    stamp_ns: int
    previous_ns: int


@dataclass(frozen=True)
class TopicStats:
    topic: str
    msgtype: str
    count: int
    start_ns: int | None
    end_ns: int | None
    interval_median_s: float | None
    interval_min_s: float | None
    interval_max_s: float | None
    gaps: tuple[Gap, ...]
    has_stamps: bool
    backwards: tuple[Backwards, ...]
    stamp_lag_mean_s: float | None      # mean of (log time - header stamp)

    @property
    def duration_s(self) -> float:
        return 0.0 if self.start_ns is None else (self.end_ns - self.start_ns) * 1e-9

    @property
    def rate_hz(self) -> float | None:
        """Mean rate: (count - 1) intervals over the duration; None with fewer than two messages."""
        if self.count < 2 or self.duration_s <= 0:
            return None
        return (self.count - 1) / self.duration_s

    @property
    def empty(self) -> bool:
        return self.count == 0


@dataclass(frozen=True)
class BagInfo:
    path: Path
    storage: str
    ros_version: int
    files: tuple[Path, ...]
    topics: tuple[TopicStats, ...]
    skipped: tuple[Skipped, ...]
    notes: tuple[str, ...]

    @property
    def message_count(self) -> int:
        return sum(t.count for t in self.topics)

    @property
    def start_ns(self) -> int | None:
        starts = [t.start_ns for t in self.topics if t.start_ns is not None]
        return min(starts) if starts else None

    @property
    def end_ns(self) -> int | None:
        ends = [t.end_ns for t in self.topics if t.end_ns is not None]
        return max(ends) if ends else None

    @property
    def duration_s(self) -> float:
        return 0.0 if self.start_ns is None else (self.end_ns - self.start_ns) * 1e-9

    def topic(self, name: str) -> TopicStats:
        for t in self.topics:
            if t.topic == name:
                return t
        raise KeyError(name)

    def render(self) -> str:
        """A text table for people, as ``hil bag info`` prints it."""
        lines = [f"recording  {self.path}  ({self.storage}, ROS {self.ros_version}, "
                 f"{len(self.files)} file{'s' if len(self.files) != 1 else ''})"]
        if self.start_ns is None:
            lines.append("no messages in the topics read")
        else:
            lines.append(f"start      {_when(self.start_ns)}")
            lines.append(f"end        {_when(self.end_ns)}")
            lines.append(f"duration   {_dur(self.duration_s)}, {self.message_count} messages on "
                         f"{len(self.topics)} topics")
        head = ("topic", "type", "count", "rate Hz", "interval min/median/max", "duration", "gaps",
                "backwards", "lag")
        rows = [head]
        for t in self.topics:
            rate = "-" if t.rate_hz is None else f"{t.rate_hz:.4g}"
            iv = "-" if t.interval_min_s is None else "/".join(
                _dur(x) for x in (t.interval_min_s, t.interval_median_s, t.interval_max_s))
            back = "-" if not t.has_stamps else str(len(t.backwards))
            lag = "-" if t.stamp_lag_mean_s is None else _dur(t.stamp_lag_mean_s)
            count = "0 (empty)" if t.empty else str(t.count)
            rows.append((t.topic, t.msgtype, count, rate, iv, _dur(t.duration_s), str(len(t.gaps)), back, lag))
        widths = [max(len(r[i]) for r in rows) for i in range(len(head))]
        for r in rows if len(rows) > 1 else ():
            lines.append("  ".join(c.ljust(w) if i < 2 else c.rjust(w) for i, (c, w) in enumerate(zip(r, widths))))
        for t in self.topics:
            if t.gaps:
                longest = max(t.gaps, key=lambda g: g.length_s)
                lines.append(f"gaps       {t.topic}: {len(t.gaps)} intervals longer than {GAP_FACTOR:g}x the median "
                             f"({_dur(t.interval_median_s)}); longest {_dur(longest.length_s)} after "
                             f"{_when(longest.after_ns)}")
            if t.backwards:
                worst = max(t.backwards, key=lambda b: b.previous_ns - b.stamp_ns)
                lines.append(f"backwards  {t.topic}: header stamps go backwards {len(t.backwards)} times; worst at "
                             f"message {worst.index}, {_dur((worst.previous_ns - worst.stamp_ns) * 1e-9)} before "
                             "the stamp preceding it")
        for s in self.skipped:
            lines.append(f"skipped    {s}")
        for n in self.notes:
            lines.append(f"note       {n}")
        return "\n".join(lines)

    __str__ = render


def info(path) -> BagInfo:
    """Statistics of every decodable topic of a recording (see the module docstring)."""
    with open_recording(path) as rec:
        log: dict[str, list[int]] = {t: [] for t in rec.channels}
        stamps: dict[str, list[int]] = {t: [] for t in rec.channels if rec.has_header(rec.channels[t].msgtype)}
        for msg in rec.messages():
            log[msg.topic].append(msg.log_ns)
            if msg.topic in stamps:
                stamps[msg.topic].append(rec.header_stamp_ns(msg))
        topics = tuple(_stats(c.topic, c.msgtype, log[c.topic], stamps.get(c.topic)) for c in rec.channels.values())
        return BagInfo(rec.path, rec.storage, rec.ros_version, rec.files, topics, rec.skipped, rec.notes)


def _stats(topic: str, msgtype: str, log_ns: list[int], stamps: list[int] | None) -> TopicStats:
    t = np.asarray(log_ns, dtype=np.int64)
    n = len(t)
    med = lo = hi = None
    gaps: tuple[Gap, ...] = ()
    if n >= 2:
        dt = np.diff(t) * 1e-9
        med, lo, hi = float(np.median(dt)), float(dt.min()), float(dt.max())
        if n >= 3 and med > 0:
            idx = np.flatnonzero(dt > GAP_FACTOR * med)
            gaps = tuple(Gap(int(t[i]), float(dt[i])) for i in idx)
    backwards: tuple[Backwards, ...] = ()
    lag = None
    if stamps is not None and n:
        s = np.asarray(stamps, dtype=np.int64)
        idx = np.flatnonzero(np.diff(s) < 0) + 1
        backwards = tuple(Backwards(int(i), int(s[i]), int(s[i - 1])) for i in idx)
        lag = float(np.mean((t - s) * 1e-9))
    return TopicStats(topic, msgtype, n, int(t.min()) if n else None, int(t.max()) if n else None,
                      med, lo, hi, gaps, stamps is not None, backwards, lag)


def _dur(x: float) -> str:
    """A duration with a unit that suits its size (3 significant digits)."""
    a = abs(x)
    for unit, scale in (("s", 1.0), ("ms", 1e-3), ("us", 1e-6)):
        if a >= scale:
            return f"{x / scale:.4g} {unit}"
    return f"{x * 1e9:.4g} ns"


def _when(ns: int) -> str:
    dt = datetime.fromtimestamp(ns // 1_000_000_000, tz=timezone.utc)
    return f"{dt:%Y-%m-%dT%H:%M:%S}.{ns % 1_000_000_000:09d}Z ({ns} ns)"
