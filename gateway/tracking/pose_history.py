"""PoseHistory: the controller's recent TCP pose estimates, so a frame is placed where the robot was
when the profile was captured (latency compensation), not where it is when the frame arrives."""
from __future__ import annotations

import numpy as np
import pinocchio as pin

import robots


class PoseHistory:
    """A ring of (t, position, rotation, value) samples with times increasing; ``at(t)`` interpolates.
    ``value`` is a scalar kept with each pose (the tracker keeps the path distance there)."""

    def __init__(self, span: float = 1.0, cycle: float = 1e-3):
        self.capacity = max(16, int(np.ceil(span / cycle)) + 8)
        self._t = np.full(self.capacity, np.nan)
        self._p = np.zeros((self.capacity, 3))
        self._R = np.zeros((self.capacity, 3, 3))
        self._v = np.zeros(self.capacity)
        self._n = 0           # samples written in total

    def __len__(self) -> int:
        return min(self._n, self.capacity)

    def add(self, t: float, pose: robots.Pose, value: float = 0.0) -> None:
        if self._n and t <= self._t[(self._n - 1) % self.capacity]:
            return             # same instant again (or older): keep the first
        k = self._n % self.capacity
        self._t[k], self._p[k], self._R[k], self._v[k] = t, pose.p, pose.R, value
        self._n += 1

    @property
    def span(self) -> tuple[float, float]:
        """(oldest, newest) time held, s; (nan, nan) when empty."""
        if not self._n:
            return float("nan"), float("nan")
        first = 0 if self._n <= self.capacity else self._n % self.capacity
        return float(self._t[first]), float(self._t[(self._n - 1) % self.capacity])

    def at(self, t: float) -> tuple[robots.Pose, float] | None:
        """(pose, value) at time t, interpolated (linear in position and value, geodesic in rotation); None
        outside the span held (older than the ring, or newer than the last sample by more than a sample
        interval)."""
        n = len(self)
        if n == 0:
            return None
        cap = self.capacity
        times = self._t
        start = 0 if self._n <= cap else self._n % cap      # the oldest sample; the ring runs on from there
        last = (self._n - 1) % cap
        if t < times[start] or n == 1 and t != times[start]:
            return None
        if t >= times[last]:
            gap = times[last] - times[(self._n - 2) % cap] if n > 1 else 0.0
            if t - times[last] > gap + 1e-12:
                return None
            return robots.Pose._trusted(self._p[last].copy(), self._R[last].copy()), float(self._v[last])
        # the last sample at or before t, searched in the ring's two runs (older part first) as they lie
        if start == 0:
            a = int(times[:n].searchsorted(t, "right")) - 1
        elif t < times[0]:
            a = start + int(times[start:cap].searchsorted(t, "right")) - 1
        else:
            a = int(times[:start].searchsorted(t, "right")) - 1
        b = (a + 1) % cap
        f = (t - times[a]) / (times[b] - times[a])
        p = self._p[a] + f * (self._p[b] - self._p[a])
        w = pin.log3(self._R[a].T @ self._R[b])
        value = float(self._v[a] + f * (self._v[b] - self._v[a]))
        return robots.Pose._trusted(p, self._R[a] @ pin.exp3(f * w)), value


def tcp_from_encoders(kin, q_encoder, tau_model, stiffness) -> robots.Pose:
    """The controller's estimate of the actual TCP: FK of the link angles the motor encoders imply, the
    gears' wind-up taken out: q_link = q_encoder − τ/k, with τ the rigid-body torque the arm needs
    (e.g. RNEA of the commanded motion, what the feed-forward computed) and k each gear's stiffness.

    Not the measured motor torque: that carries the motor-side friction (tens of N·m at the link on the
    main axes), which never reaches the gear; τ_measured/k is off by friction/k, ~0.3 mm at the torch.
    """
    q = np.asarray(q_encoder, dtype=float) - np.asarray(tau_model, dtype=float) / np.asarray(stiffness, dtype=float)
    return kin.fk(q)
