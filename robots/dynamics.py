"""Dynamics workspace: rigid-body joint torques on the link side (N·m), from pinocchio RNEA/CRBA.

One per thread (it owns a pinocchio Data). Gravity is the model's (−9.81 m/s² along the base z).
"""
from __future__ import annotations

import numpy as np
import pinocchio as pin


class Dynamics:
    """Inverse dynamics of one robot model (with its payload)."""

    def __init__(self, robot):
        self.robot = robot
        self.model = robot.model
        self.data = robot.model.createData()
        self._tau_load = np.zeros(robot.n)
        self._m_diag = np.zeros(robot.n)

    def gravity(self, q) -> np.ndarray:
        """g(q): the torques that hold the arm still in posture q."""
        return pin.computeGeneralizedGravity(self.model, self.data, np.asarray(q, dtype=float))

    def rnea(self, q, v, a) -> np.ndarray:
        """M(q)·a + C(q, v)·v + g(q)."""
        return pin.rnea(self.model, self.data, np.asarray(q, dtype=float), np.asarray(v, dtype=float),
                        np.asarray(a, dtype=float))

    def mass_matrix(self, q) -> np.ndarray:
        """M(q), symmetric (n, n), kg·m²."""
        return np.array(pin.crba(self.model, self.data, np.asarray(q, dtype=float)))

    def loads(self, q, v, a) -> tuple[np.ndarray, np.ndarray]:
        """What each joint's drive feels from the rest of the robot, once per cycle.

        tau_load = g(q) + C(q, v)·v + (M(q) − diag M(q))·a: everything but the joint's own inertia term;
        m_diag = diag M(q): the link-side inertia the joint sees (kg·m²), so the drive adds m_diag·a itself.
        Both arrays belong to this workspace and are overwritten by the next call: copy them to keep them.
        """
        a = np.asarray(a, dtype=float)
        tau = pin.rnea(self.model, self.data, np.asarray(q, dtype=float), np.asarray(v, dtype=float), a)
        pin.crba(self.model, self.data, np.asarray(q, dtype=float))
        np.copyto(self._m_diag, np.diagonal(self.data.M))
        np.subtract(tau, self._m_diag * a, out=self._tau_load)
        return self._tau_load, self._m_diag
