"""NominalPath: the program's Cartesian TCP path as a function of path distance d, from a dry run.

d is what CycleCommand.path_distance counts: metres of nominal Cartesian path travelled since the
program started (MOVJ and dwells add nothing). The path comes from running the MotionRunner without
corrections at a coarse cycle (10 ms by default) and keeping every Cartesian command: the planner's
geometry does not depend on the cycle, only the move start times (quantised to the cycle) do, so
``time(d)`` is nominal timing to within a cycle per move while ``point(d)`` is exact to the chord error
between samples (well under a µm at weld speeds: 0.1 mm spacing at 10 mm/s, and a straight line is exact).

Where a MOVJ lies between two Cartesian moves, d stands still while the TCP jumps: the path is kept as
runs of Cartesian motion, and a d on a boundary belongs to the later run.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

import robots
from gateway.recordings.poses import slerp

CARTESIAN_SEGMENTS = ("line", "arc", "blend")


class NominalPathError(ValueError):
    """A nominal path that cannot be made (a program that does not run dry, no Cartesian motion); one line."""


@dataclass(frozen=True)
class ArcInterval:
    """Where the arc is on along the path: distances (m) and nominal times (s)."""
    d0: float
    d1: float
    t0: float
    t1: float

    @property
    def length(self) -> float:
        return self.d1 - self.d0


class _Run:
    """One stretch of Cartesian motion: samples with strictly increasing d."""

    def __init__(self, t, d, p, quat):
        self.t, self.d, self.p, self.quat = t, d, p, quat
        self.d0, self.d1 = float(d[0]), float(d[-1])
        # per sample segment, for project(): its vector, squared length, and the divisor that length gives
        self.ab = p[1:] - p[:-1]
        self.L2 = np.einsum("ij,ij->i", self.ab, self.ab)
        self.L2_div = np.where(self.L2 > 0, self.L2, 1.0)


class NominalPath:
    """The nominal TCP path (world = robot base frame). Constant once built."""

    def __init__(self, runs: list[_Run], t_all: np.ndarray, d_all: np.ndarray, tool: robots.Pose,
                 arcs: list[ArcInterval], source: str):
        if not runs:
            raise NominalPathError(f"{source}: the program has no Cartesian motion to track along")
        self._runs = runs
        self._t_all, self._d_all = t_all, d_all
        self.tool = tool
        self._arcs = tuple(arcs)
        self.source = source
        self._starts = np.array([r.d0 for r in runs])

    # ---- building -----------------------------------------------------------------------------------------
    @classmethod
    def from_program(cls, program, robot=None, *, cycle: float = 0.01, q_start=None,
                     max_time: float = 3600.0) -> "NominalPath":
        """Dry-run ``program`` (no corrections) from ``q_start`` (default the robot's home) at ``cycle`` s."""
        from gateway.motion import MotionRunner

        robot = robot or robots.load(program.robot)
        if isinstance(robot, str):
            robot = robots.load(robot)
        tool = program.tool
        tool_pose = robot.tool if tool is None else robots.Pose(tool.frame.p, tool.frame.R)
        q0 = np.array(robot.q_home if q_start is None else q_start, dtype=float)
        runner = MotionRunner(robot, program, cycle)
        runner.start(q0)
        first = robot.with_tool(tool_pose).kinematics().fk(q0)     # the TCP before the first step
        rows = [(runner.t, 0.0, np.array(first.p), np.array(first.R), False, False)]
        while True:
            cmd = runner.step()
            cart = cmd.kind in ("MOVL", "MOVC") and cmd.segment in CARTESIAN_SEGMENTS
            rows.append((cmd.t, cmd.path_distance, np.array(cmd.pose.p), np.array(cmd.pose.R),
                         cmd.arc_on and cart, cart))
            if cmd.done:
                if cmd.stop_reason is not None:
                    raise NominalPathError(f"{program.source}: the dry run stopped at {cmd.t:.2f} s: "
                                           f"{cmd.stop_reason}")
                break
            if cmd.t > max_time:
                raise NominalPathError(f"{program.source}: the dry run did not end within {max_time:g} s")
        return cls.from_samples(rows, tool_pose, program.source)

    @classmethod
    def from_samples(cls, rows, tool: robots.Pose | None = None, source: str = "<samples>") -> "NominalPath":
        """From command samples ``(t, d, p (3,), R (3, 3), arc_on, cartesian)`` in time order. A run of
        Cartesian samples starts at the sample before it (where the robot stood when the move began);
        while d stands still the sample keeps the latest time (when the robot leaves the point)."""
        runs: list[_Run] = []
        arcs: list[ArcInterval] = []
        cur = None
        arc_start = None
        for k, (t, d, p, R, arc, cart) in enumerate(rows):
            if arc and cart and arc_start is None:
                arc_start = rows[k - 1] if k > 0 else rows[k]
            elif not (arc and cart) and arc_start is not None:
                last = rows[k - 1]
                arcs.append(ArcInterval(float(arc_start[1]), float(last[1]), float(arc_start[0]), float(last[0])))
                arc_start = None
            if cart:
                if cur is None:
                    base = rows[k - 1] if k > 0 else rows[k]
                    cur = [[base[0]], [base[1]], [base[2]], [base[3]]]
                if d <= cur[1][-1] + 1e-12:
                    cur[0][-1] = t             # at rest: the point is left later
                    continue
                for lst, v in zip(cur, (t, d, p, R)):
                    lst.append(v)
            elif cur is not None:
                runs.append(_make_run(cur))
                cur = None
        if cur is not None:
            runs.append(_make_run(cur))
        if arc_start is not None:
            last = rows[-1]
            arcs.append(ArcInterval(float(arc_start[1]), float(last[1]), float(arc_start[0]), float(last[0])))
        runs = [r for r in runs if len(r.d) >= 2]
        t_all = np.array([r[0] for r in rows], dtype=float)
        d_all = np.maximum.accumulate(np.array([r[1] for r in rows], dtype=float))
        return cls(runs, t_all, d_all, tool if tool is not None else robots.Pose.identity(), arcs, source)

    # ---- lookup -------------------------------------------------------------------------------------------
    @property
    def length(self) -> float:
        return self._runs[-1].d1

    @property
    def d_range(self) -> tuple[float, float]:
        return self._runs[0].d0, self._runs[-1].d1

    def _run(self, d: float) -> _Run:
        k = int(self._starts.searchsorted(d, "right")) - 1
        return self._runs[max(k, 0)]

    def point(self, d: float) -> np.ndarray:
        """TCP position (m) at path distance d (held at the ends of the Cartesian motion)."""
        r = self._run(d)
        return np.array(_interp_rows(float(d), r.d, r.p))

    def points(self, d) -> np.ndarray:
        """Positions (N×3) at many distances."""
        d = np.asarray(d, dtype=float).reshape(-1)
        out = np.empty((len(d), 3))
        k = np.clip(np.searchsorted(self._starts, d, side="right") - 1, 0, len(self._runs) - 1)
        for j in np.unique(k):
            r, sel = self._runs[j], k == j
            for i in range(3):
                out[sel, i] = np.interp(d[sel], r.d, r.p[:, i])
        return out

    def rotation(self, d: float) -> np.ndarray:
        """TCP orientation (3×3) at d (slerp between samples)."""
        r = self._run(d)
        i = int(np.clip(np.searchsorted(r.d, d, side="right") - 1, 0, len(r.d) - 2))
        f = float(np.clip((d - r.d[i]) / (r.d[i + 1] - r.d[i]), 0.0, 1.0))
        q = slerp(r.quat[i:i + 1], r.quat[i + 1:i + 2], np.array([f]))[0]
        return pin.Quaternion(q[3], q[0], q[1], q[2]).toRotationMatrix()

    def pose(self, d: float) -> robots.Pose:
        return robots.Pose._trusted(self.point(d), self.rotation(d))

    def tangent(self, d: float) -> np.ndarray:
        """Unit direction of travel at d (of the sample segment containing d)."""
        r = self._run(d)
        i = int(np.clip(np.searchsorted(r.d, d, side="right") - 1, 0, len(r.d) - 2))
        v = r.p[i + 1] - r.p[i]
        n = np.linalg.norm(v)
        return v / n if n > 0 else np.array([1.0, 0.0, 0.0])

    def time(self, d: float) -> float:
        """Nominal time (s since the program's start) at which the TCP passes d."""
        r = self._run(d)
        return float(np.interp(d, r.d, r.t))

    def distance_at(self, t) -> np.ndarray | float:
        """Nominal path distance at time(s) t."""
        out = np.interp(t, self._t_all, self._d_all)
        return float(out) if np.ndim(out) == 0 else out

    def pose_at_time(self, t: float) -> robots.Pose:
        """Nominal TCP pose at time t, where the TCP is on a Cartesian run (MOVJ: the nearest run's end)."""
        return self.pose(self.distance_at(t))

    def arc_on(self) -> list[ArcInterval]:
        """Stretches of the path with the arc on (Cartesian moves only), in order."""
        return list(self._arcs)

    def project(self, p, near: float | None = None, window: float = 0.1, *,
                span: tuple[float, float] | None = None, extend: bool = True) -> float:
        """The path distance whose point is nearest to p (m); searched within ±window of ``near`` if given,
        and only within ``span`` = (d_lo, d_hi) if given (e.g. one arc-on stretch, so that a point past the
        seam's end is not put on the retract move that follows it).

        ``extend``: a point beyond an end of the searched path projects onto the straight extension of
        the tangent there (d below the start or above the end) rather than onto the end itself.
        """
        p = np.asarray(p, dtype=float)
        lo_d, hi_d = -math.inf, math.inf
        if near is not None:
            lo_d, hi_d = near - window, near + window
        if span is not None:
            lo_d, hi_d = max(lo_d, span[0]), min(hi_d, span[1])
            if lo_d > hi_d:                              # the window misses the span: search all of it
                lo_d, hi_d = span
        best = (math.inf, 0.0)
        for r in self._runs:
            if r.d1 < lo_d or r.d0 > hi_d:
                continue
            lo = max(int(r.d.searchsorted(lo_d, "right")) - 1, 0)
            hi = min(int(r.d.searchsorted(hi_d, "left")) + 1, len(r.d))
            if hi - lo < 2:
                continue
            a, b = r.p[lo:hi - 1], r.p[lo + 1:hi]
            ab, L2 = r.ab[lo:hi - 1], r.L2[lo:hi - 1]        # b - a and |b - a|², made with the run
            f = np.einsum("ij,ij->i", p - a, ab) / r.L2_div[lo:hi - 1]
            np.minimum(np.maximum(f, 0.0, out=f), 1.0, out=f)          # np.clip(f, 0, 1)
            x = a + f[:, None] * ab
            px = p - x
            dist2 = np.einsum("ij,ij->i", px, px)
            k = int(np.argmin(dist2))
            if dist2[k] < best[0]:
                i = lo + k
                d = float(r.d[i] + f[k] * (r.d[i + 1] - r.d[i]))
                if extend and k == 0 and f[k] == 0.0 and (span is not None or lo == 0):
                    t = ab[0] / math.sqrt(L2[0]) if L2[0] > 0 else np.zeros(3)
                    d = float(r.d[lo] + np.dot(p - a[0], t))
                elif extend and k == len(ab) - 1 and f[k] == 1.0 and (span is not None or hi == len(r.d)):
                    t = ab[-1] / math.sqrt(L2[-1]) if L2[-1] > 0 else np.zeros(3)
                    d = float(r.d[hi - 1] + np.dot(p - b[-1], t))
                best = (float(dist2[k]), d)
        if math.isinf(best[0]):
            return self.project(p, extend=extend) if (near is not None or span is not None) else 0.0
        return best[1]

    def arc_span(self, d: float, margin: float = 0.0) -> tuple[float, float] | None:
        """(d0, d1) of the arc-on stretch within ``margin`` of d, or None."""
        for a in self._arcs:
            if a.d0 - margin <= d <= a.d1 + margin:
                return a.d0, a.d1
        return None

    # ---- making recordings along the program ----------------------------------------------------------------
    def sensor_path(self, tcp_to_measuring: robots.Pose, rate: float, *, interval: ArcInterval | None = None,
                    torch: tuple[float, float] | None = None, origin: float | None = None, frame_id: str = "world"):
        """A SensorPath (gateway.recordings) for make_recording: the measuring frame at the sensor rate
        while the torch goes through ``torch`` = (d_start, d_end) (default: the first arc-on interval),
        on the nominal timing, and s = the measured point's path distance − ``origin`` (default the
        interval's start: s counts along the weld). The first look-ahead of a seam is measured only if
        the torch range starts that much before it (an approach along the seam)."""
        from gateway.recordings import SensorPath

        if interval is None:
            arcs = self.arc_on()
            if not arcs:
                raise NominalPathError(f"{self.source}: no arc-on stretch to make a sensor path along")
            interval = arcs[0]
        d_a, d_b = torch if torch is not None else (interval.d0, interval.d1)
        t_a, t_b = self.time(d_a), self.time(d_b)
        t = t_a + np.arange(int(math.floor((t_b - t_a) * rate)) + 1) / rate
        origin = interval.d0 if origin is None else origin
        ahead = float(np.linalg.norm(tcp_to_measuring.p))
        pos, quat, s = np.empty((len(t), 3)), np.empty((len(t), 4)), np.empty(len(t))
        for k, tk in enumerate(t):
            d = self.distance_at(tk)
            frame = self.pose(d) * tcp_to_measuring
            pos[k] = frame.p
            c = pin.Quaternion(np.array(frame.R)).coeffs()
            quat[k] = c
            s[k] = self.project(frame.p, near=d + ahead, span=(interval.d0, interval.d1)) - origin
        s = np.maximum.accumulate(s)
        return SensorPath(t, pos, quat, s, frame_id)


def _interp_rows(x: float, xp: np.ndarray, fp: np.ndarray) -> list[float]:
    """[np.interp(x, xp, fp[:, i]) for each column i] for one x, as numpy's own loop computes it (the held
    ends, a sample hit exactly, slope·(x − x_j) + f_j between, the other end when that is nan), without
    three calls through its wrapper."""
    n = len(xp)
    if x != x:
        return [x] * fp.shape[1]
    j = int(xp.searchsorted(x, "right")) - 1      # xp[j] <= x < xp[j + 1]
    if j < 0:
        return fp[0].tolist()
    if j >= n - 1:                                 # at or past the last sample
        return fp[n - 1].tolist()
    x0, x1 = float(xp[j]), float(xp[j + 1])
    f0, f1 = fp[j].tolist(), fp[j + 1].tolist()
    if x0 == x:
        return f0
    dx = x1 - x0
    out = []
    for a, b in zip(f0, f1):
        slope = (b - a) / dx
        y = slope * (x - x0) + a
        if y != y:
            y = slope * (x - x1) + b
            if y != y and a == b:
                y = a
        out.append(y)
    return out


def _make_run(cur) -> _Run:
    t, d, p, R = cur
    quat = np.array([pin.Quaternion(np.array(m)).coeffs() for m in R])
    # keep neighbouring quaternions in one hemisphere so slerp takes the short way
    for k in range(1, len(quat)):
        if np.dot(quat[k], quat[k - 1]) < 0:
            quat[k] = -quat[k]
    return _Run(np.array(t, float), np.array(d, float), np.array(p, float), quat)
