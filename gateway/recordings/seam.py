"""read_seam: a recording's seam frames as a SeamTrack, from SeamFrame messages or from laser profiles.

Which topic: the one given; else the SeamFrame topic (``/seam/frames`` if there are several); else the
one LaserScan or PointCloud2 topic, run through an extractor. Sensor poses: the given pose topic; else a
PoseStamped topic named ``…sensor_pose``; else the tf chain from the world (tf root) to the frames'
frame_id; else none. Ground truth: ``/seam/truth`` (and ``/seam/truth_world``) where present.
"""
from __future__ import annotations

from collections import Counter
from typing import Callable

import numpy as np

from .bag import Recording, open_recording
from .errors import RecordingError, SeamRecordingError
from .fillet import FilletExtractor
from .groove import GrooveExtractor
from .msgtypes import (LASER_SCAN, POINT_CLOUD2, POINT_STAMPED, POSE_STAMPED, SEAM_FRAME, TF_MESSAGE,
                       JointType)
from .poses import PoseSeries, TfTree
from .profiles import ProfileDecoder, ProfileGeometry, stamp_ns
from .seampoint import SeamPoint
from .track import SanityLimits, SeamTrack, SeamTruth

PROFILE_TYPES = (LASER_SCAN, POINT_CLOUD2)
TRUTH_TOPIC, TRUTH_WORLD_TOPIC = "/seam/truth", "/seam/truth_world"
AUTO_SAMPLE = 20          # profiles the "auto" extractor choice looks at

Extractor = Callable[[np.ndarray, np.ndarray], SeamPoint]


def read_seam(path, topic: str | None = None, *, extractor: "str | Extractor" = "auto",
              geometry: ProfileGeometry | None = None, pose_topic: str | None = None,
              world_frame: str | None = None, limits: SanityLimits | None = None) -> SeamTrack:
    """Read the seam frames of a recording (see the module docstring for how topics are chosen).

    ``extractor`` (laser profiles only): "fillet", "groove" (butt and V-groove), "auto" (whichever of the
    two finds more seams, weighted by quality, on the first profiles; then used for all), or any callable
    ``(y, z) -> SeamPoint``. ``geometry``: how profile messages map onto the measuring frame.
    Raises SeamRecordingError when the recording holds no seam data, RecordingError when it is damaged
    or implausible (stamps going backwards, values beyond ``limits``, an empty topic).
    """
    limits = limits or SanityLimits()
    with open_recording(path) as rec:
        topic, msgtype = _choose_topic(rec, topic)
        label = f"{rec.path}: {topic}"
        if rec.channels[topic].count == 0:
            raise SeamRecordingError(f"{label}: the topic is empty (0 messages)")
        if msgtype == SEAM_FRAME or msgtype.endswith("/SeamFrame"):
            cols, frame_id, notes, reasons, name = _read_frames(rec, topic, label), None, [], {}, None
            frame_id = cols.pop("frame_id")
        else:
            cols, frame_id, notes, reasons, name = _read_profiles(rec, topic, msgtype, label, extractor, geometry)
        _check(cols, label, limits)
        pose, pose_frame, pose_source, pose_notes = _poses(rec, frame_id, cols["stamp_ns"], pose_topic, world_frame)
        truth = _truth(rec)
        return SeamTrack(rec.path, topic, msgtype, name, frame_id, pose=pose, pose_frame=pose_frame,
                         pose_source=pose_source, truth=truth, notes=tuple(list(rec.notes) + notes + pose_notes),
                         invalid_reasons=reasons, **cols)


