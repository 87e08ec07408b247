"""What the recorder is given: one CycleSample per control cycle, one SeamSample per seam frame.

Units are SI, link side: rad, rad/s, N·m, m, s. Times are on the run's clock (simulated seconds since
the start in lockstep), the same clock as the CAN frames' timestamps.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional, Sequence

import numpy as np

import robots


@dataclass(slots=True, eq=False)
class CycleSample:
    """One control cycle as the master saw it, filled by the rig.

    q_cmd: what the master sent (rad, link side); q_act/qd_act/tau_act: the drives' actual link angles,
    velocities and torques (the plant's truth when in-process, else from encoder and gear); statusword and
    mode: 0x6041 and 0x6061 per drive; following_error: q_cmd − q_act as the drive reports it (rad, link);
    tcp_cmd/tcp_act: FK of the above (world); correction: the seam correction in the command (m, world);
    move/kind/segment/path_distance/arc_on: the runner's CycleCommand fields (move is the
    program instruction index, None when idle); late_frames: frames of this cycle that
    came too late or not at all (TPDOs after the deadline, set-points that missed their SYNC on a wire model); compute_time: the controller's wall-clock time for the cycle (s); bus_bits: give it when a
    wire model knows the cycle's bits, else the recorder counts the frames it logged (nominal and worst case).
    qd_cmd/tau_cmd (feed-forward) and error_code (0x603F per drive) are optional, but a run gives them always
    or never.
    """
    t: float
    q_cmd: np.ndarray
    q_act: np.ndarray
    qd_act: np.ndarray
    tau_act: np.ndarray
    statusword: Sequence[int]
    mode: Sequence[int]
    following_error: np.ndarray
    tcp_cmd: robots.Pose
    tcp_act: robots.Pose
    correction: Optional[np.ndarray] = None
    move: Optional[int] = None
    kind: str = ""
    segment: str = ""
    path_distance: float = math.nan
    arc_on: bool = False
    late_frames: int = 0
    compute_time: float = math.nan
    qd_cmd: Optional[np.ndarray] = None
    tau_cmd: Optional[np.ndarray] = None
    error_code: Optional[Sequence[int]] = None
    bus_bits: Optional[int] = None


@dataclass(slots=True, frozen=True)
class SeamSample:
    """A decoded seam frame as the controller received it (hil_msgs/msg/SeamFrame fields, SI)."""
    t_capture: float              # s, run clock: when the profile was taken
    seq: int
    lateral: float                # m, NaN when not valid
    height: float                 # m
    quality: float                # 0..1
    valid: bool
    joint_type: int = 0
    gap: float = 0.0              # m
