"""Model-based feed-forward the controller adds to its CSP set-points: joint torques and gear deflection.

A motor encoder does not see the reducer wind up under load, so a robot held at a commanded motor position sags
by τ/k at the link (about 0.2 mrad on weld6's J2 at home: 0.3 mm at the torch). Industrial controllers
compensate it from their dynamic model; so does this one: the torque the rigid-body model needs for the
commanded motion, τ = M(q)q̈ + C(q,q̇)q̇ + g(q), goes to the drives as torque feed-forward (0x60B2), and the
motor target is advanced by the deflection τ/k of each joint's gear. Stiffness comes from the robot
description — the same data the plant is built from, so the compensation here is as good as the model.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class FeedForwardModel:
    """What the compensation uses: per-joint gear stiffness (N·m/rad, link side). Constant."""
    stiffness: np.ndarray

    @classmethod
    def of(cls, robot) -> "FeedForwardModel":
        return cls(np.array([d.gear_stiffness for d in robot.drives], dtype=float))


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
        return target, (tau if self.torque_on else np.zeros_like(tau))

    def link_estimate(self, q_encoder, tau_link) -> np.ndarray:
        """The controller's estimate of the true link angles from encoder positions and the gear torques."""
        if not self.deflection_on:
            return np.asarray(q_encoder, dtype=float)
        return q_encoder - np.asarray(tau_link) / self.model.stiffness