def _choose_topic(rec: Recording, topic: str | None) -> tuple[str, str]:
    if topic is not None:
        if topic not in rec.channels:
            skipped = next((s for s in rec.skipped if s.topic == topic), None)
            if skipped:
                raise SeamRecordingError(f"{rec.path}: topic {topic} cannot be read: {skipped.reason}")
            raise SeamRecordingError(f"{rec.path}: no topic {topic}; it has {rec.describe_topics()}")
        msgtype = rec.channels[topic].msgtype
        if not (msgtype == SEAM_FRAME or msgtype.endswith("/SeamFrame") or msgtype in PROFILE_TYPES):
            raise SeamRecordingError(f"{rec.path}: topic {topic} is {msgtype}, not seam frames or laser profiles "
                                     f"({SEAM_FRAME}, LaserScan, PointCloud2)")
        return topic, msgtype
    seam = [c for c in rec.channels.values() if c.msgtype == SEAM_FRAME or c.msgtype.endswith("/SeamFrame")]
    if len(seam) > 1:
        named = [c for c in seam if c.topic == "/seam/frames"]
        if not named:
            raise SeamRecordingError(f"{rec.path}: several seam-frame topics ({', '.join(c.topic for c in seam)}); "
                                     "choose one with topic=")
        seam = named
    if seam:
        return seam[0].topic, seam[0].msgtype
    profiles = [c for c in rec.channels.values() if c.msgtype in PROFILE_TYPES]
    if len(profiles) == 1:
        return profiles[0].topic, profiles[0].msgtype
    if len(profiles) > 1:
        raise SeamRecordingError(f"{rec.path}: no seam frames, and several laser-profile topics "
                                 f"({', '.join(c.topic + ' ' + c.msgtype.rsplit('/', 1)[-1] for c in profiles)}); "
                                 "choose one with topic=")
    raise SeamRecordingError(f"{rec.path}: not a seam recording (no {SEAM_FRAME}, LaserScan or PointCloud2 "
                             f"topic); it has {rec.describe_topics()}")


def _read_frames(rec: Recording, topic: str, label: str) -> dict:
    stamps, logs, seq, lat, hei, qual, val, joint, gap, frames = ([] for _ in range(10))
    for m in rec.messages([topic]):
        f = rec.decode(m)
        stamps.append(stamp_ns(f.header))
        logs.append(m.log_ns)
        seq.append(f.seq)
        lat.append(f.lateral)
        hei.append(f.height)
        qual.append(f.quality)
        val.append(f.valid)
        joint.append(f.joint_type)
        gap.append(f.gap)
        frames.append(f.header.frame_id)
    ids = Counter(frames)
    if len(ids) > 1:
        raise RecordingError(f"{label}: frames come in {len(ids)} different frame_ids ({', '.join(ids)}); "
                             "one sensor frame expected")
    cols = _columns(stamps, logs, seq, lat, hei, qual, val, joint, gap)
    cols["frame_id"] = frames[0] if frames else ""
    return cols


def _columns(stamps, logs, seq, lat, hei, qual, val, joint, gap) -> dict:
    return {"stamp_ns": np.asarray(stamps, dtype=np.int64), "log_ns": np.asarray(logs, dtype=np.int64),
            "seq": np.asarray(seq, dtype=np.uint32), "lateral": np.asarray(lat, dtype=float),
            "height": np.asarray(hei, dtype=float), "quality": np.asarray(qual, dtype=np.float32),
            "valid": np.asarray(val, dtype=bool), "joint_type": np.asarray(joint, dtype=np.uint8),
            "gap": np.asarray(gap, dtype=np.float32)}


