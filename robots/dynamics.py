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
        self._j_eff = np.zeros(robot.n)
        self._coupling = None
        self._iu = np.triu_indices(robot.n, 1)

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

    def coupled_loads(self, q, v, tau_shaft, *, refresh_inertia: bool = True,
                      free=None) -> tuple[np.ndarray, np.ndarray]:
        """Loads for drives that each integrate their own link, coupled through the other joints' shaft torques.

        The links obey M(q)·q̈ = τ_s − b(q, v) with b = g + C·v. With W = M⁻¹, joint i's row reads
        q̈_i / W_ii = τ_s,i − [b_i − (1/W_ii)·Σ_{j≠i} W_ij (τ_s,j − b_j)]: so each drive gets the inertia
        j_eff = 1/W_ii and the load torque in brackets, computed from the shaft torques of the last step.
        Coupling through torques (smooth spring states) rather than through accelerations keeps the explicit,
        once-per-cycle coupling stable; coupling through filtered accelerations is not.
        ``refresh_inertia=False`` reuses the last W (it changes slowly with posture) to save its cost.
        ``free``: a boolean mask of the joints that move (the others are held rigidly, e.g. no drive): W is
        then the inverse of the free joints' block of M, and the held joints get no coupling.
        Both arrays are overwritten by the next call.
        """
        q = np.asarray(q, dtype=float)
        if free is not None and not np.all(free):
            if refresh_inertia or self._coupling is None:
                m = pin.crba(self.model, self.data, q)
                m = np.triu(m) + np.triu(m, 1).T
                idx = np.flatnonzero(free)
                w = np.zeros_like(m)
                w[np.ix_(idx, idx)] = np.linalg.inv(m[np.ix_(idx, idx)])
                diag = np.diagonal(w).copy()
                held = diag == 0.0
                diag[held] = 1.0
                np.divide(1.0, diag, out=self._j_eff)
                self._j_eff[held] = np.diagonal(m)[held]
                coupling = w * self._j_eff[:, None]
                np.fill_diagonal(coupling, 0.0)
                self._coupling = coupling
            refresh_inertia = False
        elif refresh_inertia or self._coupling is None:
            w = pin.computeMinverse(self.model, self.data, q)
            iu = self._iu
            w.T[iu] = w[iu]                          # pinocchio fills the upper triangle only
            np.divide(1.0, np.diagonal(w), out=self._j_eff)
            coupling = w * self._j_eff[:, None]
            np.fill_diagonal(coupling, 0.0)
            self._coupling = coupling
        b = pin.nonLinearEffects(self.model, self.data, q, np.asarray(v, dtype=float))
        f = np.subtract(tau_shaft, b)
        np.subtract(b, self._coupling @ f, out=self._tau_load)
        return self._tau_load, self._j_eff
