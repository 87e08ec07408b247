"""What a step test records: one sample per SYNC from the node's TPDOs, and the set-point sent with it.

The master keeps TPDO1 (statusword, position actual, torque actual). The session maps TPDO2 to velocity
actual 0x606C, torque actual 0x6077 and the statusword, synchronous, every SYNC. The drive sends TPDO1 then
TPDO2 on each SYNC and the bus keeps their order, so when a TPDO2 arrives the master's copy of TPDO1 is the
one of the same SYNC: ``TpdoRecorder`` pairs them into one sample. Every SYNC after the node was started
gives one sample, so the n-th sample is the state at the n-th SYNC of the session, however late it arrives.
"""
from __future__ import annotations

import csv
import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gateway.commission.identify import Scaling

TPDO2_ENTRIES = ((0x606C, 0, 32), (0x6077, 0, 16), (0x6041, 0, 16))
_TPDO2 = struct.Struct("<ihH")


class TpdoRecorder:
    """Listener for TPDO2 of one node on a master; ``samples[k]`` is the state at SYNC k + 1."""

    def __init__(self, master, node: int):
        self.axis = master.axes[node]
        self.samples: list[tuple[int, int, int, int, int]] = []   # position, sw1, velocity, torque ‰, sw2
        self.bad = 0

    def __call__(self, msg) -> None:
        try:
            velocity, torque, sw = _TPDO2.unpack(bytes(msg.data))
        except struct.error:
            self.bad += 1
            return
        a = self.axis
        self.samples.append((a.position, a.statusword, velocity, torque, sw))


@dataclass(frozen=True)
class Trace:
    """A test's record, motor side, SI: sample k is the state at the SYNC that carried command k."""

    cycle: float             # s
    command: np.ndarray      # what was commanded (rad/s or rad, motor; positions as offsets from the start)
    position: np.ndarray     # rad, motor (position actual / increments per motor rad)
    velocity: np.ndarray     # rad/s, motor (velocity actual)
    torque: np.ndarray       # N·m, motor (torque actual)
    statusword: np.ndarray   # int

    @classmethod
    def from_samples(cls, samples, command, scaling: Scaling, cycle: float) -> "Trace":
        s = np.array(samples, dtype=np.int64).reshape(-1, 5)
        k = scaling.increments_per_motor_rad
        return cls(cycle=cycle, command=np.asarray(command, float), position=s[:, 0] / k, velocity=s[:, 2] / k,
                   torque=np.array([scaling.torque(x) for x in s[:, 3]]), statusword=s[:, 4].astype(int))

    @property
    def time(self) -> np.ndarray:
        return np.arange(len(self.command)) * self.cycle

    def write_csv(self, path: Path, command_name: str) -> None:
        with open(path, "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["t_s", command_name, "position_rad", "velocity_rad_s", "torque_Nm", "statusword"])
            for row in zip(self.time, self.command, self.position, self.velocity, self.torque, self.statusword):
                w.writerow([f"{row[0]:.6f}", f"{row[1]:.9g}", f"{row[2]:.9g}", f"{row[3]:.9g}", f"{row[4]:.6g}",
                            f"0x{int(row[5]):04X}"])