def _read_profiles(rec, topic, msgtype, label, extractor, geometry):
    decoder = ProfileDecoder(topic, msgtype, geometry, label)
    profiles, logs, seqs = [], [], []
    for m in rec.messages([topic]):
        msg = rec.decode(m)
        profiles.append(decoder(msg))
        logs.append(m.log_ns)
        seqs.append(getattr(msg.header, "seq", len(seqs)))
    name, fn = _extractor(extractor, profiles, label)
    points = [fn(p.y, p.z) for p in profiles]
    valid = [p.valid for p in points]
    reasons = dict(Counter(p.reason for p in points if not p.valid))
    if not any(valid):
        common = max(reasons, key=reasons.get) if reasons else "no profiles"
        raise SeamRecordingError(f"{label}: none of its {len(points)} profiles gives a seam with the {name} "
                                 f"extractor (most often: {common}); not a seam-sensor recording, or another joint?")
    frame_ids = Counter(p.frame_id for p in profiles)
    notes = []
    if not msgtype.endswith("SeamFrame"):
        notes.append(f"{topic}: seam frames extracted from {len(profiles)} {msgtype.rsplit('/', 1)[-1]} profiles "
                     f"with the {name} extractor ({sum(valid)} valid)")
    if decoder._standoff is not None and decoder.geometry.scan_standoff is None and msgtype == LASER_SCAN:
        notes.append(f"{topic}: LaserScan standoff taken from the first profile: {decoder._standoff:.4g} m")
    cols = _columns([p.stamp_ns for p in profiles], logs, seqs, [p.lateral for p in points],
                    [p.height for p in points], [p.quality for p in points], valid,
                    [int(p.joint_type) for p in points], [p.gap for p in points])
    return cols, frame_ids.most_common(1)[0][0], notes, reasons, name


def _extractor(extractor, profiles, label) -> tuple[str, Extractor]:
    if callable(extractor):
        return getattr(extractor, "__name__", type(extractor).__name__), extractor
    choices = {"fillet": FilletExtractor, "groove": GrooveExtractor}
    if extractor in choices:
        return extractor, choices[extractor]()
    if extractor != "auto":
        raise SeamRecordingError(f"{label}: unknown extractor {extractor!r} (fillet, groove, auto, or a callable)")
    sample = [p for p in profiles if p.count > 0][:AUTO_SAMPLE]
    best, score = None, -1.0
    for name, cls in choices.items():
        fn = cls()
        s = sum(r.quality for r in (fn(p.y, p.z) for p in sample) if r.valid)
        if s > score:
            best, score = (name, fn), s
    return best


def _check(cols: dict, label: str, limits: SanityLimits) -> None:
    """Implausible frames make the whole recording suspect: one clear line, no partial result."""
    n = len(cols["stamp_ns"])
    back = np.flatnonzero(np.diff(cols["stamp_ns"]) < 0)
    if len(back):
        i = int(back[0]) + 1
        dt = (cols["stamp_ns"][i - 1] - cols["stamp_ns"][i]) * 1e-9
        raise RecordingError(f"{label}: capture stamps go backwards at frame {i} of {n} ({dt * 1e3:.3f} ms "
                             f"before the previous frame; {len(back)} times in all)")
    v = cols["valid"]
    for name, limit in (("lateral", limits.max_lateral), ("height", limits.max_height)):
        x = cols[name]
        bad = np.flatnonzero(v & ~np.isfinite(x))
        if len(bad):
            raise RecordingError(f"{label}: frame {int(bad[0])} is valid but its {name} is {x[bad[0]]}")
        bad = np.flatnonzero(v & (np.abs(x) > limit))
        if len(bad):
            i = int(bad[0])
            raise RecordingError(f"{label}: frame {i}: {name} {x[i]:.6g} m is beyond the sanity limit "
                                 f"+-{limit:g} m ({len(bad)} frames in all): millimetres written as metres?")
    q = cols["quality"]
    bad = np.flatnonzero(~((q >= 0) & (q <= 1)))
    if len(bad):
        raise RecordingError(f"{label}: frame {int(bad[0])}: quality {q[bad[0]]:.6g} outside 0..1")
    known = np.isin(cols["joint_type"], [int(j) for j in JointType])
    if not known.all():
        i = int(np.flatnonzero(~known)[0])
        raise RecordingError(f"{label}: frame {i}: unknown joint_type {int(cols['joint_type'][i])}")
    g = cols["gap"]
    bad = np.flatnonzero(v & ~((g >= 0) & (g <= limits.max_gap)))
    if len(bad):
        i = int(bad[0])
        raise RecordingError(f"{label}: frame {i}: gap {g[i]:.6g} m outside 0..{limits.max_gap:g} m "
                             "(millimetres written as metres?)")


