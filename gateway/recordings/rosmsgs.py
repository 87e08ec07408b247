"""Building ROS 2 messages with rosbags' generated classes and writing them to an MCAP bag.

Small helpers shared by ``make_recording`` and the Ranger converter; everything is ROS 2 (CDR) and goes
through ``msgtypes.typestore(2)``, which also knows SeamFrame.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
from rosbags.rosbag2 import StoragePlugin, Writer, WriterError

from .errors import RecordingError
from .msgtypes import typestore

BAG_VERSION = 8          # rosbag2 metadata version (Iron and newer read it; the .mcap opens anywhere)


def _t(name: str):
    return typestore(2).types[name]


def time_msg(ns: int):
    return _t("builtin_interfaces/msg/Time")(sec=int(ns // 1_000_000_000), nanosec=int(ns % 1_000_000_000))


def header(ns: int, frame_id: str):
    return _t("std_msgs/msg/Header")(stamp=time_msg(ns), frame_id=frame_id)


def pose_stamped(ns: int, frame_id: str, position, quaternion_xyzw):
    g = "geometry_msgs/msg/"
    x, y, z = (float(v) for v in position)
    qx, qy, qz, qw = (float(v) for v in quaternion_xyzw)
    pose = _t(g + "Pose")(position=_t(g + "Point")(x=x, y=y, z=z),
                          orientation=_t(g + "Quaternion")(x=qx, y=qy, z=qz, w=qw))
    return _t(g + "PoseStamped")(header=header(ns, frame_id), pose=pose)


def point_stamped(ns: int, frame_id: str, point):
    g = "geometry_msgs/msg/"
    x, y, z = (float(v) for v in point)
    return _t(g + "PointStamped")(header=header(ns, frame_id), point=_t(g + "Point")(x=x, y=y, z=z))


def point_cloud(ns: int, frame_id: str, columns: dict[str, np.ndarray]):
    """An organized (height 1) PointCloud2 of float32 fields, NaN where there is no point."""
    names = list(columns)
    width = len(next(iter(columns.values())))
    data = np.empty((width, len(names)), dtype="<f4")
    for k, name in enumerate(names):
        data[:, k] = columns[name]
    field = _t("sensor_msgs/msg/PointField")
    fields = [field(name=n, offset=4 * k, datatype=field.FLOAT32, count=1) for k, n in enumerate(names)]
    finite = bool(np.isfinite(data).all())
    return _t("sensor_msgs/msg/PointCloud2")(
        header=header(ns, frame_id), height=1, width=width, fields=fields, is_bigendian=False,
        point_step=4 * len(names), row_step=4 * len(names) * width,
        data=data.reshape(-1).view(np.uint8).copy(), is_dense=finite)


class McapBagWriter:
    """A ROS 2 MCAP bag being written: ``add(topic, type)``, then ``write(topic, log_ns, msg)``."""

    def __init__(self, out: Path):
        out = Path(out)
        if out.exists():
            raise RecordingError(f"{out}: exists already; a recording is written to a new folder")
        if not out.parent.exists():
            raise RecordingError(f"{out.parent}: no such folder to write the recording into")
        self.path = out
        self._writer = Writer(out, version=BAG_VERSION, storage_plugin=StoragePlugin.MCAP)
        self._conns: dict[str, tuple] = {}
        self._store = typestore(2)

    def __enter__(self) -> "McapBagWriter":
        try:
            self._writer.open()
        except (WriterError, OSError) as err:
            raise RecordingError(f"{self.path}: cannot create the recording: {err}") from None
        return self

    def __exit__(self, *exc) -> None:
        self._writer.close()

    def set_custom_data(self, key: str, value: str) -> None:
        self._writer.set_custom_data(key, value)

    def add(self, topic: str, msgtype: str) -> None:
        self._conns[topic] = (self._writer.add_connection(topic, msgtype, typestore=self._store), msgtype)

    def write(self, topic: str, log_ns: int, msg) -> None:
        conn, msgtype = self._conns[topic]
        self._writer.write(conn, int(log_ns), self._store.serialize_cdr(msg, msgtype))
