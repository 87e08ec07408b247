"""MOVJ: a time-synchronised jerk-limited move in joint space (Ruckig, n DoF).

JointMotion is the execution of one move from rest to rest; like PathMotion it keeps its plan as
pieces in time and re-plans from the state at a time already commanded (override, stop).
"""
from __future__ import annotations

import numpy as np
import ruckig


class JointMotion:
    def __init__(self, q0, q1, v_max, a_max, j_max, t0: float, override: float = 1.0,
                 q_min=None, q_max=None):
        self.q1 = np.asarray(q1, dtype=float)
        self.n = len(self.q1)
        self.v_max = np.asarray(v_max, dtype=float)
        self.a_max = np.asarray(a_max, dtype=float)
        self.j_max = np.asarray(j_max, dtype=float)
        self.q_min, self.q_max = q_min, q_max
        self.override = override
        self.stopping = False
        self._otg = ruckig.Ruckig(self.n)
        self._pieces = []      # (t0, trajectory)
        self._plan(t0, np.asarray(q0, dtype=float), np.zeros(self.n), np.zeros(self.n))

    def _calculate(self, q, qd, qdd, brake: bool):
        inp = ruckig.InputParameter(self.n)
        inp.current_position = list(q)
        inp.current_velocity = list(qd)
        inp.current_acceleration = list(qdd)
        inp.max_velocity = list(self.v_max * self.override)
        inp.max_acceleration = list(self.a_max)
        inp.max_jerk = list(self.j_max)
        if brake:
            inp.control_interface = ruckig.ControlInterface.Velocity
            inp.synchronization = ruckig.Synchronization.Time   # all joints come to rest together
            inp.target_velocity = [0.0] * self.n
            inp.target_acceleration = [0.0] * self.n
        else:
            inp.synchronization = ruckig.Synchronization.Time
            inp.target_position = list(self.q1)
            inp.target_velocity = [0.0] * self.n
            inp.target_acceleration = [0.0] * self.n
        traj = ruckig.Trajectory(self.n)
        result = self._otg.calculate(inp, traj)
        if result not in (ruckig.Result.Working, ruckig.Result.Finished):
            raise RuntimeError(f"Ruckig failed on the joint move ({result})")
        return traj

    def _within_limits(self, traj) -> bool:
        if self.q_min is None:
            return True
        ext = traj.position_extrema
        return all(ext[i].min >= self.q_min[i] - 1e-9 and ext[i].max <= self.q_max[i] + 1e-9 for i in range(self.n))

    def _plan(self, t0, q, qd, qdd):
        self._pieces.append((t0, self._calculate(q, qd, qdd, brake=False)))

    @property
    def duration(self) -> float:
        t0, traj = self._pieces[-1]
        return t0 + traj.duration - self._pieces[0][0]

    @property
    def end_time(self) -> float:
        t0, traj = self._pieces[-1]
        return t0 + traj.duration

    def sample(self, t: float):
        for t0, traj in reversed(self._pieces):
            if t0 <= t:
                break
        tau = min(max(t - t0, 0.0), traj.duration)
        q, qd, qdd = traj.at_time(tau)
        return np.array(q), np.array(qd), np.array(qdd)

    def finished(self, t: float) -> bool:
        return t >= self.end_time

    def _cut(self, t):
        state = self.sample(t)
        self._pieces = [(t0, tr) for t0, tr in self._pieces if t0 <= t]
        return state

    def set_override(self, k: float, t: float) -> bool:
        """New velocity override from the state at t; False (plan kept) if the re-plan would leave the
        joint limits, which a re-plan from a moving state can do where the original could not."""
        if not 0.0 < k <= 1.0:
            raise ValueError(f"override {k} outside (0, 1]")
        if self.stopping or self.finished(t):
            self.override = k
            return True
        old = self.override
        self.override = k
        q, qd, qdd = self.sample(t)
        traj = self._calculate(q, qd, qdd, brake=False)
        if not self._within_limits(traj):
            self.override = old
            return False
        self._cut(t)
        self._pieces.append((t, traj))
        return True

    def stop(self, t: float) -> bool:
        if self.stopping:
            return True
        q, qd, qdd = self._cut(t)
        self._pieces.append((t, self._calculate(q, qd, qdd, brake=True)))
        self.stopping = True
        return True


def brake_joints(q, qd, qdd, a_max, j_max, t0: float) -> JointMotion:
    """A joint-space controlled stop from a moving state (used when the Cartesian path cannot be held)."""
    m = JointMotion.__new__(JointMotion)
    m.q1 = np.asarray(q, dtype=float)
    m.n = len(m.q1)
    m.v_max = np.full(m.n, 1e9)         # velocity limits do not apply to a brake in Ruckig's velocity interface
    m.a_max = np.asarray(a_max, dtype=float)
    m.j_max = np.asarray(j_max, dtype=float)
    m.q_min = m.q_max = None
    m.override = 1.0
    m.stopping = True
    m._otg = ruckig.Ruckig(m.n)
    m._pieces = [(t0, m._calculate(np.asarray(q, float), np.asarray(qd, float), np.asarray(qdd, float),
                                   brake=True))]
    return m
