"""make_recording: a ROS 2 MCAP seam recording, as a sensor moved along the given capture poses would
have made it, with ground truth; reproducible from the description's seed.

Topics (all stamped with the capture time):
- ``/seam/frames`` (hil_msgs/msg/SeamFrame, measuring frame): measured = true deviation + noise, spatter
  outliers, dropouts (valid false, NaN values); logged at capture + latency (never before the previous
  frame: one sensor link delivers in order).
- ``/seam/sensor_pose`` (geometry_msgs/msg/PoseStamped, world): the capture pose, logged at capture.
- ``/seam/truth`` (geometry_msgs/msg/PointStamped, measuring frame): the true seam point (0, lateral,
  height), every frame including dropouts.
- ``/seam/truth_world`` (geometry_msgs/msg/PointStamped, world): the same point in the world.
The description (YAML) and the seed go into the bag's custom data.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .description import SeamDescription
from .errors import SeamDescriptionError
from .msgtypes import POINT_STAMPED, POSE_STAMPED, SEAM_FRAME, JointType, typestore
from .poses import quat_rotate
from .rosmsgs import McapBagWriter, header, point_stamped, pose_stamped
from .sensor_path import SensorPath
from .track import SanityLimits

FRAMES, SENSOR_POSE, TRUTH, TRUTH_WORLD = "/seam/frames", "/seam/sensor_pose", "/seam/truth", "/seam/truth_world"


def simulate_frames(description: SeamDescription, poses: SensorPath) -> dict:
    """The frames a recording made from these holds, as arrays (what make_recording writes).

    Draws come from one generator seeded by the description, in a fixed order and always for every
    frame, so the same inputs give the same recording.
    """
    d, m = description, description.sensor
    n = len(poses)
    rng = np.random.default_rng(d.seed)
    s = poses.s
    lat_true, h_true = d.lateral_at(s), d.height_at(s)
    limits = SanityLimits()
    for name, v, lim in (("lateral", lat_true, limits.max_lateral), ("height", h_true, limits.max_height)):
        if (np.abs(v) > lim).any():
            i = int(np.argmax(np.abs(v)))
            raise SeamDescriptionError(f"{d.source}: the true {name} deviation reaches {v[i]:.4g} m at "
                                       f"s = {s[i]:.4g} m, beyond what a sensor reports (+-{lim:g} m)")
    noise_l = rng.normal(0.0, 1.0, n) * m.noise_lateral
    noise_h = rng.normal(0.0, 1.0, n) * m.noise_height
    outlier = rng.random(n) < m.outlier_rate
    spatter = m.outlier_amplitude * rng.uniform(0.5, 1.0, (n, 2)) * rng.choice([-1.0, 1.0], (n, 2))
    dropped = rng.random(n) < m.dropout_rate
    for a, b in m.dropout_intervals:
        dropped |= (s >= a) & (s <= b)
    quality = np.clip(m.quality_mean + m.quality_spread * rng.normal(0.0, 1.0, n), 0.0, 1.0)
    latency = m.latency + m.latency_jitter * np.abs(rng.normal(0.0, 1.0, n))

    lat = lat_true + noise_l + np.where(outlier, spatter[:, 0], 0.0)
    hei = h_true + noise_h + np.where(outlier, spatter[:, 1], 0.0)
    valid = ~dropped
    stamp = poses.stamp_ns
    log = np.maximum.accumulate(stamp + np.round(latency * 1e9).astype(np.int64))
    gap = d.gap if d.joint in (JointType.BUTT, JointType.V_GROOVE) else 0.0
    world = poses.position + quat_rotate(poses.orientation,
                                         np.column_stack([np.zeros(n), lat_true, h_true]))
    return {"stamp_ns": stamp, "log_ns": log, "seq": np.arange(n, dtype=np.uint32),
            "lateral": np.where(valid, lat, np.nan), "height": np.where(valid, hei, np.nan),
            "quality": np.where(valid, quality, 0.0).astype(np.float32), "valid": valid,
            "outlier": outlier & valid, "gap": np.where(valid, gap, 0.0).astype(np.float32),
            "lateral_true": lat_true, "height_true": h_true, "world_true": world}


def make_recording(out: "str | Path", description: SeamDescription, poses: SensorPath) -> Path:
    """Write the recording into the new folder ``out`` (a rosbag2 folder with one .mcap); return its path."""
    out = Path(out)
    f = simulate_frames(description, poses)
    store = typestore(2)
    Frame = store.types[SEAM_FRAME]
    sensor, world = description.sensor.frame_id, poses.frame_id
    joint = int(description.joint)
    rows = []      # (log_ns, order, topic, msg): written in log-time order
    for i in range(len(poses)):
        st = int(f["stamp_ns"][i])
        frame = Frame(header=header(st, sensor), seq=int(f["seq"][i]), lateral=float(f["lateral"][i]),
                      height=float(f["height"][i]), quality=float(f["quality"][i]), valid=bool(f["valid"][i]),
                      joint_type=joint, gap=float(f["gap"][i]))
        rows.append((int(f["log_ns"][i]), 3, FRAMES, frame))
        rows.append((st, 0, SENSOR_POSE, pose_stamped(st, world, poses.position[i], poses.orientation[i])))
        rows.append((st, 1, TRUTH, point_stamped(st, sensor, (0.0, f["lateral_true"][i], f["height_true"][i]))))
        rows.append((st, 2, TRUTH_WORLD, point_stamped(st, world, f["world_true"][i])))
    rows.sort(key=lambda r: (r[0], r[1]))
    with McapBagWriter(out) as bag:
        bag.set_custom_data("hil.description", description.to_yaml())
        bag.set_custom_data("hil.seed", str(description.seed))
        for topic, msgtype in ((FRAMES, SEAM_FRAME), (SENSOR_POSE, POSE_STAMPED), (TRUTH, POINT_STAMPED),
                               (TRUTH_WORLD, POINT_STAMPED)):
            bag.add(topic, msgtype)
        for log_ns, _, topic, msg in rows:
            bag.write(topic, log_ns, msg)
    return out