def _poses(rec: Recording, frame_id: str, stamps: np.ndarray, pose_topic, world_frame):
    """(N×7 poses or None, world frame name, source, notes)."""
    notes: list[str] = []
    if pose_topic is None:
        named = [c.topic for c in rec.channels.values() if c.msgtype == POSE_STAMPED and c.topic.endswith("sensor_pose")]
        if len(named) == 1:
            pose_topic = named[0]
        elif len(named) > 1:
            notes.append(f"several sensor-pose topics ({', '.join(named)}): none used; choose one with pose_topic=")
    if pose_topic is not None:
        if pose_topic not in rec.channels or rec.channels[pose_topic].msgtype != POSE_STAMPED:
            have = rec.channels.get(pose_topic)
            raise SeamRecordingError(f"{rec.path}: pose topic {pose_topic} is "
                                     f"{'missing' if have is None else have.msgtype + ', not PoseStamped'}")
        t, rows, frames = [], [], Counter()
        for m in rec.messages([pose_topic]):
            p = rec.decode(m)
            t.append(stamp_ns(p.header))
            o, q = p.pose.position, p.pose.orientation
            rows.append([o.x, o.y, o.z, q.x, q.y, q.z, q.w])
            frames[p.header.frame_id] += 1
        if not t:
            notes.append(f"{pose_topic}: empty, no sensor pose")
            return None, None, None, notes
        pose = PoseSeries(np.array(t), np.array(rows)).at(stamps)
        _note_uncovered(pose, pose_topic, notes)
        return pose, frames.most_common(1)[0][0], pose_topic, notes
    tf_topics = [c.topic for c in rec.channels.values() if c.msgtype == TF_MESSAGE]
    if tf_topics and frame_id:
        tree = TfTree()
        for m in rec.messages(tf_topics):
            tree.add(rec.decode(m), static=m.topic.endswith("tf_static"))
        pose = tree.pose_at(frame_id, stamps, world_frame)
        notes.extend(tree.conflicts[:1])
        if pose is not None:
            world = world_frame or tree.root(frame_id)
            _note_uncovered(pose, "tf", notes)
            return pose, world, f"tf {world} -> {frame_id.lstrip('/')}", notes
        notes.append(f"tf has no chain to the sensor frame {frame_id!r}: no sensor pose")
        return None, None, None, notes
    notes.append("no sensor pose in the recording (no sensor_pose topic, no tf): assume the nominal path")
    return None, None, None, notes


def _note_uncovered(pose: np.ndarray, source: str, notes: list[str]) -> None:
    missing = int(np.isnan(pose[:, 0]).sum())
    if missing:
        notes.append(f"{source}: {missing} of {len(pose)} captures lie outside the poses' time span (pose NaN)")


def _truth(rec: Recording) -> SeamTruth | None:
    if rec.channels.get(TRUTH_TOPIC, None) is None or rec.channels[TRUTH_TOPIC].msgtype != POINT_STAMPED:
        return None
    t, lat, hei = [], [], []
    for m in rec.messages([TRUTH_TOPIC]):
        p = rec.decode(m)
        t.append(stamp_ns(p.header))
        lat.append(p.point.y)
        hei.append(p.point.z)
    world = None
    ch = rec.channels.get(TRUTH_WORLD_TOPIC)
    if ch is not None and ch.msgtype == POINT_STAMPED:
        pts = [rec.decode(m).point for m in rec.messages([TRUTH_WORLD_TOPIC])]
        world = np.array([[p.x, p.y, p.z] for p in pts]) if len(pts) == len(t) else None
    return SeamTruth(np.asarray(t, dtype=np.int64), np.asarray(lat), np.asarray(hei), world)
