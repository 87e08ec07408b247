"""Geometric paths of the TCP, parameterised by a path coordinate s in [0, S].

Each path gives the position p(s) with its first two derivatives, the orientation R(s), and the world
angular rate per unit of s (w1, with ω = w1·ṡ) with its derivative (w2, α = w1·s̈ + w2·ṡ²). Lines and arcs
are exact by construction: a line is p0 + s·u (s in metres), or, for a move that is mostly rotation,
p0 + (s/Θ)·d with s the rotation angle; orientation follows R0·exp(σ·log(R0ᵀR1)) by the same σ.

`bounds` are the largest |p'|, |p''|, |p'''| and |w1|, |w2|, |w3| along the path: what turns Cartesian
limits into limits on ṡ, s̈, s⃛ (limits.py). Paths are constant models; nothing here keeps state.

`state(s, sd, sdd)` is the per-cycle call: the TCP's (p, R, v, ω, a, α) for the path speed ṡ and
acceleration s̈, the same floats as derivs/rotation/rot_rates combined, with the 3-vectors as lists of
floats (arithmetic on three floats is cheaper than numpy's per-call cost) and R a fresh array.
"""
from __future__ import annotations

import bisect
import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from . import so3


def _state_from(path, s: float, sd: float, sdd: float):
    """state() from the path's derivs/rotation/rot_rates (paths without a float version of their own)."""
    p, dp, ddp = path.derivs(s)
    w1, w2 = path.rot_rates(s)
    return (p.tolist(), np.array(path.rotation(s)), (dp * sd).tolist(), (w1 * sd).tolist(),
            (dp * sdd + ddp * (sd * sd)).tolist(), (w1 * sdd + w2 * (sd * sd)).tolist())


class PathError(ValueError):
    """A path that cannot be built (degenerate circle, zero length...)."""


@dataclass(frozen=True)
class GeometryBounds:
    """Bounds of the derivatives along the path: position (m per unit s^k) and rotation (rad per unit s^k)."""
    lin: tuple   # (max|p'|, max|p''|, max|p'''|)
    rot: tuple   # (max|w1|, max|w2|, max|w3|)


class _Geodesic:
    """Orientation R0·exp(σ·W) with σ = s/S, W = log(R0ᵀR1), shared by lines and arcs: its world rate per unit
    of s is R0·W/S at every s (exp(σW)·W = W), so w1 is constant and w2 zero. Needs R0, W, angle, S, _w1, _zero."""

    def rotation(self, s: float) -> np.ndarray:
        if self.angle == 0.0:
            return self.R0
        return self.R0 @ so3.exp3((s / self.S) * self.W)

    def rot_rates(self, s: float):
        return self._w1, self._zero


class LinePath(_Geodesic):
    """Straight line from (p0, R0) to (p1, R1), orientation on the SO(3) geodesic by the same parameter."""
    kind = "line"

    def __init__(self, p0, R0, p1, R1, by_angle: bool = False):
        self.p0 = np.asarray(p0, dtype=float)
        self.p1 = np.asarray(p1, dtype=float)
        self.R0 = np.asarray(R0, dtype=float)
        self.R1 = np.asarray(R1, dtype=float)
        self.d = self.p1 - self.p0
        self.length = float(np.linalg.norm(self.d))
        self.W = so3.log3(self.R0.T @ self.R1)
        self.angle = float(np.linalg.norm(self.W))
        self.by_angle = bool(by_angle)
        self.S = self.angle if by_angle else self.length
        if self.S <= 0.0:
            raise PathError("zero-length path")
        self.unit = "rad" if by_angle else "m"
        self._dp = self.d / self.S                 # exactly u when parameterised by length
        self._w1 = self.R0 @ (self.W / self.S)     # R(s)·W/S is constant: exp(σW)·W = W
        self.bounds = GeometryBounds(lin=(self.length / self.S, 0.0, 0.0), rot=(self.angle / self.S, 0.0, 0.0))
        self._zero = np.zeros(3)
        self._floats = (self.p0.tolist(), self._dp.tolist(), self._w1.tolist(), self.W.tolist())

    def point(self, s: float) -> np.ndarray:
        return self.p0 + s * self._dp

    def derivs(self, s: float):
        return self.p0 + s * self._dp, self._dp, self._zero

    def state(self, s: float, sd: float, sdd: float):
        (p0, p1, p2), dp, w1, (W0, W1, W2) = self._floats
        if self.angle == 0.0:
            R = self.R0.copy()
        else:
            k = s / self.S
            R = self.R0 @ pin.exp3(np.array([k * W0, k * W1, k * W2]))
        # p'' = 0 and w2 = 0 on a line: their terms drop out
        return ([p0 + s * dp[0], p1 + s * dp[1], p2 + s * dp[2]], R, [x * sd for x in dp], [x * sd for x in w1],
                [x * sdd for x in dp], [x * sdd for x in w1])


