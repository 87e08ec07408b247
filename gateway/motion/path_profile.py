"""The 1-DoF jerk-limited profile along a chain of path segments (Ruckig, one DoF).

A chain is what a MOVL or MOVC becomes, or several MOVLs joined by corner blends: segments with
their own path limits, and a velocity at every junction (zero at both ends). The boundary velocities
come from a backward/forward pass so that each segment can change from its entry to its exit velocity
within its length, and each segment is planned by Ruckig from its entry state (0, v_in, 0) to
(S, v_out, 0): the TCP never leaves the geometry, whatever the profile does.

PathChain is the model (constant); PathMotion is the execution: a list of planned pieces in time,
re-planned online from the state at a given time when the override changes or a stop is asked for.
"""
from __future__ import annotations

import bisect
import math
from dataclasses import dataclass

import ruckig

from .limits import PathLimits, max_reachable_velocity, velocity_change_distance

_EPS_S = 1e-12


@dataclass(frozen=True)
class Report:
    """How a segment's coordinate is reported: as move `slot` at base + scale·s (split for blends)."""
    slot: int
    base: float
    scale: float = 1.0


@dataclass(frozen=True)
class Segment:
    path: object
    limits: PathLimits
    first: Report
    second: Report = None        # blends: the second half belongs to the next move
    split: float = math.inf

    def move_position(self, s: float):
        if s < self.split:
            r = self.first
            return r.slot, r.base + r.scale * s
        r = self.second
        return r.slot, r.base + r.scale * (s - self.split)


@dataclass(frozen=True)
class PathChain:
    segments: tuple
    boundary: tuple     # nominal junction velocities, len = len(segments) + 1, zero at both ends
    offsets: tuple      # chain coordinate u at the start of each segment
    total: float

    @staticmethod
    def build(segments) -> "PathChain":
        segs = tuple(segments)
        n = len(segs)
        b = [0.0] * (n + 1)
        for k in range(1, n):
            b[k] = min(segs[k - 1].limits.velocity, segs[k].limits.velocity)
        margin = 0.999   # keep planned velocity changes strictly inside each segment's length
        for k in range(n - 1, 0, -1):       # backward: able to slow down to the next junction
            lim = segs[k].limits
            b[k] = max_reachable_velocity(b[k + 1], margin * segs[k].path.S, lim.acceleration, lim.jerk, b[k])
        for k in range(0, n - 1):           # forward: able to speed up from the previous junction
            lim = segs[k].limits
            b[k + 1] = max_reachable_velocity(b[k], margin * segs[k].path.S, lim.acceleration, lim.jerk, b[k + 1])
        offsets, u = [], 0.0
        for seg in segs:
            offsets.append(u)
            u += seg.path.S
        return PathChain(segments=segs, boundary=tuple(b), offsets=tuple(offsets), total=u)

    def locate(self, u: float):
        """Segment index and local coordinate of the chain coordinate u."""
        i = max(0, min(bisect.bisect_right(self.offsets, u) - 1, len(self.segments) - 1))
        return i, min(max(u - self.offsets[i], 0.0), self.segments[i].path.S)


@dataclass
class PathState:
    index: int      # segment
    s: float        # local coordinate in the segment
    sd: float
    sdd: float
    u: float        # chain coordinate


class _Piece:
    __slots__ = ("t0", "traj", "index", "brake", "u0", "v_out", "duration", "t1", "last")

    def __init__(self, t0, traj, index, brake=False, u0=0.0, v_out=0.0, last=False):
        self.t0, self.traj, self.index, self.brake, self.u0, self.v_out = t0, traj, index, brake, u0, v_out
        # read every cycle: kept as floats rather than asked of the trajectory each time
        self.duration = traj.duration
        self.t1 = t0 + self.duration
        self.last = brake or last          # nothing is planned after it


