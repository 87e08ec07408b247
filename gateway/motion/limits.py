"""Turning Cartesian and joint limits into limits on the path coordinate (ṡ, s̈, s⃛).

Along a path, any quantity X(s) (TCP position, orientation, a joint) moves as
    Ẋ = X'·ṡ,   Ẍ = X'·s̈ + X''·ṡ²,   X⃛ = X'·s⃛ + 3·X''·ṡ·s̈ + X'''·ṡ³,
so with bounds c1 ≥ |X'|, c2 ≥ |X''|, c3 ≥ |X'''| over the path, a 1-DoF motion within
|ṡ| ≤ v, |s̈| ≤ a, |s⃛| ≤ j keeps X within (V, A, J) whenever
    c1·v ≤ V,   c1·a + c2·v² ≤ A,   c1·j + 3·c2·v·a + c3·v³ ≤ J.
Each quantity adds one such constraint; the binding one wins. On a line (c2 = c3 = 0 for the TCP)
this is exactly the Cartesian limits; curvature and joint nonlinearity take their share first.
"""
from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class PathLimits:
    """Limits of the path coordinate: velocity, acceleration, jerk (per second, in the path's unit)."""
    velocity: float
    acceleration: float
    jerk: float

    def with_velocity(self, v: float) -> "PathLimits":
        return PathLimits(v, self.acceleration, self.jerk)

    def min(self, other: "PathLimits") -> "PathLimits":
        return PathLimits(min(self.velocity, other.velocity), min(self.acceleration, other.acceleration),
                          min(self.jerk, other.jerk))


@dataclass(frozen=True)
class Constraint:
    """One quantity along the path: derivative bounds (c1, c2, c3) and its limits (V, A, J)."""
    c1: float
    c2: float
    c3: float
    V: float
    A: float
    J: float
    name: str = ""


class LimitsError(ValueError):
    pass


def path_limits(v_cap: float, constraints: list) -> tuple:
    """Largest path limits within every constraint, with the velocity at most v_cap.

    Returns (PathLimits, name of the constraint that set the velocity). Second-order terms get at
    most half of each acceleration and jerk budget, so the first-order share never vanishes.
    """
    v, binding = v_cap, "speed"
    for c in constraints:
        if c.c1 > 0 and c.V / c.c1 < v:
            v, binding = c.V / c.c1, c.name
        if c.c2 > 0 and math.sqrt(0.5 * c.A / c.c2) < v:
            v, binding = math.sqrt(0.5 * c.A / c.c2), c.name + " (curvature)"
        if c.c3 > 0 and (0.25 * c.J / c.c3) ** (1.0 / 3.0) < v:
            v, binding = (0.25 * c.J / c.c3) ** (1.0 / 3.0), c.name + " (curvature)"
    a = math.inf
    for c in constraints:
        if c.c1 > 0:
            a = min(a, (c.A - c.c2 * v * v) / c.c1)
    # leave at least half of each jerk budget to the first-order term
    for c in constraints:
        if c.c2 > 0 and v > 0:
            a = min(a, 0.25 * c.J / (3.0 * c.c2 * v))
    j = math.inf
    for c in constraints:
        if c.c1 > 0:
            j = min(j, (c.J - 3.0 * c.c2 * v * a - c.c3 * v ** 3) / c.c1)
    if not (v > 0 and a > 0 and j > 0) or math.isinf(a) or math.isinf(j):
        raise LimitsError(f"no positive path limits (v={v:g}, a={a:g}, j={j:g})")
    return PathLimits(v, a, j), binding


def velocity_change_distance(v0: float, v1: float, a: float, j: float) -> float:
    """Distance to go from v0 to v1 (both with zero acceleration) as fast as (a, j) allow."""
    dv = abs(v1 - v0)
    if dv == 0.0:
        return 0.0
    t = 2.0 * math.sqrt(dv / j) if dv <= a * a / j else dv / a + a / j
    return 0.5 * (v0 + v1) * t   # the velocity curve is point-symmetric about its midpoint


def max_reachable_velocity(v_from: float, distance: float, a: float, j: float, v_cap: float) -> float:
    """Largest v in [v_from, v_cap] that can be reached from v_from within `distance` (v_cap if lower)."""
    if v_cap <= v_from or velocity_change_distance(v_from, v_cap, a, j) <= distance:
        return v_cap
    lo, hi = v_from, v_cap
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if velocity_change_distance(v_from, mid, a, j) <= distance:
            lo = mid
        else:
            hi = mid
    return lo