class ArcPath(_Geodesic):
    """Circular arc from p0 through `via` to p1, parameterised by arc length; orientation as on a line."""
    kind = "arc"

    def __init__(self, p0, via, p1, R0, R1):
        p0, via, p1 = (np.asarray(x, dtype=float) for x in (p0, via, p1))
        a, b = via - p0, p1 - p0
        n = np.cross(a, b)
        nn = float(np.linalg.norm(n))
        scale = max(np.linalg.norm(a), np.linalg.norm(b), 1e-12)
        if nn < 1e-9 * scale * scale:
            raise PathError("start, via and end points are on one line (no circle through them)")
        # circumcentre of the triangle (p0, via, p1)
        c = p0 + np.cross((a @ a) * b - (b @ b) * a, n) / (2.0 * nn * nn)
        n = n / nn
        self.center = c
        self.radius = float(np.linalg.norm(p0 - c))
        self.e1 = (p0 - c) / self.radius
        self.e2 = np.cross(n, self.e1)
        self.normal = n

        def angle_of(x):
            v = x - c
            return math.atan2(float(v @ self.e2), float(v @ self.e1)) % (2.0 * math.pi)

        self.sweep = angle_of(p1)
        if self.sweep <= 0.0:
            raise PathError("end point coincides with the start point")
        if not angle_of(via) < self.sweep:   # the orientation of e2 makes via lie on the way by construction
            raise PathError("via point is not between start and end on the circle")
        self.length = self.radius * self.sweep
        self.S = self.length
        self.unit = "m"
        self.p0, self.p1 = p0, p1
        self.R0, self.R1 = np.asarray(R0, dtype=float), np.asarray(R1, dtype=float)
        self.W = so3.log3(self.R0.T @ self.R1)
        self.angle = float(np.linalg.norm(self.W))
        self._w1 = self.R0 @ (self.W / self.S)
        k = 1.0 / self.radius
        self.bounds = GeometryBounds(lin=(1.0, k, k * k), rot=(self.angle / self.S, 0.0, 0.0))
        self._zero = np.zeros(3)
        self._floats = (self.center.tolist(), self.e1.tolist(), self.e2.tolist(), self._w1.tolist(),
                        self.W.tolist())

    def point(self, s: float) -> np.ndarray:
        th = s / self.radius
        return self.center + self.radius * (math.cos(th) * self.e1 + math.sin(th) * self.e2)

    def derivs(self, s: float):
        th = s / self.radius
        c, si = math.cos(th), math.sin(th)
        radial = c * self.e1 + si * self.e2
        p = self.center + self.radius * radial
        dp = -si * self.e1 + c * self.e2
        ddp = -radial / self.radius
        return p, dp, ddp

    def state(self, s: float, sd: float, sdd: float):
        # derivs() term by term on floats
        C, e1, e2, w1, (W0, W1, W2) = self._floats
        r = self.radius
        th = s / r
        c, si = math.cos(th), math.sin(th)
        radial = [c * x + si * y for x, y in zip(e1, e2)]
        p = [o + r * x for o, x in zip(C, radial)]
        dp = [-si * x + c * y for x, y in zip(e1, e2)]
        ddp = [-x / r for x in radial]
        if self.angle == 0.0:
            R = self.R0.copy()
        else:
            k = s / self.S
            R = self.R0 @ pin.exp3(np.array([k * W0, k * W1, k * W2]))
        sd2 = sd * sd
        return (p, R, [x * sd for x in dp], [x * sd for x in w1],
                [x * sdd + y * sd2 for x, y in zip(dp, ddp)], [x * sdd for x in w1])


class SubPath:
    """The part [a, b] of another path, re-parameterised to start at 0."""

    def __init__(self, base, a: float, b: float):
        if not 0.0 <= a < b <= base.S * (1 + 1e-12):
            raise PathError(f"sub-path [{a}, {b}] outside [0, {base.S}]")
        self.base, self.a, self.b = base, float(a), float(min(b, base.S))
        self.S = self.b - self.a
        self.kind = base.kind
        self.unit = base.unit
        self.bounds = base.bounds

    def point(self, s):
        return self.base.point(self.a + s)

    def derivs(self, s):
        return self.base.derivs(self.a + s)

    def rotation(self, s):
        return self.base.rotation(self.a + s)

    def rot_rates(self, s):
        return self.base.rot_rates(self.a + s)

    def state(self, s, sd, sdd):
        return self.base.state(self.a + s, sd, sdd)