class PathMotion:
    """Execution of a PathChain from rest at time t0; sample(t) gives the path state at any later t."""

    def __init__(self, chain: PathChain, t0: float, override: float = 1.0):
        self.chain = chain
        self.override = override
        self._otg = ruckig.Ruckig(1)
        self._inp = ruckig.InputParameter(1)
        self._pieces: list = []
        self.stopping = False
        self._plan_segment(0, t0, 0.0, 0.0, 0.0)

    # --- planning
    def _ruckig(self, p0, v0, a0, pt, vt, lim: PathLimits, velocity_interface=False):
        inp = self._inp
        inp.control_interface = ruckig.ControlInterface.Velocity if velocity_interface \
            else ruckig.ControlInterface.Position
        inp.current_position = [p0]
        inp.current_velocity = [v0]
        inp.current_acceleration = [a0]
        inp.target_position = [pt]
        inp.target_velocity = [vt]
        inp.target_acceleration = [0.0]
        inp.max_velocity = [lim.velocity]
        inp.max_acceleration = [lim.acceleration]
        inp.max_jerk = [lim.jerk]
        traj = ruckig.Trajectory(1)
        result = self._otg.calculate(inp, traj)
        if result not in (ruckig.Result.Working, ruckig.Result.Finished):
            raise RuntimeError(f"Ruckig failed on the path profile ({result})")
        return traj

    def _change_distance(self, v0, a0, vt, lim):
        traj = self._ruckig(0.0, v0, a0, 0.0, vt, lim, velocity_interface=True)
        return traj.at_time(traj.duration)[0][0]

    def _exit_velocity(self, i, s0, v0, a0, lim) -> float:
        """Junction velocity to aim for: the nominal one × override, moved to what the remaining length allows."""
        chain = self.chain
        if i == len(chain.segments) - 1:
            return 0.0
        want = chain.boundary[i + 1] * self.override
        remaining = 0.999 * (chain.segments[i].path.S - s0)
        if self._change_distance(v0, a0, want, lim) <= remaining:
            return want
        v_nat = max(0.0, v0 + a0 * abs(a0) / (2.0 * lim.jerk))     # velocity once a0 is brought to 0
        if self._change_distance(v0, a0, v_nat, lim) > remaining:
            return v_nat
        lo, hi = (want, v_nat) if want < v_nat else (v_nat, want)
        for _ in range(40):                 # the feasible interval around v_nat, nearest end to `want`
            mid = 0.5 * (lo + hi)
            ok = self._change_distance(v0, a0, mid, lim) <= remaining
            if want < v_nat:
                lo, hi = (lo, mid) if ok else (mid, hi)
            else:
                lo, hi = (mid, hi) if ok else (lo, mid)
        return hi if want < v_nat else lo

    def _plan_segment(self, i, t0, s0, v0, a0):
        seg = self.chain.segments[i]
        lim = seg.limits.with_velocity(seg.limits.velocity * self.override)
        v_peak = v0 + max(a0, 0.0) ** 2 / (2.0 * lim.jerk)     # where the velocity goes once a0 is undone
        if v_peak > lim.velocity * (1 + 1e-12):
            # Ruckig's own brake (state beyond the limits) can undershoot the velocity below zero, i.e. back
            # along the path: slow down first with the velocity interface, which changes speed monotonically
            slow = self._ruckig(s0, v0, a0, 0.0, lim.velocity, lim, velocity_interface=True)
            s1 = slow.at_time(slow.duration)[0][0]
            vt = self._exit_velocity(i, s1, lim.velocity, 0.0, lim) if s1 < seg.path.S else None
            fits = vt is not None and s1 + velocity_change_distance(lim.velocity, vt, lim.acceleration,
                                                                    lim.jerk) <= 0.999 * seg.path.S
            if fits:
                self._pieces.append(_Piece(t0, slow, i, v_out=lim.velocity, last=self._is_last(i)))
                t0, s0, v0, a0 = t0 + slow.duration, s1, lim.velocity, 0.0
            else:
                lim = lim.with_velocity(v_peak * (1 + 1e-9))    # no room to slow down here: keep the speed
        vt = self._exit_velocity(i, s0, v0, a0, lim)
        traj = self._ruckig(s0, v0, a0, seg.path.S, vt, lim)
        lo, hi = traj.position_extrema[0].min, traj.position_extrema[0].max
        if lo < s0 - 1e-9 * max(1.0, seg.path.S) or hi > seg.path.S * (1 + 1e-9) + _EPS_S:
            raise RuntimeError(f"path profile leaves its segment ([{lo}, {hi}] outside [{s0}, {seg.path.S}])")
        self._pieces.append(_Piece(t0, traj, i, v_out=vt, last=self._is_last(i)))

    def _is_last(self, i: int) -> bool:
        return i == len(self.chain.segments) - 1

    # --- evaluation
    def _piece_at(self, t: float) -> _Piece:
        while True:
            last = self._pieces[-1]
            if t <= last.t1 or last.last:
                break
            self._plan_segment(last.index + 1, last.t1, 0.0, last.v_out, 0.0)
        for piece in reversed(self._pieces):
            if piece.t0 <= t:
                return piece
        return self._pieces[0]

    def sample(self, t: float) -> PathState:
        piece = self._piece_at(t)
        tau = min(max(t - piece.t0, 0.0), piece.duration)
        (p,), (v,), (a,) = piece.traj.at_time(tau)
        if piece.brake:
            u = p
            i, s = self.chain.locate(u)
            return PathState(i, s, v, a, u)
        return PathState(piece.index, p, v, a, self.chain.offsets[piece.index] + p)

    def finished(self, t: float) -> bool:
        piece = self._piece_at(t)
        return piece.last and t >= piece.t1

    @property
    def end_time(self):
        """End of the plan if it is complete (last segment or brake planned), else None."""
        last = self._pieces[-1]
        if last.last:
            return last.t1
        return None

    # --- online changes, always from the state at a time already commanded
    def _cut(self, t: float) -> PathState:
        state = self.sample(t)
        self._pieces = [p for p in self._pieces if p.t0 <= t]
        return state

    def set_override(self, k: float, t: float) -> None:
        """New speed override (0 < k ≤ 1), effective from the state at time t."""
        if not 0.0 < k <= 1.0:
            raise ValueError(f"override {k} outside (0, 1]")
        self.override = k
        if self.stopping or self.finished(t):
            return
        st = self._cut(t)
        self._plan_segment(st.index, t, st.s, st.sd, st.sdd)

    def stop(self, t: float) -> bool:
        """Brake along the path from the state at t. False if a brake does not fit yet (then the plan,
        which ends at rest at the chain end or slows into a blend, goes on; ask again next cycle)."""
        if self.stopping:
            return True
        if self.finished(t):
            self.stopping = True
            return True
        st = self.sample(t)
        lim = self.chain.segments[st.index].limits
        for seg in self.chain.segments[st.index + 1:]:
            lim = lim.min(seg.limits)
        traj = self._ruckig(st.u, st.sd, st.sdd, 0.0, 0.0, lim, velocity_interface=True)
        u_end = traj.at_time(traj.duration)[0][0]
        if u_end > self.chain.total:
            return False
        # crossing into a slower segment faster than it allows would break its Cartesian guarantee
        for k in range(st.index + 1, len(self.chain.segments)):
            u_k = self.chain.offsets[k]
            if u_k >= u_end:
                break
            t_k = traj.get_first_time_at_position(0, u_k)
            if t_k is not None and traj.at_time(t_k)[1][0] > self.chain.segments[k].limits.velocity:
                return False
        self._cut(t)
        self._pieces.append(_Piece(t, traj, st.index, brake=True))
        self.stopping = True
        return True
