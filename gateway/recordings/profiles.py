"""Laser profiles from ROS messages (``sensor_msgs/LaserScan``, ``sensor_msgs/PointCloud2``), as 2-D points
(lateral y, height z) in the seam sensor's measuring frame (see ``msg/SeamFrame.msg``).

PointCloud2: the profile's points are taken as already in the measuring frame; two of the cloud's fields
are the lateral and height axes (``y``, ``z`` by default) and the third must stay in the laser plane.
LaserScan: the scanner looks along its +x at the workpiece and its +y is the sensor's lateral axis, so a
return at angle a and range r lies at lateral ``r sin a`` and height ``standoff - r cos a``; the standoff
(scanner to nominal seam point) is a parameter, or taken once from the first profile (median range).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import SeamRecordingError

# sensor_msgs/PointField datatypes
_POINT_FIELD_TYPES = {1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4", 8: "f8"}


@dataclass(frozen=True)
class ProfileGeometry:
    """How profile messages map onto the measuring frame, and what a seam sensor's profile may look like."""
    cloud_axes: tuple[str, str] = ("y", "z")   # PointCloud2 fields holding lateral and height (m)
    plane_axis: str | None = "x"               # the third field: must stay within plane_tolerance of 0
    plane_tolerance: float = 2e-3              # m
    scan_standoff: float | None = None         # m, LaserScan only; None: median range of the first profile
    max_span: float = 0.5                      # m: a seam sensor's profile spans less than this


@dataclass(frozen=True)
class Profile:
    """One laser profile: points in scan order, NaN where there was no return."""
    y: np.ndarray
    z: np.ndarray
    stamp_ns: int
    frame_id: str

    @property
    def count(self) -> int:
        return int(np.sum(np.isfinite(self.y) & np.isfinite(self.z)))


def stamp_ns(header) -> int:
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


class ProfileDecoder:
    """Turns LaserScan/PointCloud2 messages of one topic into Profiles, checking they are plausible."""

    def __init__(self, topic: str, msgtype: str, geometry: ProfileGeometry | None = None, label: str = ""):
        self.topic, self.msgtype = topic, msgtype
        self.geometry = geometry or ProfileGeometry()
        self.label = label or topic
        self._standoff = self.geometry.scan_standoff

    def __call__(self, msg) -> Profile:
        if self.msgtype.endswith("LaserScan"):
            y, z = self._scan(msg)
        else:
            y, z = self._cloud(msg)
        self._check(y, z)
        return Profile(y, z, stamp_ns(msg.header), msg.header.frame_id)

    def _scan(self, msg):
        r = np.asarray(msg.ranges, dtype=float)
        a = msg.angle_min + msg.angle_increment * np.arange(len(r))
        bad = ~np.isfinite(r) | (r < msg.range_min) | (r > msg.range_max)
        r = np.where(bad, np.nan, r)
        if self._standoff is None:
            if np.all(bad):
                return np.full(len(r), np.nan), np.full(len(r), np.nan)
            self._standoff = float(np.nanmedian(r * np.cos(a)))
        return r * np.sin(a), self._standoff - r * np.cos(a)

    def _cloud(self, msg):
        geo = self.geometry
        fields = {f.name: f for f in msg.fields}
        wanted = list(geo.cloud_axes) + ([geo.plane_axis] if geo.plane_axis else [])
        if missing := [a for a in wanted if a not in fields]:
            raise SeamRecordingError(f"{self.label}: PointCloud2 has no field {missing[0]!r} "
                                     f"(fields: {', '.join(fields) or 'none'})")
        dtype = {}
        for name in wanted:
            f = fields[name]
            if f.datatype not in _POINT_FIELD_TYPES:
                raise SeamRecordingError(f"{self.label}: PointCloud2 field {name!r} has unknown datatype {f.datatype}")
            dtype[name] = ((">" if msg.is_bigendian else "<") + _POINT_FIELD_TYPES[f.datatype], f.offset)
        rec = np.dtype({"names": list(dtype), "formats": [d for d, _ in dtype.values()],
                        "offsets": [o for _, o in dtype.values()], "itemsize": msg.point_step})
        data = np.asarray(msg.data, dtype=np.uint8)
        need = msg.height * msg.row_step
        if len(data) < need or msg.row_step < msg.width * msg.point_step:
            raise SeamRecordingError(f"{self.label}: PointCloud2 holds {len(data)} bytes, fewer than its "
                                     f"{msg.height} rows x {msg.row_step} bytes")
        rows = data[:need].reshape(msg.height, msg.row_step)[:, :msg.width * msg.point_step]
        pts = np.ascontiguousarray(rows).view(rec).reshape(-1)
        y = pts[geo.cloud_axes[0]].astype(float)
        z = pts[geo.cloud_axes[1]].astype(float)
        if geo.plane_axis:
            off = np.abs(pts[geo.plane_axis].astype(float))
            finite = np.isfinite(off) & np.isfinite(y) & np.isfinite(z)
            if finite.any() and np.max(off[finite]) > geo.plane_tolerance:
                raise SeamRecordingError(
                    f"{self.label}: not a laser profile: its points leave the laser plane ({geo.plane_axis} "
                    f"up to {np.max(off[finite]):.3g} m, more than {geo.plane_tolerance:g} m); a 3-D cloud?")
        return y, z

    def _check(self, y, z):
        ok = np.isfinite(y) & np.isfinite(z)
        if not ok.any():
            return
        span_y = float(np.ptp(y[ok]))
        span_z = float(np.ptp(z[ok]))
        if max(span_y, span_z) > self.geometry.max_span:
            axis, span = ("laterally", span_y) if span_y >= span_z else ("in height", span_z)
            raise SeamRecordingError(
                f"{self.label}: {self.msgtype.rsplit('/', 1)[-1]} profiles span {span:.3g} m {axis}, more "
                f"than a seam sensor sees ({self.geometry.max_span:g} m): not a seam-sensor profile, "
                "or not in metres")