# Bernstein -> power basis for degree 5: B(λ) = Σ_k λ^k Σ_i M[k, i] P_i
_M5 = np.array([[math.comb(5, i) * math.comb(5 - i, k - i) * (-1) ** (k - i) if k >= i else 0
                 for i in range(6)] for k in range(6)], dtype=float)
_GL_X, _GL_W = np.polynomial.legendre.leggauss(8)


class BlendPath:
    """Corner blend between two lines meeting at C (incoming direction u1, outgoing u2).

    A quintic Bézier whose control points lie on the two lines within distance d of the corner, three
    on each: the curve starts and ends tangent to the lines with zero curvature (so the commanded
    acceleration is continuous when the speed along it is), and by the convex-hull property it never
    leaves the ball of radius d around the corner. It is parameterised by arc length through a dense
    table λ(s) (cubic Hermite on exact derivatives); the points are exactly on the curve.

    Orientation: R(s) = Rc·exp(φ(s)) with φ a quintic in s matching the two lines' rotation vectors
    relative to the corner orientation Rc (value, slope, zero second derivative) at both ends, so the
    angular velocity and acceleration are continuous across the junctions too.
    """
    kind = "blend"
    _N = 400

    def __init__(self, corner, u1, u2, d: float, Rc, phi_in, dphi_in, phi_out, dphi_out):
        C = np.asarray(corner, dtype=float)
        u1 = np.asarray(u1, dtype=float)
        u2 = np.asarray(u2, dtype=float)
        self.corner, self.d = C, float(d)
        # fractions chosen to keep the peak curvature (~1.2/d at 90°) and its slope low
        pts = [C - d * u1, C - 0.7 * d * u1, C - 0.4 * d * u1, C + 0.4 * d * u2, C + 0.7 * d * u2, C + d * u2]
        P = np.array(pts)
        self.P = P
        self._c = _M5 @ P                          # power-basis coefficients, (6, 3)
        self._c1 = np.array([k * self._c[k] for k in range(1, 6)])       # B'
        self._c2 = np.array([k * (k - 1) * self._c[k] for k in range(2, 6)])  # B''
        # arc-length table
        lam = np.linspace(0.0, 1.0, self._N + 1)
        h = 1.0 / self._N
        nodes = (lam[:-1, None] + 0.5 * h * (_GL_X[None, :] + 1.0)).ravel()
        pieces = 0.5 * h * (self._speed_np(nodes).reshape(self._N, -1) @ _GL_W)
        s = np.concatenate([[0.0], np.cumsum(pieces)])
        self._lam = lam
        self._s = s
        self._s_list = s.tolist()
        self._dlam = 1.0 / self._speed_np(lam)     # dλ/ds at the nodes
        self.S = float(s[-1])
        self.length = self.S
        self.unit = "m"
        self.Rc = np.asarray(Rc, dtype=float)
        self._phi = _quintic_hermite(np.asarray(phi_in, float), np.asarray(dphi_in, float),
                                     np.asarray(phi_out, float), np.asarray(dphi_out, float), self.S)
        self._rotates = bool(np.any(self._phi != 0.0))
        self._phi_rows = self._phi.tolist()
        self.bounds = self._sampled_bounds()

    # --- Bézier in its own parameter λ
    def _speed_np(self, lam):
        lam = np.atleast_1d(lam)
        powers = np.vstack([lam ** k for k in range(5)])        # (5, n)
        d = self._c1.T @ powers                                 # (3, n)
        return np.linalg.norm(d, axis=0)

    def _bez(self, lam: float):
        c, c1, c2 = self._c, self._c1, self._c2
        p = ((((c[5] * lam + c[4]) * lam + c[3]) * lam + c[2]) * lam + c[1]) * lam + c[0]
        d1 = (((c1[4] * lam + c1[3]) * lam + c1[2]) * lam + c1[1]) * lam + c1[0]
        d2 = ((c2[3] * lam + c2[2]) * lam + c2[1]) * lam + c2[0]
        return p, d1, d2

    def _lambda(self, s: float) -> float:
        s = min(max(s, 0.0), self.S)
        i = min(max(bisect.bisect_right(self._s_list, s) - 1, 0), self._N - 1)
        s0, s1 = self._s_list[i], self._s_list[i + 1]
        h = s1 - s0
        x = (s - s0) / h
        l0, l1 = self._lam[i], self._lam[i + 1]
        m0, m1 = self._dlam[i] * h, self._dlam[i + 1] * h
        x2, x3 = x * x, x * x * x
        return ((2 * x3 - 3 * x2 + 1) * l0 + (x3 - 2 * x2 + x) * m0
                + (-2 * x3 + 3 * x2) * l1 + (x3 - x2) * m1)

    # --- path interface
    def point(self, s: float) -> np.ndarray:
        return self._bez(self._lambda(s))[0]

    def derivs(self, s: float):
        p, b1, b2 = self._bez(self._lambda(s))
        sp2 = float(b1 @ b1)
        lp = 1.0 / math.sqrt(sp2)                    # dλ/ds
        lpp = -float(b1 @ b2) * lp ** 4              # d²λ/ds²
        return p, b1 * lp, b2 * (lp * lp) + b1 * lpp

    def _phi_at(self, s: float, order: int = 0) -> np.ndarray:
        return np.array(_poly_eval_rows(self._phi_rows, s, order))

    def rotation(self, s: float) -> np.ndarray:
        if not self._rotates:
            return self.Rc
        return self.Rc @ so3.exp3(self._phi_at(s))

    def _w1(self, s: float) -> np.ndarray:
        phi = self._phi_at(s)
        return self.Rc @ so3.exp3(phi) @ (pin.Jexp3(phi) @ self._phi_at(s, 1))

    def rot_rates(self, s: float):
        if not self._rotates:
            z = np.zeros(3)
            return z, z
        h = 1e-6 * max(self.S, 1e-6)
        a, b = max(s - h, 0.0), min(s + h, self.S)
        return self._w1(s), (self._w1(b) - self._w1(a)) / (b - a)

    def state(self, s: float, sd: float, sdd: float):
        if not self._rotates:
            return _state_from(self, s, sd, sdd)
        # rotation() and rot_rates() share R(s) and w1(s): computed once here
        p, dp, ddp = self.derivs(s)
        phi = self._phi_at(s)
        R = self.Rc @ so3.exp3(phi)
        w1 = R @ (pin.Jexp3(phi) @ self._phi_at(s, 1))
        h = 1e-6 * max(self.S, 1e-6)
        a, b = max(s - h, 0.0), min(s + h, self.S)
        w2 = (self._w1(b) - self._w1(a)) / (b - a)
        return (p.tolist(), R, (dp * sd).tolist(), (w1 * sd).tolist(),
                (dp * sdd + ddp * (sd * sd)).tolist(), (w1 * sdd + w2 * (sd * sd)).tolist())

    def _sampled_bounds(self) -> GeometryBounds:
        n = 4001
        lam = np.linspace(0.0, 1.0, n)
        powers = np.vstack([lam ** k for k in range(5)])
        b1 = (self._c1.T @ powers).T
        b2 = (self._c2.T @ powers[:4]).T
        sp = np.linalg.norm(b1, axis=1)
        lp = 1.0 / sp
        lpp = -np.einsum("ij,ij->i", b1, b2) * lp ** 4
        d2 = b2 * (lp * lp)[:, None] + b1 * lpp[:, None]
        ss = np.interp(lam, self._lam, self._s)
        d3 = np.gradient(d2, ss, axis=0)
        lin = (1.0, 1.05 * float(np.max(np.linalg.norm(d2, axis=1))),
               1.1 * float(np.max(np.linalg.norm(d3, axis=1))))
        if not self._rotates:
            return GeometryBounds(lin=lin, rot=(0.0, 0.0, 0.0))
        ss = np.linspace(0.0, self.S, 1001)
        w1 = np.array([self._w1(s) for s in ss])
        w2 = np.gradient(w1, ss, axis=0)
        w3 = np.gradient(w2, ss, axis=0)
        rot = tuple(1.1 * float(np.max(np.linalg.norm(w, axis=1))) for w in (w1, w2, w3))
        return GeometryBounds(lin=lin, rot=rot)


def _quintic_hermite(x0, v0, x1, v1, T):
    """Coefficients (6, 3) in s of the quintic with x, x', x'' = (x0, v0, 0) at 0 and (x1, v1, 0) at T."""
    c0, c1, c2 = x0, v0, np.zeros_like(x0)
    dx = x1 - x0 - v0 * T
    dv = v1 - v0
    c3 = (10 * dx - 4 * dv * T) / T ** 3
    c4 = (-15 * dx + 7 * dv * T) / T ** 4
    c5 = (6 * dx - 3 * dv * T) / T ** 5
    return np.array([c0, c1, c2, c3, c4, c5])


def _poly_eval_rows(rows, s: float, order: int) -> list:
    """The order-th derivative at s of the polynomial with coefficient rows (one per power, of 3 floats):
    Σ_k perm(k, order)·c_k·s^(k − order), term by term in the order numpy would add them, on floats."""
    o0 = o1 = o2 = 0.0
    for k in range(order, len(rows)):
        coef = math.perm(k, order)
        sp = s ** (k - order)
        c0, c1, c2 = rows[k]
        o0 = o0 + coef * c0 * sp
        o1 = o1 + coef * c1 * sp
        o2 = o2 + coef * c2 * sp
    return [o0, o1, o2]
