"""Model-based feed-forward the controller adds to its CSP set-points: joint torques and gear deflection.

Torque: what the commanded motion needs, in link N·m, sent as torque offset (0x60B2): the rigid-body torque
τ = M(q)q̈ + C(q,q̇)q̇ + g(q), the motor's own inertia J_m·N²·q̈ and the reducer friction N·F(N·q̇) (Stribeck
curve, its sign smoothed through zero speed). Without the friction term a main axis trails its demand by
~0.4 mrad while accelerating: the velocity loop's integral has to find the friction torque first.

Deflection: a motor encoder does not see the reducer wind up under load, so a robot held at a commanded motor
position sags by τ/k at the link (about 0.2 mrad on weld6's J2 at home: 0.3 mm at the torch). The motor target
is advanced by the rigid-body torque over the gear stiffness (friction and rotor inertia act before the gear).

Industrial controllers do both from their dynamic model; so does this one, with the robot description's data —
the same data the plant is built from, so the compensation here is as good as the model.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


FRICTION_SMOOTHING = 0.01      # rad/s at the motor: the friction's sign goes through zero as tanh(ω / this)


@dataclass(frozen=True)
class FeedForwardModel:
    """What the compensation uses, per joint (link side unless said). Constant."""
    stiffness: np.ndarray         # N·m/rad
    gear: np.ndarray              # motor turns per link turn
    rotor_inertia: np.ndarray     # kg·m², motor side
    coulomb: np.ndarray           # N·m, motor side
    static: np.ndarray
    stribeck: np.ndarray          # rad/s, motor side
    viscous: np.ndarray           # N·m·s/rad, motor side

    @classmethod
    def of(cls, robot) -> "FeedForwardModel":
        ds = robot.drives
        a = lambda f: np.array([f(d) for d in ds], dtype=float)
        return cls(a(lambda d: d.gear_stiffness), a(lambda d: d.gear_ratio), a(lambda d: d.motor.rotor_inertia),
                   a(lambda d: d.friction.coulomb), a(lambda d: d.friction.static),
                   a(lambda d: d.friction.stribeck_velocity), a(lambda d: d.friction.viscous))

    def motor_side(self, qd, qdd) -> list[float]:
        """Link N·m the motor spends on its own inertia and the reducer friction (scalar math: 6 joints, and
        numpy's per-call cost would be most of the time)."""
        out = []
        for n, jm, fc, fs, vs, b, v, a in zip(self._gear, self._jm, self._fc, self._fs, self._vs, self._b,
                                              qd, qdd):
            w = n * v
            x = w / vs
            friction = math.tanh(w / FRICTION_SMOOTHING) * (fc + (fs - fc) * math.exp(-x * x)) + b * w
            out.append(n * (jm * n * a + friction))
        return out

    def __post_init__(self):
        for name, array in (("_gear", self.gear), ("_jm", self.rotor_inertia), ("_fc", self.coulomb),
                            ("_fs", self.static), ("_vs", self.stribeck), ("_b", self.viscous)):
            object.__setattr__(self, name, array.tolist())


class FeedForward:
    """Workspace: the robot's dynamics and the last result."""

    def __init__(self, robot, *, torque: bool = True, deflection: bool = True):
        self.model = FeedForwardModel.of(robot)
        self.dyn = robot.dynamics()
        self.torque_on = torque
        self.deflection_on = deflection
        self.tau = np.zeros(robot.n)

    def compute(self, q, qd, qdd) -> tuple[np.ndarray, np.ndarray]:
        """(motor-side target in link rad, torque feed-forward N·m link side) for a commanded joint state."""
        tau = self.dyn.rnea(q, qd, qdd)
        self.tau = tau
        target = q + tau / self.model.stiffness if self.deflection_on else np.asarray(q, dtype=float)
        if not self.torque_on:
            return target, np.zeros_like(tau)
        qd = qd.tolist() if hasattr(qd, "tolist") else list(qd)
        qdd = qdd.tolist() if hasattr(qdd, "tolist") else list(qdd)
        return target, tau + np.array(self.model.motor_side(qd, qdd))

    def link_estimate(self, q_encoder, tau_link) -> np.ndarray:
        """The controller's estimate of the true link angles from encoder positions and the gear torques."""
        if not self.deflection_on:
            return np.asarray(q_encoder, dtype=float)
        return q_encoder - np.asarray(tau_link) / self.model.stiffness
