"""The per-cycle runner: a program becomes one joint command per control cycle.

    runner = MotionRunner(robot, program, cycle=1e-3)
    runner.start(q_actual)
    while True:
        cmd = runner.step(correction)          # t, q, qd, qdd, pose, twist, move, s, arc_on, done ...
        ...send cmd.q (CSP), cmd.qd / cmd.qdd as feed-forward...
        if cmd.done: break

Each cycle the runner samples the current plan, adds the seam-tracking correction where it applies,
solves IK seeded with the previous command, and checks the joint limits and the joint speed implied by
(q − q_prev)/Δt. Nothing in the loop raises: an IK failure or a violated limit turns into a controlled
stop (brake along the path, or in joint space where the path cannot be held), then `done` with a reason.

Moves are planned when they start, from the last command (so a move starts where the robot is): a
move that receives corrections (arc on) starts where the previous nominal path ended and keeps the
correction; any other move starts from the commanded pose, which takes a correction left over into its
straight line to the target. Planning samples the path with IK (~0.03 ms a sample); by default it is
done within the cycle a move starts in, RunnerOptions(plan_steps_per_cycle=N) spreads it over cycles
while the robot waits at rest (segment "planning") for a bounded step() in real time.

correction (tracking): (offset (3,) m, velocity (3,) m/s) in the world, applied during MOVL/MOVC with
the arc on, and during the run-in (the Cartesian move right before an ARC_ON: the torch aligns on the seam
its sensor has already seen before the arc strikes); ignored otherwise (CycleCommand.tracked says which).
The velocity is fed forward. Tracking should bring its velocity to zero by the end of a seam: the offset
is held across the following moves of the seam.

Phase mode (RunnerOptions(sync="phase")) applies to MOVL only; MOVC and blends stay on the path profile.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from operator import add
from typing import Optional

import numpy as np
import ruckig

import robots

from . import so3
from .cartesian_plan import ChainMove, ChainRefused, plan_chain_steps
from .joint_motion import JointMotion, brake_joints
from .limits import PathLimits
from .path_profile import PathMotion
from .phase_sync import PhaseCheck, PhaseMotion, phase_limits
from .program import (
    ArcOff, ArcOn, CARTESIAN_MOVES, Dwell, MovJ, MovL, Program, ProgramError, SpeedOverride, ToolChange,
    WeldSchedule,
)
from .time_scaling import ScanOptions
from .time_scaling import format_s as _fmt_s

SYNC_MODES = ("path", "phase")
PHASE_LIMITS = ("box", "scaled")
_ZERO3 = np.zeros(3)
_ZERO3.flags.writeable = False
_F64 = np.dtype(np.float64)


def _vec3(x) -> list[float]:
    """Three floats from a 3-vector (array or sequence; (1, 3) and (3, 1) shapes too); ValueError or TypeError
    for anything else. A float64 array of shape (3,) is read directly, the common case each cycle."""
    if type(x) is np.ndarray and x.shape == (3,) and x.dtype is _F64:
        return x.tolist()
    return np.array(x, dtype=float).reshape(3).tolist()


class _InverseSolver:
    """J⁻¹ once, then products: the stand-in for eigenpy's LU where eigenpy is missing (np.linalg.inv raises
    LinAlgError on an exactly singular J)."""

    def __init__(self, J):
        self._inv = np.linalg.inv(J)

    def solve(self, b):
        return self._inv @ b


try:    # pinocchio's Eigen bindings, installed with pin (through coal): one LU, two solves, ~1/3 of inv's cost
    from eigenpy import PartialPivLU as _JacobianSolver
except ImportError:                                     # pragma: no cover - depends on the installation
    _JacobianSolver = _InverseSolver


@dataclass(frozen=True)
class RunnerOptions:
    sync: str = "path"              # "path": 1-DoF profile along the path; "phase": the study's 6-DoF Phase sync
    phase_limits: str = "box"       # phase mode: "box" (x, y, z each get the linear limits, as in the study)
                                    # or "scaled" (spread over x, y, z by the direction cosines)
    scan: ScanOptions = ScanOptions()
    speed_tolerance: float = 1e-6   # relative slack of the per-cycle joint speed check (rounding only)
    accel_check: Optional[float] = None   # also stop when the joint acceleration the commands imply,
                                    # (q − 2·q₁ + q₂)/Δt², exceeds this multiple of the joint limits (off: None;
                                    # the plan keeps within the limits, only corrections can push beyond)
    correction_share: float = 0.25  # share of the linear limits a correction may use while it is brought to rest
    plan_steps_per_cycle: Optional[int] = None   # IK samples of move planning per cycle; None: plan in one
                                    # step. Real time: bound it (a sample costs ~0.03 ms), the robot waits at
                                    # rest while the next move is planned

    def __post_init__(self):
        if self.sync not in SYNC_MODES:
            raise ValueError(f"sync mode {self.sync!r}: expected one of {', '.join(SYNC_MODES)}")
        if self.phase_limits not in PHASE_LIMITS:
            raise ValueError(f"phase_limits {self.phase_limits!r}: expected one of {', '.join(PHASE_LIMITS)}")


@dataclass(frozen=True, eq=False)
class CycleCommand:
    t: float                    # s since start()
    q: np.ndarray               # joint position command (rad)
    qd: np.ndarray              # velocity feed-forward (rad/s)
    qdd: np.ndarray             # acceleration feed-forward (rad/s²)
    pose: robots.Pose           # commanded TCP (world = robot base frame), correction included
    twist: np.ndarray           # [v (m/s); ω (rad/s)] of the commanded TCP, world axes
    move: Optional[int]         # index into program.instructions of the current move/dwell, None when idle
    kind: str                   # "MOVJ", "MOVL", "MOVC", "DWELL" or "" (idle, done)
    line: Optional[int]         # program line of that instruction
    segment: str                # "line", "arc", "blend", "joint", "planning" (at rest), "" (dwell, idle)
    s: float                    # m along the current MOVL/MOVC (its own length); nan otherwise
    path_distance: float        # m of nominal path travelled since start() by Cartesian moves
    arc_on: bool
    schedule: Optional[WeldSchedule]
    correction: np.ndarray      # (3,) m, the seam correction in this command (zero where none applies)
    tracked: bool               # a correction applies in this cycle: an arc-on MOVL/MOVC, or the run-in to it
    stopping: bool              # a controlled stop is in progress
    done: bool
    stop_reason: Optional[str]  # why the program did not finish (None if it did, or is still running)

    @classmethod
    def _fast(cls, **fields) -> "CycleCommand":
        # once per cycle: a frozen dataclass's __init__ pays an object.__setattr__ per field (~2 µs for 19);
        # the runner always passes every field, so they go straight into the instance dict
        self = object.__new__(cls)
        self.__dict__.update(fields)
        return self


@dataclass(frozen=True)
class MotionEvent:
    t: float
    line: Optional[int]
    text: str


@dataclass
class MoveRecord:
    """One executed move, for reports: times, poses, length and what bounded its speed."""
    index: int
    kind: str
    line: int
    t_start: float
    start: robots.Pose
    t_end: float = math.nan
    end: Optional[robots.Pose] = None
    length: float = 0.0          # m (Cartesian moves), 0 for MOVJ
    angle: float = 0.0           # rad of TCP rotation
    binding: str = ""            # what set the path speed limit
    velocity: float = math.nan   # planned path velocity limit
    sync: str = ""               # "path", "phase", "joint"
    phase_checks: list = field(default_factory=list)
    max_line_deviation: float = 0.0   # m, largest distance of the nominal command from the move's line (MOVL)

    @property
    def duration(self) -> float:
        return self.t_end - self.t_start


class _Sample:
    """Cartesian sample of a plan at one time: p, v, w, a, alpha as lists of 3 floats (the cycle's arithmetic
    is cheaper on floats than on numpy 3-vectors), R a fresh (3, 3) array the command's pose may keep."""
    __slots__ = ("p", "R", "v", "w", "a", "alpha", "slot", "s", "segment", "u")

    def __init__(self, p, R, v, w, a, alpha, slot, s, segment, u):
        self.p, self.R, self.v, self.w, self.a, self.alpha = p, R, v, w, a, alpha
        self.slot, self.s, self.segment, self.u = slot, s, segment, u


