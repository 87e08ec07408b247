"""The seam message type (``hil_msgs/msg/SeamFrame``) and typestores that know it, for ROS 1 and ROS 2.

The definition lives in ``msg/SeamFrame.msg`` beside this module and is registered with rosbags at run
time (``get_types_from_msg``), so no ROS installation is needed to read or write seam recordings.
"""
from __future__ import annotations

import enum
from functools import lru_cache
from pathlib import Path

from rosbags.typesys import Stores, get_types_from_msg, get_typestore

SEAM_FRAME = "hil_msgs/msg/SeamFrame"
MSG_DIR = Path(__file__).with_name("msg")

# Profile and pose types the readers understand, by rosbags' (ROS 2 style) names.
LASER_SCAN = "sensor_msgs/msg/LaserScan"
POINT_CLOUD2 = "sensor_msgs/msg/PointCloud2"
POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
POINT_STAMPED = "geometry_msgs/msg/PointStamped"
TF_MESSAGE = "tf2_msgs/msg/TFMessage"


class JointType(enum.IntEnum):
    """The ``JOINT_*`` constants of SeamFrame."""
    UNKNOWN = 0
    FILLET = 1
    BUTT = 2
    V_GROOVE = 3
    LAP = 4

    @classmethod
    def parse(cls, name: "str | int | JointType") -> "JointType":
        if isinstance(name, (int, JointType)):
            return cls(int(name))
        key = str(name).strip().upper().replace("-", "_")
        if key == "V" or key == "VGROOVE":
            key = "V_GROOVE"
        return cls[key]


def seam_frame_definition() -> str:
    """The text of SeamFrame.msg."""
    return (MSG_DIR / "SeamFrame.msg").read_text()


def seam_types() -> dict:
    """The rosbags types dict for SeamFrame, ready for ``Typestore.register``."""
    return get_types_from_msg(seam_frame_definition(), SEAM_FRAME)


@lru_cache(maxsize=None)
def _store(ros_version: int):
    store = get_typestore(Stores.ROS1_NOETIC if ros_version == 1 else Stores.ROS2_HUMBLE)
    store.register(seam_types())
    return store


def typestore(ros_version: int = 2):
    """A typestore (ROS 1 Noetic or ROS 2 Humble standard types) with SeamFrame registered.

    Built once per version and shared: treat it as read-only.
    """
    if ros_version not in (1, 2):
        raise ValueError(f"ros_version must be 1 or 2, not {ros_version!r}")
    return _store(ros_version)
