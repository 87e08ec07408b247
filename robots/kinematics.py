"""Kinematics workspace: FK, Jacobian, IK (analytic OPW + damped least squares), singularity measures.

One per thread (it owns a pinocchio Data); cheap to make. Poses are the TCP in the robot base frame unless a
method says flange.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from . import opw
from .errors import IKError, SingularityError
from .pose import Pose

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
_LOCAL = pin.ReferenceFrame.LOCAL
_LIMIT_TOL = 1e-9          # rad: an IK angle this far past a limit counts as on it
_POLISH_TOL = 1e-10        # m and rad: the analytic solution is accepted without DLS below this residual
_MAX_STEP = 0.5            # rad: the largest DLS step per iteration, against wild jumps near singularities
_TWO_PI = 2.0 * math.pi
_BRANCH_MARGIN_MIN = 1e-6  # rad: closer than this to a branch boundary (a singularity) the seeded IK searches all eight


@dataclass(frozen=True)
class Singularity:
    """How far a posture is from the three singularities of a 6R arm with a spherical wrist.

    wrist: |sin| of the angle between the J4 and J6 axes (|sin q5| for OPW arms): 0 = aligned.
    elbow: |sin| of the angle at the elbow between shoulder→elbow and elbow→wrist centre: 0 = stretched or folded.
    shoulder: distance (m) of the wrist centre from the J1 axis: 0 = overhead.
    """

    wrist: float
    elbow: float
    shoulder: float

    WRIST = 0.1       # ≈ 5.7° of q5
    ELBOW = 0.05      # ≈ 2.9° from stretched
    SHOULDER = 0.1    # m

    def near_wrist(self, threshold: float = WRIST) -> bool:
        return self.wrist < threshold

    def near_elbow(self, threshold: float = ELBOW) -> bool:
        return self.elbow < threshold

    def near_shoulder(self, threshold: float = SHOULDER) -> bool:
        return self.shoulder < threshold

    def near(self, wrist: float = WRIST, elbow: float = ELBOW, shoulder: float = SHOULDER) -> tuple[str, ...]:
        """Names of the singularities within the thresholds; empty (falsy) when clear of all three."""
        out = []
        if self.near_wrist(wrist):
            out.append("wrist")
        if self.near_elbow(elbow):
            out.append("elbow")
        if self.near_shoulder(shoulder):
            out.append("shoulder")
        return tuple(out)


def _closest_point_on_line(p_a, u_a, p_b, u_b) -> np.ndarray:
    """Point on line b closest to line a (both through p with unit direction u); p_b if parallel."""
    w = p_b - p_a
    c = float(u_a @ u_b)
    den = 1.0 - c * c
    if den < 1e-12:
        return p_b
    t_b = (c * float(u_a @ w) - float(u_b @ w)) / den
    return p_b + t_b * u_b


def _unreachable_message(geo: opw.ArmGeometry) -> str:
    c = geo.wrist_centre
    finite = [x for x in geo.shoulder_distance if math.isfinite(x)]
    if not finite:
        return f"unreachable: wrist centre ({c[0]:.3f}, {c[1]:.3f}, {c[2]:.3f}) m lies inside the lateral offset b"
    return (f"unreachable: wrist centre ({c[0]:.3f}, {c[1]:.3f}, {c[2]:.3f}) m is {min(finite):.3f} m from the "
            f"J2 axis; the arm reaches {geo.reach[0]:.3f}–{geo.reach[1]:.3f} m")


class Kinematics:
    """FK/IK/Jacobian on one robot model. Not thread-safe: make one per thread (robot.kinematics())."""

    def __init__(self, robot):
        self.robot = robot
        self.model = robot.model
        self.data = robot.model.createData()
        self._tcp = robot.tcp_frame_id
        self._flange = robot.flange_frame_id
        self._tool_inv = robot.tool.inverse()
        # flange = tcp · tool⁻¹ in raw arrays: R_f = R·R_toolᵀ, p_f = p − R_f·p_tool
        self._tool_Rt = np.array(robot.tool.R.T)
        self._tool_p = np.array(robot.tool.p)
        self._tool_Rt_l = self._tool_Rt.tolist()
        self._tool_p_l = self._tool_p.tolist()
        self._q_min, self._q_max = robot.q_min, robot.q_max
        self._n = robot.n
        self._eye = np.eye(6)
        self._qmin_l, self._qmax_l = robot.q_min.tolist(), robot.q_max.tolist()
        self._lo = [v - _LIMIT_TOL for v in self._qmin_l]
        self._hi = [v + _LIMIT_TOL for v in self._qmax_l]

    # --- forward -----------------------------------------------------------------------------------------
    def _frame(self, q, frame_id: int) -> pin.SE3:
        q = np.asarray(q, dtype=float)
        pin.forwardKinematics(self.model, self.data, q)
        return pin.updateFramePlacement(self.model, self.data, frame_id)

    def fk(self, q) -> Pose:
        """TCP pose in the base frame (m)."""
        return Pose.from_se3(self._frame(q, self._tcp))

    def fk_many(self, qs) -> tuple[np.ndarray, np.ndarray]:
        """The TCP's positions (K, 3) and rotations (K, 3, 3) for K joint vectors (K, n), without a Pose each."""
        qs = np.asarray(qs, dtype=float)
        p, R = np.empty((len(qs), 3)), np.empty((len(qs), 3, 3))
        model, data, tcp = self.model, self.data, self._tcp
        for k, q in enumerate(qs):
            pin.forwardKinematics(model, data, q)
            m = pin.updateFramePlacement(model, data, tcp)
            p[k] = m.translation
            R[k] = m.rotation
        return p, R

    def fk_flange(self, q) -> Pose:
        return Pose.from_se3(self._frame(q, self._flange))

    def fk_jacobian(self, q) -> tuple[Pose, np.ndarray]:
        """fk(q) and jacobian(q) from one forward pass (the Jacobian's own)."""
        q = np.asarray(q, dtype=float)
        J = pin.computeFrameJacobian(self.model, self.data, q, self._tcp, _LWA)
        return Pose.from_se3(pin.updateFramePlacement(self.model, self.data, self._tcp)), J

    def jacobian(self, q) -> np.ndarray:
        """(6, n) TCP Jacobian, world-aligned axes at the TCP: rows [v (m/s); ω (rad/s)] per joint rate."""
        q = np.asarray(q, dtype=float)
        return pin.computeFrameJacobian(self.model, self.data, q, self._tcp, _LWA)

    def joint_velocity(self, q, twist, min_measure: float = 1e-3) -> np.ndarray:
        """Joint rates (rad/s) that give the TCP the twist [v; ω] (m/s, rad/s; world axes at the TCP).

        Raises SingularityError where a singularity measure is below min_measure (the rates would be
        meaningless); near, not at, a singularity the rates are exact but large: scale the path speed down."""
        s = self.singularity(q)
        close = s.near(min_measure, min_measure, min_measure)
        if close:
            raise SingularityError(f"singular: {', '.join(close)} singularity at q = {np.round(q, 4).tolist()} rad "
                                   f"(wrist {s.wrist:.2g}, elbow {s.elbow:.2g}, shoulder {s.shoulder:.2g} m)")
        J = self.jacobian(q)
        try:
            return np.linalg.solve(J, np.asarray(twist, dtype=float))
        except np.linalg.LinAlgError:
            raise SingularityError(f"singular: the Jacobian cannot be inverted at q = {np.round(q, 4).tolist()} rad") from None

    # --- singularities -----------------------------------------------------------------------------------
    def singularity(self, q) -> Singularity:
        """Wrist, elbow, shoulder measures: closed form for OPW arms, from the joint axes otherwise."""
        par = self.robot.opw
        if par is None:
            return self.singularity_from_axes(q)
        t = par.to_opw(q).tolist()
        k, psi3 = par.kappa, par.psi3
        x1 = par.c2 * math.sin(t[1]) + k * math.sin(t[1] + t[2] + psi3) + par.a1
        return Singularity(wrist=abs(math.sin(t[4])), elbow=abs(math.sin(t[2] + psi3)),
                           shoulder=math.hypot(x1, par.b))

    def singularity_from_axes(self, q) -> Singularity:
        """The same measures from the joint axes in the world (any 6R arm with axes 2 ∥ 3 and 4, 5 meeting)."""
        q = np.asarray(q, dtype=float)
        J = pin.computeJointJacobians(self.model, self.data, q)   # WORLD frame: angular rows are the axes
        axes = J[3:, :]
        origins = [self.data.oMi[i].translation for i in range(1, self._n + 1)]
        a1, a4, a6 = axes[:, 0], axes[:, 3], axes[:, 5]
        wrist = float(np.linalg.norm(np.cross(a4, a6)))
        centre = _closest_point_on_line(origins[3], a4, origins[4], axes[:, 4])
        r = centre - origins[0]
        shoulder = float(np.linalg.norm(r - (r @ a1) * a1))
        a2 = axes[:, 1]
        u = origins[2] - origins[1]
        v = centre - origins[2]
        u = u - (u @ a2) * a2
        v = v - (v @ a2) * a2
        nu, nv = np.linalg.norm(u), np.linalg.norm(v)
        elbow = float(abs(np.cross(u, v) @ a2) / (nu * nv)) if nu > 0.0 and nv > 0.0 else 0.0
        return Singularity(wrist=wrist, elbow=elbow, shoulder=shoulder)

    # --- inverse -----------------------------------------------------------------------------------------
    def _wrap(self, q_all: np.ndarray, q_near: np.ndarray):
        """Per joint, the 2π-equivalent of each solution inside the limits nearest q_near.

        Returns (q (m, n), ok (m,) bool, inside (m, n) bool)."""
        # the equivalent nearest q_near; if it lies past a limit, the only nearer-to-range one is a turn back
        q = q_all + _TWO_PI * np.round((q_near - q_all) / _TWO_PI)
        hi, lo = self._q_max + _LIMIT_TOL, self._q_min - _LIMIT_TOL
        q = np.where(q > hi, q - _TWO_PI, np.where(q < lo, q + _TWO_PI, q))
        inside = (q >= lo) & (q <= hi)
        np.clip(q, self._q_min, self._q_max, out=q)   # within _LIMIT_TOL: onto the limit exactly
        return q, inside.all(axis=1), inside

    def _analytic(self, pose: Pose, q_near: np.ndarray):
        par = self.robot.opw
        if par is None:
            raise IKError(f"unreachable: {self.robot.name} has no OPW geometry; use ik_dls")
        R, p = self._flange_of(pose.R.tolist(), pose.p.tolist())
        q_all, reachable, geo = opw.inverse_rp(par, R, p, par.to_opw_list(q_near.tolist()))
        if not reachable.any():
            raise IKError(_unreachable_message(geo))
        q, ok, inside = self._wrap(q_all, q_near)   # unreachable rows are NaN: never inside, never ok
        return q_all, q, ok & reachable, inside

    def _limits_message(self, q_all: np.ndarray, inside: np.ndarray) -> str:
        # report the branch with the fewest and smallest violations, and the joint it breaks most
        best_key, j, need = None, 0, 0.0
        rows = [i for i in range(len(q_all)) if not np.isnan(q_all[i]).any()]
        for row in rows:
            excess, worst = 0.0, None
            for jj in np.flatnonzero(~inside[row]):
                # the 2π-equivalent nearest the range, and how far past it
                mid = 0.5 * (self._q_min[jj] + self._q_max[jj])
                v = q_all[row, jj] + _TWO_PI * round((mid - q_all[row, jj]) / _TWO_PI)
                e = max(self._q_min[jj] - v, v - self._q_max[jj])
                excess += e
                if worst is None or e > worst[0]:
                    worst = (e, int(jj), v)
            key = (int((~inside[row]).sum()), excess)
            if best_key is None or key < best_key:
                best_key, j, need = key, worst[1], worst[2]
        return (f"outside joint limits: J{j + 1} ({self.robot.joint_names[j]}) would need {math.degrees(need):.1f}° "
                f"(range {math.degrees(self._q_min[j]):.1f}°..{math.degrees(self._q_max[j]):.1f}°); "
                f"{len(rows)} of 8 branches reach the pose, none within all limits")

    def ik_all(self, pose: Pose, q_near=None) -> list[np.ndarray]:
        """Every OPW solution (one per branch) within the limits, each joint taken as the 2π-equivalent nearest
        q_near (default: home). Empty if the pose is reachable only outside the limits; IKError if unreachable."""
        q_near = self.robot.q_home if q_near is None else np.asarray(q_near, dtype=float)
        _, q, ok, _ = self._analytic(pose, q_near)
        return [q[i].copy() for i in np.flatnonzero(ok)]

    def ik(self, pose: Pose, q_near, polish: bool = True, search_all: bool = False) -> np.ndarray:
        """Joint angles (rad) for a TCP pose: the OPW branch nearest q_near (Euclidean joint distance) within
        the limits, then a damped-least-squares polish (skipped when the analytic residual is below 1e-10, or
        when polish is False). Raises IKError("unreachable: ..." or "outside joint limits: ...").

        Seeded fast path: only the branch q_near lies on is solved, and it is the answer when it is within the
        limits and nearer q_near than half the branch margin (opw.branch_of: no other branch can come that
        close); otherwise, near a singularity or a branch change, all eight are searched. Either way the result
        is the nearest-branch rule's; search_all=True always searches all eight (the reference)."""
        if self.robot.opw is None:
            return self.ik_dls(pose, np.asarray(q_near, dtype=float))
        q, Rt, pt = self._ik_analytic(pose, q_near, search_all)
        if not polish:
            return q
        pin.forwardKinematics(self.model, self.data, q)
        if self._placement_ok(pin.updateFramePlacement(self.model, self.data, self._tcp), Rt, pt, _POLISH_TOL):
            return q
        return self.ik_dls(pose, q, tol=_POLISH_TOL, max_iter=5)

    def ik_jacobian(self, pose: Pose, q_near) -> tuple[np.ndarray, np.ndarray]:
        """ik(pose, q_near) and jacobian() at its answer: the per-cycle call of a Cartesian controller. The
        polish's residual check reads the TCP placement of the Jacobian's own forward pass (one pass less)."""
        if self.robot.opw is None:
            q = self.ik_dls(pose, np.asarray(q_near, dtype=float))
            return q, self.jacobian(q)
        q, Rt, pt = self._ik_analytic(pose, q_near, False)
        J = pin.computeFrameJacobian(self.model, self.data, q, self._tcp, _LWA)
        if self._placement_ok(pin.updateFramePlacement(self.model, self.data, self._tcp), Rt, pt, _POLISH_TOL):
            return q, J
        q = self.ik_dls(pose, q, tol=_POLISH_TOL, max_iter=5)
        return q, self.jacobian(q)

    def _ik_analytic(self, pose: Pose, q_near, search_all: bool):
        """The nearest-branch OPW answer (array, before any polish) with the pose as nested floats."""
        par = self.robot.opw
        qn = q_near.tolist() if isinstance(q_near, np.ndarray) else [float(v) for v in q_near]
        Rt, pt = pose.R.tolist(), pose.p.tolist()
        R, p = self._flange_of(Rt, pt)
        hint = par.to_opw_list(qn)
        best = None
        if not search_all:
            branch, margin = opw.branch_of(par, hint)
            if margin >= _BRANCH_MARGIN_MIN:
                row = opw.inverse_branch(par, R, p, hint, branch)
                got = None if row is None else self._wrap_row(row, qn)
                if got is not None and got[1] < 0.25 * margin * margin:   # distance below margin / 2
                    best = got[0]
        if best is None:
            q_all, reachable, geo = opw.inverse_rp(par, R, p, hint)
            best = self._nearest(q_all, reachable, qn)
            if best is None:
                if not reachable.any():
                    raise IKError(_unreachable_message(geo))
                _, _, inside = self._wrap(q_all, np.array(qn))
                raise IKError(self._limits_message(q_all, inside))
        return np.array(best), Rt, pt

    def _flange_of(self, Rt, pt):
        """Flange rotation and position (nested floats) of a TCP pose given as nested floats: R·R_toolᵀ and
        p − R_f·p_tool."""
        (t00, t01, t02), (t10, t11, t12), (t20, t21, t22) = self._tool_Rt_l
        tx, ty, tz = self._tool_p_l
        R, p = [], []
        for (a, b, c), pi in zip(Rt, pt):
            r0, r1, r2 = a * t00 + b * t10 + c * t20, a * t01 + b * t11 + c * t21, a * t02 + b * t12 + c * t22
            R.append((r0, r1, r2))
            p.append(pi - (r0 * tx + r1 * ty + r2 * tz))
        return R, p

    def _wrap_row(self, row, qn):
        """One branch's angles, each joint taken as its 2π-equivalent nearest qn and inside the limits
        (onto the limit where within _LIMIT_TOL past it): (angles, squared distance from qn), or None where a
        joint has no equivalent inside its range."""
        d, out = 0.0, []
        for v, qj, lo, hi, qmin, qmax in zip(row, qn, self._lo, self._hi, self._qmin_l, self._qmax_l):
            x = (qj - v) / _TWO_PI
            if not -0.5 < x < 0.5:      # round(x) is 0 inside: adding 0·2π changes nothing
                v += _TWO_PI * round(x)
            if v > hi:
                v -= _TWO_PI
            elif v < lo:
                v += _TWO_PI
            if v > hi or v < lo:
                return None
            if v > qmax:                # onto the limit exactly (min/max without the call)
                v = qmax
            elif v < qmin:
                v = qmin
            out.append(v)
            d += (v - qj) ** 2
        return out, d

    def _nearest(self, q_all: np.ndarray, reachable: np.ndarray, qn: list):
        """The branch nearest qn (floats) with every joint (2π-wrapped) inside its limits, or None; the
        first of equals in row order. Plain floats: for one pose of 8×6 angles this beats a dozen small
        numpy calls."""
        best, best_d = None, math.inf
        for i, row in enumerate(q_all.tolist()):
            if not reachable[i]:
                continue
            got = self._wrap_row(row, qn)
            if got is not None and got[1] < best_d:
                best, best_d = got
        return best

    def polish(self, pose: Pose, q, tol: float = _POLISH_TOL, max_iter: int = 5) -> np.ndarray:
        """Refine q with DLS only where its TCP residual exceeds tol (one FK when it does not)."""
        q = np.asarray(q, dtype=float)
        if self._residual_ok(pose, q, tol):
            return q
        return self.ik_dls(pose, q, tol=tol, max_iter=max_iter)

    def _residual_ok(self, pose: Pose, q, tol: float) -> bool:
        M = self._frame(q, self._tcp)
        return self._placement_ok(M, pose.R.tolist(), pose.p.tolist(), tol)

    @staticmethod
    def _placement_ok(M: pin.SE3, Rt, pt, tol: float) -> bool:
        """Every entry of M's translation and rotation within tol of pt, Rt (floats). Entries of R differ by
        about the rotation error (rad) for small errors: no log needed. A dozen float comparisons cost less
        than numpy's abs/max calls on 3-vectors."""
        for a, b in zip(M.translation.tolist(), pt):
            if not abs(a - b) <= tol:
                return False
        for ra, rb in zip(M.rotation.tolist(), Rt):
            for a, b in zip(ra, rb):
                if not abs(a - b) <= tol:
                    return False
        return True

    def ik_dls(self, pose: Pose, q_seed, tol: float = 1e-10, max_iter: int = 50) -> np.ndarray:
        """Damped least squares from q_seed: converged when the TCP error is below tol (m and rad, each
        component), at most max_iter iterations. Raises IKError("did not converge: ...") or
        IKError("outside joint limits: ...") for a solution past the limits."""
        q = np.array(q_seed, dtype=float)
        target = pose.to_se3()
        model, data, fid = self.model, self.data, self._tcp
        err = np.full(6, np.inf)
        for _ in range(max_iter + 1):
            pin.forwardKinematics(model, data, q)
            M = pin.updateFramePlacement(model, data, fid)
            err = pin.log6(M.actInv(target)).vector      # in the TCP frame
            if abs(err).max() <= tol:
                break
            J = pin.computeFrameJacobian(model, data, q, fid, _LOCAL)
            # damping that vanishes at the solution (Levenberg–Marquardt on the error), with a floor that keeps
            # the step finite where J is singular
            lam2 = 1e-4 * float(err @ err) + 1e-12
            dq = J.T @ np.linalg.solve(J @ J.T + lam2 * self._eye, err)
            step = abs(dq).max()
            if step > _MAX_STEP:
                dq *= _MAX_STEP / step
            q += dq
        else:
            raise IKError(f"did not converge: TCP error {np.linalg.norm(err[:3]):.3g} m / "
                          f"{np.linalg.norm(err[3:]):.3g} rad after {max_iter} DLS iterations from "
                          f"q = {np.round(np.asarray(q_seed), 4).tolist()} rad")
        if np.all(q >= self._q_min) and np.all(q <= self._q_max):
            return q
        wrapped, _, inside = self._wrap(q[None, :], np.asarray(q_seed, dtype=float))
        if not inside[0].all():
            j = int(np.flatnonzero(~inside[0])[0])
            raise IKError(f"outside joint limits: J{j + 1} ({self.robot.joint_names[j]}) converged to "
                          f"{math.degrees(q[j]):.1f}° (range {math.degrees(self._q_min[j]):.1f}°.."
                          f"{math.degrees(self._q_max[j]):.1f}°)")
        return wrapped[0]