class _Exec:
    """What the runner asks of a move's execution, handed to its motion (path, phase or joint profile)."""

    def finished(self, t):
        return self.motion.finished(t)

    def stop(self, t):
        return self.motion.stop(t)

    def set_override(self, k, t):
        return self.motion.set_override(k, t)


class _PathExec(_Exec):
    """A chain of MOVL/MOVC (blended) on the 1-DoF path profile."""
    cartesian = True

    def __init__(self, plan, moves, t0, override):
        self.plan = plan
        self.moves = moves            # ChainMove per slot
        self.motion = PathMotion(plan.chain, t0, override)

    def sample(self, t):
        st = self.motion.sample(t)
        seg = self.plan.chain.segments[st.index]
        p, R, v, w, a, alpha = seg.path.state(st.s, st.sd, st.sdd)
        slot, s_move = seg.move_position(st.s)
        return _Sample(p, R, v, w, a, alpha, slot, s_move, seg.path.kind, st.u)


class _PhaseExec(_Exec):
    """One MOVL on the study's 6-DoF phase-synchronised Ruckig."""
    cartesian = True

    def __init__(self, move, p0, R0, v, a, j, t0, override):
        self.moves = [move]
        self.motion = PhaseMotion(p0, R0, move.p, move.R, v, a, j, t0, override)
        self.p0 = np.asarray(p0, float)
        self.length = float(np.linalg.norm(move.p - self.p0))

    def sample(self, t):
        p, R, v, w, a, alpha = self.motion.sample(t)
        u = float(np.linalg.norm(p - self.p0))
        return _Sample(p.tolist(), R, v.tolist(), w.tolist(), a.tolist(), alpha.tolist(), 0, u, "line", u)


class _JointExec(_Exec):
    cartesian = False
    segment = "joint"

    def __init__(self, motion):
        self.motion = motion

    def sample(self, t):
        return self.motion.sample(t)


class _Planning:
    """A chain of Cartesian moves being planned (the robot waits at rest meanwhile)."""

    def __init__(self, moves, p0, R0, tracked, phase):
        self.moves, self.p0, self.R0, self.tracked, self.phase = moves, p0, R0, tracked, phase
        self.gen = None


