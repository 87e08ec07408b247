"""The design study's MOVL, kept as an option: Ruckig on (x, y, z, roll, pitch, yaw) with Phase sync.

Ruckig Community falls back to time synchronisation without saying so whenever its collinearity test
fails (a tolerance of one machine epsilon on the scaled inputs, or a scaled profile that breaks another
DoF's limits: rotation limits out of proportion, lowered limits, a re-plan from a moving state). When it
does, each DoF follows its own profile shape and the TCP leaves the line. So every plan is checked: from
Ruckig's own result (phase-synchronised profiles share the limiting DoF's phase durations) and by
sampling the trajectory (largest distance from the straight line). The orientation follows the rpy
angles, not the SO(3) geodesic, as the study had it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import ruckig

from . import so3
from .limits import PathLimits
from .program import Limits


@dataclass(frozen=True)
class PhaseCheck:
    phase: bool              # Ruckig kept phase synchronisation (all moving DoFs share one timing)
    deviation: float         # m, largest distance of the sampled position from the line p0 → p1
    duration: float          # s

    def describe(self, what: str) -> str:
        if self.phase:
            return f"{what}: phase-synchronised, path deviates by {self.deviation * 1e6:.3g} µm"
        return (f"{what}: Ruckig fell back to time synchronisation, path deviates by "
                f"{_length(self.deviation)}")


def _length(x: float) -> str:
    return f"{x * 1e3:.3g} mm" if x >= 1e-4 else f"{x * 1e6:.3g} µm"


def rpy_rate_matrix(rpy) -> np.ndarray:
    """E with ω_world = E·(roll, pitch, yaw)˙ for R = Rz(yaw)·Ry(pitch)·Rx(roll)."""
    _, p, y = rpy
    cp, sp, cy, sy = math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return np.array([[cy * cp, -sy, 0.0], [sy * cp, cy, 0.0], [-sp, 0.0, 1.0]])


def _rpy_rate_matrix_dot(rpy, rpy_d) -> np.ndarray:
    _, p, y = rpy
    _, pd, yd = rpy_d
    cp, sp, cy, sy = math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return np.array([[-sy * yd * cp - cy * sp * pd, -cy * yd, 0.0],
                     [cy * yd * cp - sy * sp * pd, -sy * yd, 0.0],
                     [-cp * pd, 0.0, 0.0]])


def phase_limits(p0, p1, linear: PathLimits, angular: Limits, layout: str = "box"):
    """Per-DoF limits (v, a, j lists) for x, y, z, roll, pitch, yaw.

    "box" is the study's: each of x, y, z gets the linear limits (so a diagonal line runs up to √3 times
    the travel speed when phase-synchronised); "scaled" spreads them by the direction cosines, so a
    phase-synchronised line runs at the travel speed. Each rpy angle gets the angular limits."""
    if layout == "box":
        u = np.ones(3)
    else:
        d = np.asarray(p1, float) - np.asarray(p0, float)
        L = float(np.linalg.norm(d))
        u = np.abs(d / L) if L > 0 else np.ones(3)
        u = np.where(u > 1e-9, u, 1.0)   # a DoF that does not move still needs positive limits
    v = list(linear.velocity * u) + [angular.velocity] * 3
    a = list(linear.acceleration * u) + [angular.acceleration] * 3
    j = list(linear.jerk * u) + [angular.jerk] * 3
    return v, a, j


class PhaseMotion:
    """6-DoF Ruckig execution of one MOVL; `checks` holds one PhaseCheck per plan (first: the plan)."""

    def __init__(self, p0, R0, p1, R1, v, a, j, t0: float, override: float = 1.0):
        self.p0, self.p1 = np.asarray(p0, float), np.asarray(p1, float)
        self.x0 = np.concatenate([self.p0, so3.matrix_to_rpy(R0)])
        rpy1 = so3.unwrap_near(so3.matrix_to_rpy(R1), self.x0[3:])
        self.x1 = np.concatenate([self.p1, rpy1])
        self.v, self.a, self.j = np.array(v, float), np.array(a, float), np.array(j, float)
        self.override = override
        self.stopping = False
        self._otg = ruckig.Ruckig(6)
        self._pieces = []
        self.checks = []
        self._plan(t0, self.x0, np.zeros(6), np.zeros(6), brake=False)

    def _plan(self, t0, x, xd, xdd, brake: bool):
        inp = ruckig.InputParameter(6)
        inp.current_position = list(x)
        inp.current_velocity = list(xd)
        inp.current_acceleration = list(xdd)
        inp.max_velocity = list(self.v * self.override)
        inp.max_acceleration = list(self.a)
        inp.max_jerk = list(self.j)
        inp.synchronization = ruckig.Synchronization.Phase
        inp.target_velocity = [0.0] * 6
        inp.target_acceleration = [0.0] * 6
        if brake:
            inp.control_interface = ruckig.ControlInterface.Velocity
        else:
            inp.target_position = list(self.x1)
        traj = ruckig.Trajectory(6)
        result = self._otg.calculate(inp, traj)
        if result not in (ruckig.Result.Working, ruckig.Result.Finished):
            raise RuntimeError(f"Ruckig failed on the phase-synchronised move ({result})")
        self._pieces = [(t, tr) for t, tr in self._pieces if t <= t0]
        self._pieces.append((t0, traj))
        moving = [i for i in range(6) if abs((self.x1[i] - x[i]) if not brake else xd[i]) > 1e-12]
        self.checks.append(PhaseCheck(phase=_shares_timing(traj, moving),
                                      deviation=self._deviation(traj), duration=traj.duration))

    def _deviation(self, traj, n: int = 400) -> float:
        d = self.p1 - self.p0
        L2 = float(d @ d)
        worst = 0.0
        for tau in np.linspace(0.0, traj.duration, n):
            x = np.array(traj.at_time(float(tau))[0][:3])
            r = x - self.p0
            along = (r @ d) / L2 if L2 > 0 else 0.0
            worst = max(worst, float(np.linalg.norm(r - along * d)))
        return worst

    @property
    def end_time(self) -> float:
        t0, traj = self._pieces[-1]
        return t0 + traj.duration

    def finished(self, t: float) -> bool:
        return t >= self.end_time

    def sample_state(self, t: float):
        for t0, traj in reversed(self._pieces):
            if t0 <= t:
                break
        tau = min(max(t - t0, 0.0), traj.duration)
        x, xd, xdd = traj.at_time(tau)
        return np.array(x), np.array(xd), np.array(xdd)

    def sample(self, t: float):
        """Cartesian sample (p, R, v, ω, a, α) at time t."""
        x, xd, xdd = self.sample_state(t)
        rpy, rd, rdd = x[3:], xd[3:], xdd[3:]
        E = rpy_rate_matrix(rpy)
        w = E @ rd
        alpha = E @ rdd + _rpy_rate_matrix_dot(rpy, rd) @ rd
        return x[:3], so3.rpy_to_matrix(rpy), xd[:3], w, xdd[:3], alpha

    def set_override(self, k: float, t: float) -> PhaseCheck:
        self.override = k
        x, xd, xdd = self.sample_state(t)
        self._plan(t, x, xd, xdd, brake=False)
        return self.checks[-1]

    def stop(self, t: float) -> bool:
        if not self.stopping:
            x, xd, xdd = self.sample_state(t)
            self._plan(t, x, xd, xdd, brake=True)
            self.stopping = True
        return True


def _shares_timing(traj, moving) -> bool:
    """Ruckig's own record: phase sync copies the limiting DoF's phase durations to every DoF."""
    if len(moving) < 2:
        return True
    profiles = traj.profiles[0]
    t_ref = np.array(profiles[moving[0]].t)
    scale = max(float(np.max(t_ref)), 1e-12)
    return all(np.max(np.abs(np.array(profiles[i].t) - t_ref)) <= 1e-12 * scale + 1e-15 for i in moving[1:])
