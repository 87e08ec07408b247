"""A recording becomes a WorldSeam (drives.sensors): the seam points in the world that the simulated
sensor measures in closed loop.

Each frame's (0, lateral, height) is placed in the world from the sensor pose at its capture: the
recorded pose where the bag has one (SeamTrack.pose, from a pose topic or tf), else the nominal path's
measuring frame at the frame's time mapped onto the nominal timing (the first frame at ``start``,
default the first arc-on instant). The recording's noise, spatter and dropouts stay in the points.
"""
from __future__ import annotations

from collections import Counter

import numpy as np
import pinocchio as pin

from drives.sensors import WorldSeam

from .nominal import NominalPath


class WorldSeamSourceError(ValueError):
    """A recording that cannot be placed in the world; one line."""


def nominal_capture_poses(track, nominal: NominalPath, tcp_to_measuring, start: float | None = None) -> np.ndarray:
    """N×7 measuring-frame poses (x, y, z, qx, qy, qz, qw) for the frames of ``track`` on the nominal path:
    frame i at nominal time ``start + (t_i − t_0)``."""
    if start is None:
        arcs = nominal.arc_on()
        if not arcs:
            raise WorldSeamSourceError(f"{track.path}: the recording has no sensor poses and the program no "
                                       "arc-on stretch to put its frames on")
        start = arcs[0].t0
    t = start + (track.t - track.t[0])
    out = np.empty((len(t), 7))
    for k, tk in enumerate(t):
        frame = nominal.pose_at_time(float(tk)) * tcp_to_measuring
        out[k, :3] = frame.p
        out[k, 3:] = pin.Quaternion(np.array(frame.R)).coeffs()
    return out


def world_seam_from_track(track, nominal: NominalPath | None = None, tcp_to_measuring=None, *,
                          start: float | None = None) -> WorldSeam:
    """The WorldSeam of a SeamTrack; ``nominal`` and ``tcp_to_measuring`` are needed only when the track
    has no sensor poses."""
    poses = track.pose
    where = "recorded sensor poses"
    if poses is None or not np.isfinite(poses).all(axis=1).any():
        if nominal is None or tcp_to_measuring is None:
            raise WorldSeamSourceError(f"{track.path}: {track.topic}: the recording has no sensor poses; give the "
                                       "nominal path and the sensor mounting to place its frames")
        poses = nominal_capture_poses(track, nominal, tcp_to_measuring, start)
        where = "the nominal path"
    pts = track.world_points(poses)
    valid = np.asarray(track.valid, dtype=bool) & np.isfinite(pts).all(axis=1)
    joints = Counter(int(j) for j, v in zip(track.joint_type, valid) if v)
    joint = joints.most_common(1)[0][0] if joints else 0
    try:
        return WorldSeam(pts, valid, track.quality, joint_type=joint, gap=track.gap,
                         source=f"{track.path}: {track.topic} (placed by {where})")
    except ValueError as exc:
        raise WorldSeamSourceError(str(exc)) from None