class _DwellExec:
    cartesian = False
    segment = ""

    def __init__(self, t_end):
        self.t_end = t_end

    def finished(self, t):
        return t >= self.t_end - 1e-12


class MotionRunner:
    """Runs a Program on a robot, one CycleCommand per step()."""

    def __init__(self, robot, program: Program, cycle: float, options: RunnerOptions | None = None):
        if isinstance(robot, str):
            robot = robots.load(robot)
        if not (cycle > 0 and math.isfinite(cycle)):
            raise ValueError(f"cycle {cycle!r} s must be a positive number")
        self.robot = robot
        self.program = program
        self.cycle = float(cycle)
        self.options = options or RunnerOptions()
        self._check_program()
        # one model per tool, built once: the tool changes where IK puts the flange
        self._kins = {None: robot.kinematics()}
        for name, tool in program.tools.items():
            self._kins[name] = robot.with_tool(robots.Pose(tool.frame.p, tool.frame.R)).kinematics()
        self.events: list[MotionEvent] = []
        self.moves: list[MoveRecord] = []
        self._started = False
        # per joint (q_min, q_max, v_max, a_max) as floats: the per-cycle checks are scalar loops
        self._limits = tuple(zip(robot.q_min.tolist(), robot.q_max.tolist(), robot.v_max.tolist(),
                                 robot.a_max.tolist()))

    # --- validation against the robot -------------------------------------------------------------------
    def _check_program(self):
        prog, robot = self.program, self.robot
        if prog.robot != robot.name:
            raise ProgramError(f"{prog.source}: the program is written for robot '{prog.robot}', "
                               f"not '{robot.name}'")
        for ins in prog.instructions:
            if isinstance(ins, MovJ) and ins.joints is not None:
                if len(ins.joints) != robot.n:
                    raise prog.error(ins, f"{len(ins.joints)} joints given, robot {robot.name} has {robot.n}")
                for j, q in enumerate(ins.joints):
                    if not robot.q_min[j] - 1e-9 <= q <= robot.q_max[j] + 1e-9:
                        raise prog.error(ins, f"J{j + 1} = {math.degrees(q):.1f}° is outside its range "
                                              f"{math.degrees(robot.q_min[j]):.1f}°..{math.degrees(robot.q_max[j]):.1f}°")

    # --- public control ---------------------------------------------------------------------------------
    def start(self, q_actual) -> None:
        q = np.array(q_actual, dtype=float).reshape(-1)
        if q.shape != (self.robot.n,) or not np.all(np.isfinite(q)):
            raise ValueError(f"start: q_actual must be {self.robot.n} finite joint angles (rad), got {q_actual!r}")
        if not self.robot.within_limits(q):
            raise ValueError(f"start: q_actual {np.round(np.degrees(q), 2).tolist()}° is outside the joint limits")
        self._started = True
        self._k = 0
        self._q = q
        self._q_hist = (q, q)        # the two commands before the last, for the state a brake starts from
        self._qd = np.zeros(self.robot.n)
        self._qdd = np.zeros(self.robot.n)
        self._tool = self.program.tool.name if self.program.tool is not None else None
        self._kin = self._kins[self._tool]
        self._set_pose(self._kin.fk(q))
        self._twist = np.zeros(6)
        self._nominal = (self._p.copy(), self._R.copy())
        self._c = [0.0] * 3          # the correction (m) and its velocity (m/s) in the last command, as floats
        self._cd = [0.0] * 3
        self._pc = 0
        self._speed = 1.0
        self._override = 1.0
        self._override_pending = None
        self._arc: Optional[WeldSchedule] = None
        self._exec = None
        self._slot = None
        self._record: Optional[MoveRecord] = None
        self._stop_request: Optional[str] = None
        self._stopping = False
        self._tracked = False
        self._joint_brake = None
        self._corr_brake = None
        self._pending_path_stop = False
        self._planning: Optional[_Planning] = None
        self._line_ref = None
        self._reason: Optional[str] = None
        self._done = False
        self._distance = 0.0
        self._u_prev = 0.0
        self.events = []
        self.moves = []

    def stop(self, reason: str) -> None:
        """Ask for a controlled stop (e.g. a drive fault); the program does not continue after it."""
        if self._started and not self._done and self._stop_request is None:
            self._stop_request = str(reason)

    def set_override(self, fraction: float) -> None:
        """Speed override in (0, 1], applied from the next cycle to the current move and all that follow."""
        if not 0.0 < fraction <= 1.0:
            raise ValueError(f"override {fraction!r} outside (0, 1]")
        self._override_pending = float(fraction)

    @property
    def done(self) -> bool:
        return self._started and self._done

    @property
    def t(self) -> float:
        return self._k * self.cycle

    # --- the cycle --------------------------------------------------------------------------------------
    def step(self, correction=None) -> CycleCommand:
        """Advance one cycle. correction: None or (offset (3,) m, velocity (3,) m/s) in the world frame."""
        if not self._started:
            raise RuntimeError("MotionRunner.step() before start()")
        t_prev = self._k * self.cycle
        self._k += 1
        t = self._k * self.cycle
        if self._done:
            return self._hold(t)
        try:
            return self._cycle(t_prev, t, correction)
        except Exception as e:       # the loop must not die: whatever went wrong becomes a stop
            reason = f"internal error in the motion runner: {type(e).__name__}: {e}"
            try:
                if self._joint_brake is None:
                    return self._start_joint_brake(t_prev, t, reason)
            except Exception:
                pass
            return self._emergency(t, reason)

    def _cycle(self, t_prev, t, correction):
        self._tracked = False               # set by a Cartesian cycle that applies a correction
        if self._planning is None and (self._exec is None or (not self._stopping and self._exec.finished(t_prev))):
            if self._exec is not None:
                self._finish_exec(t_prev)
            if self._stop_request is not None and not self._stopping:
                return self._finish(t, self._stop_request)
            self._next(t_prev)
            if self._done:
                return self._hold(t)
        if self._planning is not None:
            if self._stop_request is not None:
                self._planning = None
                return self._finish(t, self._stop_request)
            if not self._continue_planning(t_prev):
                return self._emit_hold(t, "planning")
            if self._done:
                return self._hold(t)
        if self._override_pending is not None:
            k, self._override_pending = self._override_pending, None
            self._override = k
            if self._exec is not None and not self._stopping and not isinstance(self._exec, _DwellExec):
                result = self._exec.set_override(k, t_prev)
                if result is False:
                    self._event(t_prev, "override not applied to this MOVJ: the re-plan would pass a joint limit")
                elif isinstance(result, PhaseCheck):
                    self._phase_checked(t_prev, result)
        if self._stop_request is not None and not self._stopping:
            self._begin_stop(t_prev, self._stop_request)
        if self._joint_brake is not None:
            return self._joint_brake_cycle(t)
        if isinstance(self._exec, _DwellExec):
            if self._stopping:
                return self._finish(t, self._reason)
            return self._emit_hold(t, "")
        if self._exec.cartesian:
            return self._cartesian_cycle(t_prev, t, correction)
        return self._joint_cycle(t_prev, t)

    # --- program pointer --------------------------------------------------------------------------------
    def _next(self, t0):
        """Run zero-time instructions and start the next move or dwell (at time t0, the last command)."""
        ins_list = self.program.instructions
        while self._pc < len(ins_list):
            ins = ins_list[self._pc]
            if isinstance(ins, ArcOn):
                self._arc = ins.schedule
                self._pc += 1
            elif isinstance(ins, ArcOff):
                self._arc = None
                self._pc += 1
            elif isinstance(ins, SpeedOverride):
                self._speed = ins.fraction
                self._pc += 1
            elif isinstance(ins, ToolChange):
                self._tool = ins.tool.name
                self._kin = self._kins[self._tool]
                self._set_pose(self._kin.fk(self._q))
                self._nominal = (self._p.copy(), self._R.copy())
                self._pc += 1
            elif isinstance(ins, Dwell):
                self._exec = _DwellExec(t0 + ins.duration)
                self._slot = self._pc
                self._open_record(self._pc, t0)
                self._pc += 1
                return
            elif isinstance(ins, MovJ):
                if self._start_movj(ins, self._pc, t0):
                    self._pc += 1
                return
            else:
                if self._start_cartesian(t0):
                    return
                self._pc += 1      # nothing to do: already at the target
        self._finish(t0, None)

    def _joint_limits_for(self, ins: MovJ):
        frac = (ins.speed if ins.speed is not None else self.program.defaults.joint_speed) * self._speed
        return self.robot.v_max * frac

    def _start_movj(self, ins: MovJ, index: int, t0, target_q=None) -> bool:
        if target_q is None:
            if ins.joints is not None:
                target_q = np.asarray(ins.joints, float)
            else:
                try:
                    target_q = self._kin.ik(robots.Pose(ins.pose.p, ins.pose.R), self._q)
                except robots.IKError as e:
                    self._finish(t0, f"MOVJ line {ins.line}: target unreachable: {e}")
                    return False
        self._fold_correction()
        motion = JointMotion(self._q, target_q, self._joint_limits_for(ins), self.robot.a_max, self.robot.j_max,
                             t0, self._override, self.robot.q_min, self.robot.q_max)
        self._exec = _JointExec(motion)
        self._slot = index
        rec = self._open_record(index, t0)
        rec.sync = "joint"
        return True

    def _start_cartesian(self, t0) -> bool:
        """Begin planning the chain of Cartesian moves at the program pointer (the robot is at rest);
        False for a MOVL to where the TCP already is."""
        prog = self.program
        ins_list = prog.instructions
        first = self._pc
        indices = [first]
        while (isinstance(ins_list[indices[-1]], MovL) and ins_list[indices[-1]].zone > 0
               and indices[-1] + 1 < len(ins_list) and isinstance(ins_list[indices[-1] + 1], MovL)):
            indices.append(indices[-1] + 1)
        tracked = self._arc is not None
        if tracked:
            p0, R0 = self._nominal
        else:
            p0, R0 = self._p.copy(), self._R.copy()
            self._fold_correction()
        head = ins_list[first]
        if isinstance(head, MovL) and np.linalg.norm(head.pose.p - p0) < 1e-9 and \
                so3.angle_between(R0, head.pose.R) < 1e-9:
            self._event(t0, f"MOVL line {head.line}: already at its target", head.line)
            return False
        moves = [ChainMove(i, ins_list[i], np.asarray(ins_list[i].pose.p, float), np.asarray(ins_list[i].pose.R, float),
                           ins_list[i].speed * self._speed) for i in indices]
        phase = self.options.sync == "phase" and isinstance(ins_list[first], MovL)
        if phase and len(moves) > 1:
            self._event(t0, f"zone of line {ins_list[first].line} not used: phase mode does not blend",
                        ins_list[first].line)
            moves = moves[:1]
        self._slot = first
        self._planning = _Planning(moves, p0, R0, tracked, phase)
        self._planning.gen = self._plan_steps(self._planning)
        return True

    def _plan_steps(self, pl):
        return plan_chain_steps(pl.moves, pl.p0, pl.R0, self._q, self._kin, self.robot,
                                self.program.defaults.cartesian, self.options.scan)

    def _continue_planning(self, t0) -> bool:
        """Advance the plan by up to options.plan_steps_per_cycle IK samples; True once it is settled
        (motion installed, move converted, or program refused)."""
        pl = self._planning
        budget = self.options.plan_steps_per_cycle
        n = 0
        while True:
            try:
                next(pl.gen)
            except StopIteration as done:
                self._planning = None
                self._install_chain(done.value, pl, t0)
                return True
            except ChainRefused as e:
                if self._chain_refused(e, pl, t0):
                    pl.gen = self._plan_steps(pl)      # re-plan a shorter chain
                    continue
                self._planning = None
                return True
            n += 1
            if budget is not None and n >= budget:
                return False

    def _chain_refused(self, e: ChainRefused, pl, t0) -> bool:
        """Handle a refused chain; True if a shorter chain is to be planned instead."""
        prog = self.program
        ins = pl.moves[e.position].instruction
        if e.position > 0:
            prev = pl.moves[e.position - 1].instruction
            self._event(t0, f"zone of line {prev.line} not used: {ins.kind} line {ins.line}: {e}", prev.line)
            pl.moves = pl.moves[:e.position]
            return True
        policy = ins.on_singularity or prog.defaults.on_singularity
        if e.singular and policy == "movj":
            if pl.tracked:
                self._finish(t0, f"{ins.kind} line {ins.line}: {e}; on_singularity: movj is not possible "
                                 "with the arc on")
                return False
            try:
                q_target = self._kin.ik(robots.Pose(ins.pose.p, ins.pose.R), self._q)
            except robots.IKError as err:
                self._finish(t0, f"{ins.kind} line {ins.line}: target unreachable: {err}")
                return False
            self._event(t0, f"{ins.kind} line {ins.line} runs as MOVJ: {e}", ins.line)
            self._start_movj(MovJ(line=ins.line), pl.moves[0].index, t0, target_q=q_target)
            self._record.sync = "joint (on_singularity)"
            self._pc = pl.moves[0].index + 1
            return False
        self._finish(t0, f"{ins.kind} line {ins.line}: {e}")
        return False

    def _install_chain(self, plan, pl, t0):
        cart = self.program.defaults.cartesian
        moves, p0, R0 = pl.moves, pl.p0, pl.R0
        for text in plan.notices:
            self._event(t0, text)
        self._plan = plan
        self._chain_moves = moves
        if pl.phase:
            mv = moves[0]
            lim = plan.chain.segments[0].limits
            if plan.moves[0].path.unit != "m":
                # a rotation-driven line has path limits per radian: x, y, z get the linear limits instead
                lim = PathLimits(mv.speed, cart.linear.acceleration, cart.linear.jerk)
            v, a, j = phase_limits(p0, mv.p, lim, cart.angular, self.options.phase_limits)
            self._exec = _PhaseExec(mv, p0, R0, v, a, j, t0, self._override)
        else:
            self._exec = _PathExec(plan, moves, t0, self._override)
        self._slot = None
        self._u_prev = 0.0
        self._pc = moves[-1].index + 1
        self._open_slot(0, t0)
        if pl.phase:
            self._phase_checked(t0, self._exec.motion.checks[0])

    def _phase_checked(self, t, check: PhaseCheck):
        if self._record is not None:
            self._record.phase_checks.append(check)
        if not check.phase:
            self._event(t, check.describe(self._what()))

    def _open_slot(self, slot, t):
        mv = self._chain_moves[slot]
        self._slot = mv.index
        rec = self._open_record(mv.index, t)
        mp = self._plan.moves[slot]
        rec.length, rec.angle, rec.binding, rec.velocity = mp.length, mp.angle, mp.binding, mp.velocity
        rec.sync = "phase" if isinstance(self._exec, _PhaseExec) else "path"
        self._line_ref = None
        if isinstance(mv.instruction, MovL):
            a = [float(x) for x in mp.path.p0]
            d = [float(x) for x in mp.path.p1 - mp.path.p0]
            self._line_ref = (a, d, d[0] * d[0] + d[1] * d[1] + d[2] * d[2])

    def _open_record(self, index, t) -> MoveRecord:
        if self._record is not None:
            self._close_record(t)
        ins = self.program.instructions[index]
        self._record = MoveRecord(index=index, kind=ins.kind, line=ins.line, t_start=t,
                                  start=self._pose)
        return self._record

    def _close_record(self, t):
        rec = self._record
        if rec is None:
            return
        rec.t_end = t
        rec.end = self._pose
        self.moves.append(rec)
        self._record = None

    def _finish_exec(self, t):
        ex = self._exec
        if isinstance(ex, (_PathExec, _PhaseExec)):
            last = ex.moves[-1]
            self._nominal = (np.asarray(last.p, float), np.asarray(last.R, float))
        elif isinstance(ex, _JointExec):
            pose = self._kin.fk(ex.motion.q1)
            self._nominal = (np.array(pose.p), np.array(pose.R))
        self._close_record(t)
        self._exec = None

    def _fold_correction(self):
        self._c = [0.0] * 3
        self._cd = [0.0] * 3

    # --- Cartesian cycle --------------------------------------------------------------------------------
    def _what(self) -> str:
        ins = self.program.instructions[self._slot] if self._slot is not None else None
        return f"{ins.kind} line {ins.line}" if ins is not None else "motion"

    def _cartesian_cycle(self, t_prev, t, correction):
        ex = self._exec
        sm = ex.sample(t)
        slot_index = ex.moves[sm.slot].index
        if slot_index != self._slot and not self._stopping:
            self._open_slot(sm.slot, t_prev)
        ins = self.program.instructions[self._slot]
        tracked = isinstance(ins, CARTESIAN_MOVES) and (self._arc is not None or self._run_in(self._slot))
        self._tracked = tracked
        c, cd = self._c, self._cd
        applied = False
        if self._corr_brake is not None:
            c, cd = self._corr_brake_at(t)
        elif tracked and correction is not None and not self._stopping:
            try:
                c, cd = _vec3(correction[0]), _vec3(correction[1])
                applied = True
            except (TypeError, ValueError, IndexError):
                return self._begin_failure(t_prev, t, f"{self._what()}: malformed correction {correction!r}")
            if not all(map(math.isfinite, c + cd)):
                return self._begin_failure(t_prev, t, f"{self._what()}: non-finite correction")
        if any(c) or any(cd):
            p, v = list(map(add, sm.p, c)), list(map(add, sm.v, cd))
        else:           # no correction: adding zeros would change nothing
            p, v = sm.p, sm.v
        if applied:
            dt = self.cycle
            a = [x + (y - z) / dt for x, y, z in zip(sm.a, cd, self._cd)]
        else:
            a = sm.a
        pose = robots.Pose.trusted(np.array(p), sm.R)
        twist = np.array(v + sm.w)
        result = self._solve(pose, twist, a + sm.alpha)
        if isinstance(result, str):
            where = f" at {_fmt_s(sm.s, 'm')}" if math.isfinite(sm.s) else ""
            return self._begin_failure(t_prev, t, f"{self._what()}{where}: {result}")
        q, qd, qdd = result
        if self._line_ref is not None and sm.segment == "line":
            dev = self._line_deviation(sm.p)
            if dev > self._record.max_line_deviation:
                self._record.max_line_deviation = dev
        self._distance += max(sm.u - self._u_prev, 0.0)
        self._u_prev = sm.u
        self._c, self._cd = c, cd
        self._commit(q, qd, qdd, pose, twist)
        return self._command(t, sm.segment, sm.s, self._c)

    def _line_deviation(self, p) -> float:
        """Distance of the nominal command from its move's straight line (what phase mode can break)."""
        a, d, L2 = self._line_ref
        r0, r1, r2 = p[0] - a[0], p[1] - a[1], p[2] - a[2]
        if L2 == 0.0:
            return math.sqrt(r0 * r0 + r1 * r1 + r2 * r2)
        k = (r0 * d[0] + r1 * d[1] + r2 * d[2]) / L2
        e0, e1, e2 = r0 - k * d[0], r1 - k * d[1], r2 - k * d[2]
        return math.sqrt(e0 * e0 + e1 * e1 + e2 * e2)

    def _solve(self, pose, twist, acc):
        """IK and checks for the commanded TCP pose, its twist [v; ω] (6,) and acceleration [a; α] (6 floats);
        returns (q, qd, qdd) or the reason (str) they fail."""
        kin = self._kin
        try:
            q, J = kin.ik_jacobian(pose, self._q)
        except robots.IKError as e:
            return f"IK fails: {e}"
        bad = self._check_joints(q)
        if bad:
            return bad
        try:
            lu = _JacobianSolver(J)
            qd = lu.solve(twist)
            singular = not math.isfinite(sum(qd.tolist()))    # an LU's zero pivot shows as inf/nan
        except np.linalg.LinAlgError:
            singular = True
        if singular:    # J exactly singular: the commands' own differences
            qd = (q - self._q) / self.cycle
            qdd = (qd - self._qd) / self.cycle
        else:
            h = 1e-3    # s: J̇·qd by a forward difference along qd, O(h·|qd|²) error
            Jdot_qd = (kin.jacobian(q + h * qd) - J) @ qd / h
            qdd = lu.solve(np.array(acc) - Jdot_qd)
        return q, qd, qdd

    def _check_joints(self, q) -> Optional[str]:
        """The command q against the joint ranges and the speed (and, if asked, the acceleration) the step
        from the last commands implies; the joint most past its limit is named. Scalar loops: six joints."""
        ql, prev = q.tolist(), self._q.tolist()
        dt = self.cycle
        # one pass: the joint most past its range (first of equals, as argmax) and the one most over its speed
        j, worst, k, fastest = 0, -math.inf, 0, -math.inf
        for i, (v, v0, (lo, hi, vmax, _)) in enumerate(zip(ql, prev, self._limits)):
            past = lo - v
            if v - hi > past:
                past = v - hi
            if past > worst:
                j, worst = i, past
            over = abs(v - v0) / dt / vmax
            if over > fastest:
                k, fastest = i, over
        if worst > 1e-9:
            lo, hi = self._limits[j][:2]
            return (f"J{j + 1} command {math.degrees(ql[j]):.2f}° outside its range "
                    f"{math.degrees(lo):.1f}°..{math.degrees(hi):.1f}°")
        j, worst = k, fastest
        if worst > 1.0 + self.options.speed_tolerance:
            return (f"J{j + 1} speed {math.degrees(abs(ql[j] - prev[j]) / dt):.1f}°/s over its limit "
                    f"{math.degrees(self._limits[j][2]):.1f}°/s")
        factor = self.options.accel_check
        if factor is not None:
            prev2 = self._q_hist[0].tolist()
            dt2 = dt ** 2
            j, worst = 0, -math.inf
            for i, (v, v0, v1, (_, _, _, amax)) in enumerate(zip(ql, prev, prev2, self._limits)):
                over = abs(v - 2.0 * v0 + v1) / dt2 / amax
                if over > worst:
                    j, worst = i, over
            if worst > factor * (1.0 + self.options.speed_tolerance):
                acc = abs(ql[j] - 2.0 * prev[j] + prev2[j]) / dt2
                return (f"J{j + 1} acceleration {math.degrees(acc):.0f}°/s² over {factor:g} × its limit "
                        f"{math.degrees(self._limits[j][3]):.0f}°/s²")
        return None

    # --- joint cycle ------------------------------------------------------------------------------------
    def _joint_cycle(self, t_prev, t):
        q, qd, qdd = self._exec.sample(t)
        bad = self._check_joints(q)
        if bad:
            return self._begin_failure(t_prev, t, f"{self._what()}: {bad}")
        pose, J = self._kin.fk_jacobian(q)
        self._commit(q, qd, qdd, pose, J @ qd)
        return self._command(t, "joint", math.nan, _ZERO3)

    # --- stops ------------------------------------------------------------------------------------------
    def _begin_stop(self, t_prev, reason):
        """Controlled stop from the state at t_prev (the last command)."""
        self._stopping = True
        self._reason = reason
        self._event(t_prev, f"controlled stop: {reason}")
        ex = self._exec
        if isinstance(ex, _DwellExec) or ex is None:
            return
        if ex.cartesian:
            self._start_correction_brake(t_prev)
            if not ex.stop(t_prev):
                self._pending_path_stop = True   # the plan slows into a blend first; try again each cycle
                return
        else:
            ex.stop(t_prev)
        self._pending_path_stop = False

    def _begin_failure(self, t_prev, t, reason):
        """A sample at t failed: stop from the last good command at t_prev, and command the stop's sample at t."""
        if self._stopping and self._joint_brake is None:
            # a stop along the path could not be held either: brake in joint space
            return self._start_joint_brake(t_prev, t, reason)
        if self._stopping:
            return self._emergency(t, reason)
        self._begin_stop(t_prev, reason)
        ex = self._exec
        if ex is not None and ex.cartesian:
            if self._pending_path_stop:
                return self._start_joint_brake(t_prev, t, reason)
            return self._cartesian_cycle(t_prev, t, None)
        return self._start_joint_brake(t_prev, t, reason)

    def _start_joint_brake(self, t_prev, t, reason):
        """Brake every joint to rest from the state the last commands imply (positions are what the
        drives follow; the feed-forward acceleration can be meaningless near a singularity)."""
        self._event(t_prev, f"braking in joint space: {reason}")
        robot = self.robot
        q1, q2 = self._q_hist
        qd = np.clip((self._q - q1) / self.cycle, -robot.v_max, robot.v_max)
        qdd = np.clip((self._q - 2.0 * q1 + q2) / self.cycle ** 2, -robot.a_max, robot.a_max)
        # an acceleration that still pushes the speed up may only take it to the velocity limit
        headroom = np.sqrt(2.0 * robot.j_max * np.maximum(robot.v_max - np.abs(qd), 0.0))
        rising = np.sign(qdd) == np.sign(qd)
        qdd = np.where(rising, np.sign(qdd) * np.minimum(np.abs(qdd), headroom), qdd)
        self._joint_brake = brake_joints(self._q, qd, qdd, robot.a_max, robot.j_max, t_prev)
        self._brake_limit_reported = False
        self._stopping = True
        if self._reason is None:
            self._reason = reason
        return self._joint_brake_cycle(t)

    def _joint_brake_cycle(self, t):
        m = self._joint_brake
        q, qd, qdd = m.sample(t)
        if not self.robot.within_limits(q):
            # no brake within the acceleration limits stops it in time: the command stays on the limit
            j = int(np.argmax(np.maximum(self.robot.q_min - q, q - self.robot.q_max)))
            if not self._brake_limit_reported:
                self._event(t, f"J{j + 1} reaches its range limit while braking; its command is held there")
                self._brake_limit_reported = True
            outside = (q < self.robot.q_min) | (q > self.robot.q_max)
            q = np.clip(q, self.robot.q_min, self.robot.q_max)
            qd = np.where(outside, 0.0, qd)
            qdd = np.where(outside, 0.0, qdd)
        pose, J = self._kin.fk_jacobian(q)
        self._commit(q, qd, qdd, pose, J @ qd)
        if m.finished(t):
            return self._finish(t, self._reason)
        return self._command(t, "joint", math.nan, _ZERO3)

    def _start_correction_brake(self, t0):
        if not any(self._cd):
            self._corr_brake = None
            return
        share = self.options.correction_share
        lin = self.program.defaults.cartesian.linear
        inp = ruckig.InputParameter(3)
        inp.control_interface = ruckig.ControlInterface.Velocity
        inp.current_position = list(self._c)
        inp.current_velocity = list(self._cd)
        inp.current_acceleration = [0.0] * 3
        inp.target_velocity = [0.0] * 3
        inp.target_acceleration = [0.0] * 3
        inp.max_velocity = [lin.velocity] * 3
        inp.max_acceleration = [share * lin.acceleration] * 3
        inp.max_jerk = [share * lin.jerk] * 3
        traj = ruckig.Trajectory(3)
        ruckig.Ruckig(3).calculate(inp, traj)
        self._corr_brake = (t0, traj)

    def _corr_brake_at(self, t):
        t0, traj = self._corr_brake
        tau = min(max(t - t0, 0.0), traj.duration)
        p, v, _ = traj.at_time(tau)
        return [float(x) for x in p], [float(x) for x in v]

    def _emergency(self, t, reason):
        """Last resort when even the brake cannot be commanded: hold the last command and end."""
        self._event(t, f"holding the last command: {reason}")
        return self._finish(t, self._reason or reason)

    # --- outputs ----------------------------------------------------------------------------------------
    def _commit(self, q, qd, qdd, pose, twist):
        """The cycle's command: joints, the TCP pose (kept as the command's, immutable) and twist (6,)."""
        self._q_hist = (self._q, self._q_hist[0])
        self._q, self._qd, self._qdd = q, qd, qdd
        self._set_pose(pose)
        self._twist = twist

    def _set_pose(self, pose):
        self._pose = pose
        self._p, self._R = pose.p, pose.R      # read-only views; copy before changing

    def _run_in(self, index) -> bool:
        """The move at ``index`` leads straight into an ARC_ON: the seam ahead is already in the sensor's view."""
        ins = self.program.instructions
        return index is not None and index + 1 < len(ins) and isinstance(ins[index + 1], ArcOn)

    def _command(self, t, segment, s, correction) -> CycleCommand:
        if self._stopping and self._exec is not None and self._joint_brake is None:
            if self._pending_path_stop and self._exec.stop(t):
                self._pending_path_stop = False
            if self._exec.finished(t) and not self._pending_path_stop:
                if self._corr_brake is None or t >= self._corr_brake[0] + self._corr_brake[1].duration:
                    return self._finish(t, self._reason, segment=segment, s=s, correction=correction)
        ins = self.program.instructions[self._slot] if self._slot is not None else None
        return CycleCommand._fast(
            t=t, q=self._q, qd=self._qd, qdd=self._qdd, pose=self._pose, twist=self._twist,
            move=self._slot, kind=ins.kind if ins is not None else "", line=ins.line if ins is not None else None,
            segment=segment, s=s, path_distance=self._distance, arc_on=self._arc is not None,
            schedule=self._arc, correction=np.array(correction), stopping=self._stopping, done=False,
            stop_reason=None, tracked=self._tracked and not self._stopping)

    def _emit_hold(self, t, segment: str):
        self._qd = np.zeros(self.robot.n)
        self._qdd = np.zeros(self.robot.n)
        self._twist = np.zeros(6)
        return self._command(t, segment, math.nan, self._c)

    def _finish(self, t, reason, segment="", s=math.nan, correction=None):
        if self._exec is not None:
            self._finish_exec(t)
        self._close_record(t)
        self._done = True
        self._reason = reason
        if reason is not None:
            self._event(t, f"stopped: {reason}")
        return self._hold(t)

    def _hold(self, t) -> CycleCommand:
        n = self.robot.n
        self._qd = np.zeros(n)
        self._qdd = np.zeros(n)
        self._twist = np.zeros(6)
        return CycleCommand._fast(
            t=t, q=self._q, qd=self._qd, qdd=self._qdd, pose=self._pose, twist=self._twist,
            move=None, kind="", line=None, segment="", s=math.nan, path_distance=self._distance,
            arc_on=self._arc is not None, schedule=self._arc, correction=np.array(self._c), stopping=False,
            done=True, stop_reason=self._reason, tracked=False)

    def _event(self, t, text, line=None):
        if line is None and self._slot is not None and self._slot < len(self.program.instructions):
            line = self.program.instructions[self._slot].line
        self.events.append(MotionEvent(t=t, line=line, text=text))
