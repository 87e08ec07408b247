"""The message types of a run record and the typestore that knows them (ROS 2, CDR).

Standard types come from rosbags' Humble store; the seam frame (``hil_msgs/msg/SeamFrame``, owned by
``gateway.recordings``) and the run's own types (``msg/*.msg`` beside this module: DriveStatus, CycleInfo,
MoveInfo) are registered at run time, so no ROS installation is needed. The schemas written into the MCAP
are generated from this store, so rosbags, Foxglove and PlotJuggler decode every topic from the file alone.
"""
from __future__ import annotations

from functools import lru_cache
from pathlib import Path

from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from gateway.recordings.msgtypes import POSE_STAMPED, SEAM_FRAME, seam_types

MSG_DIR = Path(__file__).with_name("msg")

JOINT_STATE = "sensor_msgs/msg/JointState"
VECTOR3_STAMPED = "geometry_msgs/msg/Vector3Stamped"
DIAGNOSTIC_ARRAY = "diagnostic_msgs/msg/DiagnosticArray"
DRIVE_STATUS = "hil_msgs/msg/DriveStatus"
CYCLE_INFO = "hil_msgs/msg/CycleInfo"
MOVE_INFO = "hil_msgs/msg/MoveInfo"
PATH = "nav_msgs/msg/Path"

# topic → type; the per-cycle ones first, in the order they sit in a cycle's block
TOPICS = {
    "/joint_states": JOINT_STATE,
    "/joint_command": JOINT_STATE,
    "/tcp/actual": POSE_STAMPED,
    "/tcp/command": POSE_STAMPED,
    "/seam/correction": VECTOR3_STAMPED,
    "/drives/status": DRIVE_STATUS,
    "/run/cycle": CYCLE_INFO,
    "/seam/frames": SEAM_FRAME,
    "/diagnostics": DIAGNOSTIC_ARRAY,
    "/run/moves": MOVE_INFO,
    "/seam/truth": PATH,
    "/seam/truth_frames": SEAM_FRAME,
}
CYCLE_TOPICS = ("/joint_states", "/joint_command", "/tcp/actual", "/tcp/command", "/seam/correction",
                "/drives/status", "/run/cycle")

KINDS = {"": 0, "MOVJ": 1, "MOVL": 2, "MOVC": 3, "DWELL": 4}
SEGMENTS = {"": 0, "line": 1, "arc": 2, "blend": 3, "joint": 4, "planning": 5}
OTHER = 255

# CiA-402 states as DriveStatus.STATE_* (DESIGN.md §7: statusword mask/value)
STATES = (
    ("not ready to switch on", 0x4F, 0x00), ("switch on disabled", 0x4F, 0x40),
    ("ready to switch on", 0x6F, 0x21), ("switched on", 0x6F, 0x23), ("operation enabled", 0x6F, 0x27),
    ("quick stop active", 0x6F, 0x07), ("fault reaction active", 0x4F, 0x0F), ("fault", 0x4F, 0x08),
)
STATE_NAMES = tuple(name for name, _, _ in STATES)
STATE_FAULT = 7
STATE_FAULT_REACTION = 6
STATE_UNKNOWN = 255


def own_definition(name: str) -> str:
    """The text of msg/<name>.msg."""
    return (MSG_DIR / f"{name}.msg").read_text()


@lru_cache(maxsize=1)
def typestore():
    """ROS 2 Humble types plus SeamFrame and the run's types. Built once and shared: treat as read-only."""
    store = get_typestore(Stores.ROS2_HUMBLE)
    types = dict(seam_types())
    for full in (DRIVE_STATUS, CYCLE_INFO, MOVE_INFO):
        types.update(get_types_from_msg(own_definition(full.rsplit("/", 1)[1]), full))
    store.register(types)
    return store


def schema_text(msgtype: str) -> str:
    """The ros2msg schema (the type with its dependencies) as rosbag2 writes it into MCAP."""
    return typestore().generate_msgdef(msgtype, ros_version=2)[0]


def type_hash(msgtype: str) -> str:
    """RIHS01 type hash, as metadata.yaml's type_description_hash."""
    return typestore().hash_rihs01(msgtype)
