"""SeamTracker: seam frames in, one (offset, velocity) correction per cycle out.

    tracker = SeamTracker(nominal, sensor_description, TrackerConfig(mode="queue"), cycle=1e-3)
    decoder = SeamFrameDecoder(sensor_description.node_id).listen(master)
    ...each cycle, before runner.step():
        correction = tracker.correction()               # None, or ((3,) m, (3,) m/s) in the world
        cmd = runner.step(correction)
        fb = master.cycle(...)
        tracker.observe(fb.t, tcp_estimate, cmd)        # the pose the controller believes the TCP had at fb.t
        tracker.add_frames(decoder.take())
        if tracker.stop_reason: runner.stop(tracker.stop_reason)

The pose history: each frame is placed in the world from the TCP pose at its capture time (the frames'
capture times are on the master's clock once ``sync_sensor_clock`` ran), interpolated in a short
history of the controller's pose estimates. Give it FK of the encoder angles corrected for the gears'
deflection (``q_enc − τ/k``, what the rig's FeedForward.link_estimate does): the sensor is bolted to the
real arm, so its frame must be placed where the arm is, not where it was told to be. The commanded pose
would add the servo lag to every world point; while a correction is moving the torch sideways that lag is
itself part of the correction, so it would come back round the loop as a seam shift.

Modes:
- ``queue``: frames → world points → the queue by path distance → filtered offset at the torch's next
  path distance, its slope × the path speed fed forward as velocity (seam_queue.py says how).
- ``naive``: the latest valid frame's offset at once (what a sensor straight under the torch would
  need); it is off by however much the seam changes over the look-ahead. For comparison.
- ``off``: no correction.
Every mode bounds the rate of the correction (``max_rate``, m/s, on the norm) and gates frames on quality.

Dropout: the queue bridges, holds and extrapolates up to ``bridge``; past that, with the arc on in a
Cartesian move, ``stop_reason`` is set (once) and the correction is held: the caller stops the runner.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

import robots

from .frames import SensorFrame
from .nominal import NominalPath
from .pose_history import PoseHistory
from .seam_queue import EXTRAPOLATE, FIT, LOST, QueueOptions, SeamQueue, TrackerError

RUN_IN_REACH = 0.2      # m: a seam starting this far ahead of the torch is the run-in's target
PROJECT_WINDOW = 0.015  # m: where a seen seam point is looked for along the nominal path, around torch + look-ahead

MODES = ("queue", "naive", "off")


@dataclass(frozen=True)
class TrackerConfig:
    mode: str = "queue"
    quality_min: float = 0.5          # frames below this quality (0..1) are not used
    max_rate: float = 5e-3            # m/s: bound on how fast the correction may change (norm)
    queue: QueueOptions = field(default_factory=QueueOptions)
    history: float = 1.0              # s of pose history (must exceed the sensor latency)
    clock_offset: float = 0.0         # s added to capture times (0 once the sensor clock is synchronised)

    def __post_init__(self):
        if self.mode not in MODES:
            raise TrackerError(f"tracking mode {self.mode!r}: expected one of {', '.join(MODES)}")
        if not 0.0 <= self.quality_min <= 1.0:
            raise TrackerError(f"quality_min {self.quality_min!r} outside 0..1")
        if not self.max_rate > 0:
            raise TrackerError(f"max_rate {self.max_rate!r} m/s must be > 0")
        if not self.history > 0:
            raise TrackerError(f"history {self.history!r} s must be > 0")


@dataclass
class TrackerStats:
    frames: int = 0                   # complete frames handed in
    measuring: int = 0                # of those, taken while the sensor measured
    valid: int = 0                    # valid and above the quality gate: queued
    low_quality: int = 0
    invalid: int = 0
    no_pose: int = 0                  # capture time outside the pose history (clock not synchronised?)
    rate_limited: int = 0             # cycles in which the rate bound held the correction back
    kinds: dict = field(default_factory=dict)   # estimate kind -> cycles (queue mode, arc on)


@dataclass(frozen=True)
class TraceRow:
    t: float                          # s, time of the command the correction went into (master clock)
    d: float                          # m, the torch's path distance it was computed for
    kind: str
    offset: np.ndarray                # (3,) m, the correction given
    velocity: np.ndarray


class SeamTracker:
    """The tracker's state; the nominal path and the sensor description are its constant model."""

    def __init__(self, nominal: NominalPath, sensor, config: TrackerConfig | None = None, *, cycle: float = 1e-3,
                 tool: robots.Pose | None = None, keep_trace: bool = False):
        self.nominal = nominal
        self.sensor = sensor
        self.config = config or TrackerConfig()
        if not cycle > 0:
            raise TrackerError(f"cycle {cycle!r} s must be > 0")
        self.cycle = float(cycle)
        self.tool = nominal.tool if tool is None else tool
        self._tcp_to_meas = sensor.tcp_to_measuring(self.tool)
        self._ahead = float(np.linalg.norm(self._tcp_to_meas.p))
        if self.config.history <= sensor.latency + 2 * self.cycle:
            raise TrackerError(f"pose history {self.config.history:g} s is shorter than the sensor latency "
                               f"{sensor.latency:g} s: frames could not be placed")
        self.history = PoseHistory(self.config.history, self.cycle)
        self.queue = SeamQueue(self.config.queue)
        self.stats = TrackerStats()
        self.keep_trace = keep_trace
        self.trace: list[TraceRow] = []       # every cycle's row, if keep_trace (tests, plots of short runs)
        self._last: tuple | None = None       # the fields of ``last`` (made into a TraceRow when asked)
        self.stop_reason: str | None = None
        self._d_last = math.nan
        self._d_prev = math.nan
        self._t_last = math.nan
        self._c = np.zeros(3)
        self._tracked = False
        self._arc = False
        self._naive = None
        self._d_shift = 0.0        # nominal path distance − the runner's path distance (see observe)
        self._move = None

    # ---- inputs -------------------------------------------------------------------------------------------
    def observe(self, t: float, pose: robots.Pose, cmd) -> None:
        """After a cycle: the controller's estimate of the TCP pose at time t (master clock), and the
        command that cycle carried (its path distance and the correction the runner applied): ``sent`` and
        ``measured`` in one call, for a loop that has the cycle's feedback before it computes the next command."""
        self.sent(t, cmd)
        self.measured(t, pose)

    def sent(self, t: float, cmd) -> None:
        """The command that went out with the SYNC at time t: what the next ``correction`` continues from. A loop
        that computes the next command while the drives step this one gives it here, before ``correction``,
        and the cycle's pose (``measured``) once the feedback is in."""
        # The runner counts path distance along what it commands: a correction carried into the moves after a
        # seam (the retract starts from the corrected pose) makes its count differ from the nominal path's.
        # Each Cartesian move re-anchors the count on the nominal path once, where it starts.
        if cmd.move != self._move:
            self._move = cmd.move
            if cmd.kind in ("MOVL", "MOVC"):
                nominal_p = np.asarray(cmd.pose.p) - np.asarray(cmd.correction)
                d_raw = float(cmd.path_distance)
                self._d_shift = self.nominal.project(nominal_p, near=d_raw + self._d_shift) - d_raw
        d = float(cmd.path_distance) + self._d_shift
        self._d_prev, self._d_last, self._t_last = self._d_last, d, t
        self._c = np.array(cmd.correction, dtype=float)
        self._tracked = bool(cmd.arc_on) and cmd.kind in ("MOVL", "MOVC") and not cmd.done
        # corrections are computed where the runner applies them: arc-on moves and the run-in to them
        self._arc = (bool(cmd.arc_on) or bool(getattr(cmd, "tracked", False))) and not cmd.done

    def measured(self, t: float, pose: robots.Pose) -> None:
        """The TCP pose estimate at time t, the time of the last ``sent`` command (its path distance goes with it)."""
        d = self._d_last
        self.history.add(t, pose, d)
        self.queue.prune(d - (self.config.queue.window + self.config.queue.bridge + 0.01))

    def add_frames(self, frames) -> None:
        for f in frames:
            self.add_frame(f)

    def add_frame(self, f: SensorFrame) -> None:
        st = self.stats
        st.frames += 1
        if not f.measuring:
            return
        st.measuring += 1
        if not f.valid:
            st.invalid += 1
            return
        if f.quality < self.config.quality_min:
            st.low_quality += 1
            return
        at = self.history.at(f.t_capture + self.config.clock_offset)
        if at is None:
            st.no_pose += 1
            return
        pose, d_torch = at
        meas = pose * self._tcp_to_meas
        w = meas.apply(np.array([0.0, f.lateral, f.height]))
        near = d_torch + self._ahead
        # the seam ends where the arc-on stretch does: what the sensor sees past it is not on the next move
        span = self.nominal.arc_span(near, self._ahead + self.config.queue.bridge)
        # d_torch + look-ahead is within millimetres of where the seam point lies along the path (a 40 mm chord
        # of a 40 mm arc is 41.9 mm of it): search ±PROJECT_WINDOW there, not the whole neighbourhood
        d = self.nominal.project(w, near=near, window=PROJECT_WINDOW, span=span)
        offset = w - self._nominal_point(d, span)
        st.valid += 1
        self.queue.add(d, offset)
        self._naive = offset

    def _nominal_point(self, d: float, span) -> np.ndarray:
        """The nominal point at d, on the straight extension of the arc-on stretch beyond its ends."""
        if span is not None and (d < span[0] or d > span[1]):
            end = span[0] if d < span[0] else span[1]
            inside = end + (1e-4 if d < span[0] else -1e-4)
            t = self.nominal.point(end) - self.nominal.point(inside)
            t /= math.sqrt(t.dot(t))                             # np.linalg.norm(t), without its checks
            return self.nominal.point(end) + t * abs(d - end)
        return self.nominal.point(d)

    # ---- output -------------------------------------------------------------------------------------------
    def correction(self):
        """The correction for the next command: None (mode off, or before the first observe), else
        (offset (3,) m, velocity (3,) m/s) in the world."""
        if self.config.mode == "off" or math.isnan(self._d_last):
            return None
        d_prev = self._d_prev if not math.isnan(self._d_prev) else self._d_last
        speed = max(self._d_last - d_prev, 0.0) / self.cycle
        d_next = self._d_last + speed * self.cycle
        kind = "naive"
        if not self._arc:
            # the runner applies corrections only with the arc on: hold what it has, spend nothing
            c, v = self._c.copy(), np.zeros(3)
            kind = "idle"
        elif self.config.mode == "naive":
            target = self._c if self._naive is None else self._naive
            ff = np.zeros(3)
        else:
            run_in = not self._tracked and self._run_in_target(d_next)
            est = self.queue.estimate(run_in if run_in else d_next)
            kind = est.kind
            if run_in and kind != LOST:
                # run-in to a seam: aim at the seam's start, where the arc will strike, not at the path
                # under the torch (the plate before the seam): the torch arrives on the seam, standing still
                target, ff = est.offset, np.zeros(3)
            if self._tracked:
                self.stats.kinds[kind] = self.stats.kinds.get(kind, 0) + 1
            if kind == LOST:
                if self._tracked and self.stop_reason is None:
                    self.stop_reason = self._lost_reason(d_next, est)
                target, ff = self._c, np.zeros(3)
            elif not run_in:
                target, ff = est.offset, est.slope * speed
        if kind != "idle":
            c, v = self._bounded(target, ff)
        row = (self._t_last + self.cycle, d_next, kind, c, v)
        if self.keep_trace:
            row = TraceRow(*row)
            self.trace.append(row)
        self._last = row
        return c, v

    @property
    def last(self) -> TraceRow | None:
        """The row of the last correction (None before the first)."""
        row = self._last
        if row is None or isinstance(row, TraceRow):
            return row
        self._last = row = TraceRow(*row)
        return row

    def _run_in_target(self, d: float) -> float | None:
        """During the run-in (the runner applies corrections, the arc is not on yet): the start of the
        seam ahead, or None if none is within reach."""
        span = self.nominal.arc_span(d, margin=RUN_IN_REACH)
        if span is None or d >= span[0]:
            return None
        return span[0]

    def _bounded(self, target: np.ndarray, ff: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The offset moves towards the target by at most max_rate × cycle; the velocity fed forward is
        the seam's (bounded the same way), never the catch-up step: a step turned into a velocity would
        become an acceleration spike in the drives' feed-forward."""
        lim = self.config.max_rate
        # |x| as np.linalg.norm computes it for a vector (sqrt of x·x), without its per-call checks
        nf = math.sqrt(ff.dot(ff))
        if nf > lim:
            ff = ff * (lim / nf)
        step = target - self._c
        n = math.sqrt(step.dot(step))
        if n > lim * self.cycle:
            if self._tracked:
                self.stats.rate_limited += 1
            return self._c + step * (lim * self.cycle / n), ff
        return target.copy(), ff

    def _lost_reason(self, d: float, est) -> str:
        b = self.config.queue.bridge
        if math.isnan(est.last):
            return (f"seam lost: no valid seam frame for the torch at {d * 1e3:.1f} mm of the path "
                    f"(the sensor saw nothing within {self.config.queue.lead_in * 1e3:g} mm ahead)")
        return (f"seam lost: no valid seam frame from {est.last * 1e3:.1f} mm of the path on; the torch at "
                f"{d * 1e3:.1f} mm is past the {b * 1e3:g} mm the tracker bridges")

    @property
    def tracking_quality(self) -> dict:
        """Share of tracked cycles per estimate kind (fit, bridge, extrapolate, lead-in, lost)."""
        total = sum(self.stats.kinds.values())
        return {k: v / total for k, v in self.stats.kinds.items()} if total else {}


__all__ = ["FIT", "EXTRAPOLATE", "LOST", "MODES", "SeamTracker", "TrackerConfig", "TrackerError", "TrackerStats",
           "TraceRow"]
