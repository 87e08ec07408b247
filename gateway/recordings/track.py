"""SeamTrack: the seam frames of a recording as numpy arrays, with sensor poses and ground truth."""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np


@dataclass(frozen=True)
class SanityLimits:
    """What a seam sensor can report at all. Beyond these a value is wrong (often mm written as m)."""
    max_lateral: float = 0.1      # m
    max_height: float = 0.1       # m
    max_gap: float = 0.05         # m


@dataclass(frozen=True)
class SeamTruth:
    """Ground truth of a made recording, per frame: the true deviation, and the true seam point in the world."""
    stamp_ns: np.ndarray          # capture stamps (ns)
    lateral: np.ndarray           # m, measuring frame
    height: np.ndarray            # m
    world: np.ndarray | None      # N×3, m, world frame (None if the recording lacks it)

    @property
    def t(self) -> np.ndarray:
        return self.stamp_ns * 1e-9


@dataclass(frozen=True)
class SeamTrack:
    """Seam frames, one row per sensor frame, in capture order.

    ``t``/``stamp_ns``: capture time (header stamp; s / ns); ``log_ns``: when the recorder logged the
    frame (capture + the sensor's latency); ``lateral``/``height`` (m, NaN where invalid), ``quality``
    (0..1), ``valid``, ``joint_type`` (JointType values), ``gap`` (m) as in SeamFrame.msg.
    ``pose``: N×7 world poses ``(x, y, z, qx, qy, qz, qw)`` of the measuring frame at each capture, or None
    if the recording has no sensor pose (the caller then assumes the nominal path); rows are NaN where the
    poses do not cover a capture. ``truth``: ground truth where the recording has it (made recordings).
    ``notes``: what the reader assumed or left out (one line each).
    """
    path: Path
    topic: str
    source_type: str
    extractor: str | None
    frame_id: str
    stamp_ns: np.ndarray
    log_ns: np.ndarray
    seq: np.ndarray
    lateral: np.ndarray
    height: np.ndarray
    quality: np.ndarray
    valid: np.ndarray
    joint_type: np.ndarray
    gap: np.ndarray
    pose: np.ndarray | None = None
    pose_frame: str | None = None
    pose_source: str | None = None
    truth: SeamTruth | None = None
    notes: tuple[str, ...] = ()
    invalid_reasons: dict = field(default_factory=dict)    # reason -> count, for extracted frames

    def __len__(self) -> int:
        return len(self.stamp_ns)

    @property
    def t(self) -> np.ndarray:
        """Capture times, s (float64: about 0.2 us resolution at epoch times; use stamp_ns to be exact)."""
        return self.stamp_ns * 1e-9

    @property
    def latency(self) -> np.ndarray:
        """log time - capture stamp, s."""
        return (self.log_ns - self.stamp_ns) * 1e-9

    @property
    def valid_fraction(self) -> float:
        return float(np.mean(self.valid)) if len(self) else 0.0

    def world_points(self, poses: np.ndarray | None = None) -> np.ndarray:
        """Measured seam points in the world (N×3, m): each capture pose applied to (0, lateral, height).

        ``poses``: N×7 capture poses to use instead of the recorded ones (e.g. the nominal path at the
        capture stamps when the recording has none). Rows are NaN for invalid frames and missing poses.
        """
        from .poses import quat_rotate

        poses = self.pose if poses is None else np.asarray(poses, dtype=float)
        if poses is None:
            raise ValueError(f"{self.path}: {self.topic}: the recording has no sensor poses; pass the nominal ones")
        if poses.shape != (len(self), 7):
            raise ValueError(f"poses have shape {poses.shape}, expected ({len(self)}, 7)")
        local = np.column_stack([np.zeros(len(self)), self.lateral, self.height])
        return poses[:, :3] + quat_rotate(poses[:, 3:], local)
