"""Reading a robot description (YAML beside a URDF) into checked, SI-unit data.

Every fault names the file and the key: `weld6.yaml: drives[2].gear_ratio must be a positive number, got 'x'`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin
import yaml

from . import opw as opw_mod
from .drivetrain import INT32_MAX, SQRT3, DriveTrain, Friction, Motor
from .errors import RobotError
from .yaml_text import read_text, where_not_valid
from .pose import Pose

RPM = 2.0 * math.pi / 60.0
_OPW_URDF_TOL = 1e-9   # m / rad: the OPW parameters must describe the URDF's geometry
_KE_KT_TOL = 0.05      # relative: Kt = √3·Ke(line-line rms) within this


@dataclass(frozen=True)
class Payload:
    """A rigid load on the flange: mass (kg), centre of mass (m, flange frame), inertia about the COM (kg·m²,
    flange axes)."""

    mass: float
    com: np.ndarray
    inertia: np.ndarray

    @classmethod
    def checked(cls, mass, com, inertia, where: str = "payload") -> "Payload":
        try:
            mass = float(mass)
            com = np.array(com, dtype=float).reshape(3)
            inertia = np.array(inertia, dtype=float)
        except (TypeError, ValueError) as exc:
            raise RobotError(f"{where}: mass must be a number, com 3 numbers, inertia a 3x3 matrix ({exc})") from None
        if inertia.shape == (6,):  # ixx iyy izz ixy ixz iyz
            ixx, iyy, izz, ixy, ixz, iyz = inertia
            inertia = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
        if inertia.shape != (3, 3):
            raise RobotError(f"{where}: inertia must be 3x3 or 6 numbers (ixx iyy izz ixy ixz iyz), got shape {inertia.shape}")
        if not (math.isfinite(mass) and mass >= 0.0 and np.all(np.isfinite(com)) and np.all(np.isfinite(inertia))):
            raise RobotError(f"{where}: mass must be ≥ 0 and all values finite (mass {mass})")
        if not np.allclose(inertia, inertia.T, atol=1e-12):
            raise RobotError(f"{where}: inertia matrix is not symmetric")
        ev = np.linalg.eigvalsh(inertia)
        if ev[0] < -1e-12 or ev[0] + ev[1] < ev[2] - 1e-9:
            raise RobotError(f"{where}: inertia is not a physical body (principal moments {np.round(ev, 6).tolist()} "
                             "must be ≥ 0 and satisfy the triangle inequality)")
        com.flags.writeable = False
        inertia.flags.writeable = False
        return cls(mass, com, inertia)


@dataclass(frozen=True)
class RobotDescription:
    """Everything read from the files, checked, in SI units; `model` is the bare URDF model (no payload/TCP)."""

    name: str
    description: str
    source: Path
    urdf: Path
    joint_names: tuple[str, ...]
    model: pin.Model
    flange_frame: str
    q_min: np.ndarray
    q_max: np.ndarray
    v_max: np.ndarray
    tau_max: np.ndarray
    a_max: np.ndarray
    j_max: np.ndarray
    q_home: np.ndarray
    tool: Pose
    tool_name: str
    payload: Payload
    drives: tuple[DriveTrain, ...]
    opw: opw_mod.OpwParameters | None


class _Reader:
    """Pulls typed values out of the parsed YAML, with the key path in every error."""

    def __init__(self, path: Path):
        self.path = path

    def fail(self, key: str, what: str) -> RobotError:
        return RobotError(f"{self.path}: {key} {what}")

    def get(self, node, key: str, where: str):
        if not isinstance(node, dict):
            raise self.fail(where or "top level", "must be a mapping")
        if key not in node:
            raise self.fail(f"{where + '.' if where else ''}{key}", "is missing")
        return node[key]

    def number(self, node, key: str, where: str = "", positive: bool = False, nonneg: bool = False) -> float:
        v = self.get(node, key, where)
        full = f"{where + '.' if where else ''}{key}"
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(float(v)):
            hint = " (YAML reads 1e5 as text: write 1.0e+5)" if isinstance(v, str) and "e" in v.lower() else ""
            raise self.fail(full, f"must be a number, got {v!r}{hint}")
        v = float(v)
        if positive and v <= 0.0:
            raise self.fail(full, f"must be positive, got {v}")
        if nonneg and v < 0.0:
            raise self.fail(full, f"must be ≥ 0, got {v}")
        return v

    def vector(self, node, key: str, n: int, where: str = "", positive: bool = False) -> np.ndarray:
        v = self.get(node, key, where)
        full = f"{where + '.' if where else ''}{key}"
        if not isinstance(v, list) or len(v) != n:
            raise self.fail(full, f"must be a list of {n} numbers, got {v!r}")
        try:
            arr = np.array([float(x) for x in v if not isinstance(x, bool)])
        except (TypeError, ValueError):
            raise self.fail(full, f"must be a list of {n} numbers, got {v!r}") from None
        if arr.shape != (n,) or not np.all(np.isfinite(arr)):
            raise self.fail(full, f"must be a list of {n} finite numbers, got {v!r}")
        if positive and np.any(arr <= 0.0):
            raise self.fail(full, f"must all be positive, got {v!r}")
        return arr

    def text(self, node, key: str, where: str = "") -> str:
        v = self.get(node, key, where)
        if not isinstance(v, str) or not v.strip():
            raise self.fail(f"{where + '.' if where else ''}{key}", f"must be a non-empty string, got {v!r}")
        return v


def _frozen(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=float)
    a.flags.writeable = False
    return a


def _load_yaml(path: Path):
    text = read_text(path, RobotError)
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise RobotError(f"{path}{where_not_valid(exc)}") from None


def _load_urdf(path: Path, yaml_path: Path) -> pin.Model:
    if not path.is_file():
        raise RobotError(f"{yaml_path}: urdf file {path.name!r} not found beside it")
    try:
        return pin.buildModelFromUrdf(str(path))
    except (RuntimeError, ValueError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise RobotError(f"{path}: pinocchio cannot build a model from it ({first})") from None


def _drive(r: _Reader, node, i: int, joint: str) -> DriveTrain:
    w = f"drives[{i}]"
    name = r.text(node, "joint", w)
    if name != joint:
        raise r.fail(f"{w}.joint", f"is {name!r} but joint {i + 1} is {joint!r} (drives follow the joints' order)")
    m, wm = r.get(node, "motor", w), f"{w}.motor"
    ke_krpm = r.number(m, "back_emf_v_per_krpm", wm, positive=True)
    motor = Motor(
        rated_torque=r.number(m, "rated_torque", wm, positive=True),
        peak_torque=r.number(m, "peak_torque", wm, positive=True),
        rotor_inertia=r.number(m, "rotor_inertia", wm, positive=True),
        torque_constant=r.number(m, "torque_constant", wm, positive=True),
        phase_resistance=r.number(m, "phase_resistance", wm, positive=True),
        phase_inductance=r.number(m, "phase_inductance", wm, positive=True),
        back_emf_constant=ke_krpm / (1000.0 * RPM),
        rated_speed=r.number(m, "rated_speed_rpm", wm, positive=True) * RPM,
        max_speed=r.number(m, "max_speed_rpm", wm, positive=True) * RPM,
        bus_voltage=r.number(m, "bus_voltage", wm, positive=True),
    )
    if motor.peak_torque < motor.rated_torque:
        raise r.fail(f"{wm}.peak_torque", f"({motor.peak_torque}) is below rated_torque ({motor.rated_torque})")
    if motor.max_speed < motor.rated_speed:
        raise r.fail(f"{wm}.max_speed_rpm", "is below rated_speed_rpm")
    kt_from_ke = SQRT3 * motor.back_emf_constant
    if abs(kt_from_ke / motor.torque_constant - 1.0) > _KE_KT_TOL:
        raise r.fail(f"{wm}.back_emf_v_per_krpm",
                     f"({ke_krpm} V/krpm, line-line rms) implies Kt = √3·Ke = {kt_from_ke:.3f} N·m/A rms, "
                     f"but torque_constant is {motor.torque_constant} (check rms vs peak, phase vs line)")
    g, wg = r.get(node, "gear", w), f"{w}.gear"
    f, wf = r.get(node, "friction", w), f"{w}.friction"
    friction = Friction(
        coulomb=r.number(f, "coulomb", wf, nonneg=True),
        static=r.number(f, "static", wf, nonneg=True),
        stribeck_velocity=r.number(f, "stribeck_velocity", wf, positive=True),
        viscous=r.number(f, "viscous", wf, nonneg=True),
        bristle_stiffness=r.number(f, "bristle_stiffness", wf, positive=True),
        bristle_damping=r.number(f, "bristle_damping", wf, nonneg=True),
    )
    if friction.static < friction.coulomb:
        raise r.fail(f"{wf}.static", f"({friction.static}) is below coulomb ({friction.coulomb})")
    inc = r.get(node, "encoder_increments", w)
    if isinstance(inc, bool) or not isinstance(inc, int) or inc <= 0:
        raise r.fail(f"{w}.encoder_increments", f"must be a positive integer, got {inc!r}")
    return DriveTrain(
        joint=name,
        reducer=r.text(node, "reducer", w),
        gear_ratio=r.number(node, "gear_ratio", w, positive=True),
        motor=motor,
        gear_stiffness=r.number(g, "stiffness", wg, positive=True),
        gear_damping=r.number(g, "damping", wg, nonneg=True),
        friction=friction,
        encoder_increments=inc,
    )


def _check_int32(r: _Reader, drives, q_min, q_max, names) -> None:
    for i, d in enumerate(drives):
        extent = max(abs(q_min[i]), abs(q_max[i])) * d.increments_per_rad
        if extent > INT32_MAX:
            raise r.fail(f"drives[{i}].encoder_increments",
                         f"{d.encoder_increments}/rev × gear {d.gear_ratio:g}: {names[i]} reaches ±{extent:.4g} "
                         f"increments, beyond INTEGER32 ({INT32_MAX}); use a coarser resolution")
        v_extent = d.motor.max_speed / (2.0 * math.pi) * d.encoder_increments
        if v_extent > INT32_MAX:
            raise r.fail(f"drives[{i}].encoder_increments",
                         f"at the motor's max speed {names[i]} runs {v_extent:.4g} increments/s, beyond INTEGER32")


def _check_opw_matches_urdf(r: _Reader, par, model: pin.Model, flange_id: int, q_min, q_max) -> None:
    data = model.createData()
    rng = np.random.default_rng(7)
    for q in [np.zeros(model.nq)] + [rng.uniform(q_min, q_max) for _ in range(5)]:
        pin.framesForwardKinematics(model, data, q)
        M = data.oMf[flange_id]
        ref = opw_mod.forward(par, q)
        dp = float(np.linalg.norm(ref.p - M.translation))
        dr = float(np.max(np.abs(ref.R - M.rotation)))
        if dp > _OPW_URDF_TOL or dr > _OPW_URDF_TOL:
            raise r.fail("opw", f"does not describe the URDF geometry: the flange differs by {dp:.3g} m / "
                         f"{dr:.3g} in R at q = {np.round(q, 4).tolist()} rad")


def read(path: Path) -> RobotDescription:
    """Read and check a description file (YAML naming its URDF)."""
    path = Path(path)
    doc = _load_yaml(path)
    r = _Reader(path)
    if not isinstance(doc, dict):
        raise RobotError(f"{path}: must be a YAML mapping at the top level, got {type(doc).__name__}")
    name = r.text(doc, "name")
    urdf = path.parent / r.text(doc, "urdf")
    model = _load_urdf(urdf, path)

    joints = r.get(doc, "joints", "")
    if not isinstance(joints, list) or not all(isinstance(j, str) for j in joints):
        raise r.fail("joints", f"must be a list of joint names, got {joints!r}")
    urdf_joints = [model.names[i] for i in range(1, model.njoints)]
    if joints != urdf_joints or model.nq != len(joints) or model.nv != len(joints):
        raise r.fail("joints", f"{joints} must be the URDF's movable joints in chain order: {urdf_joints}")
    for i in range(1, model.njoints):
        if model.joints[i].nq != 1 or not model.joints[i].shortname().startswith(("JointModelR", "JointModelRevolute")):
            raise r.fail("joints", f"{model.names[i]} is {model.joints[i].shortname()}; only revolute joints are supported")
    n = len(joints)
    flange_frame = r.text(doc, "flange_frame")
    if not model.existFrame(flange_frame):
        raise r.fail("flange_frame", f"{flange_frame!r} is not a frame of {urdf.name}")
    flange_id = model.getFrameId(flange_frame)

    q_min, q_max = np.array(model.lowerPositionLimit), np.array(model.upperPositionLimit)
    v_max, tau_max = np.array(model.velocityLimit), np.array(model.effortLimit)
    for i, jn in enumerate(joints):
        if not (q_min[i] < q_max[i]) or not (math.isfinite(q_min[i]) and math.isfinite(q_max[i])):
            raise RobotError(f"{urdf}: joint {jn} has no finite limit lower < upper ({q_min[i]}, {q_max[i]})")
        if not v_max[i] > 0.0:
            raise RobotError(f"{urdf}: joint {jn} needs a positive velocity limit")

    a_max = r.vector(doc, "acceleration_limits", n, positive=True)
    j_max = r.vector(doc, "jerk_limits", n, positive=True)
    q_home = np.radians(r.vector(doc, "home_deg", n))
    bad = [joints[i] for i in range(n) if not q_min[i] <= q_home[i] <= q_max[i]]
    if bad:
        raise r.fail("home_deg", f"puts {', '.join(bad)} outside the URDF joint limits")

    tool_node = r.get(doc, "tool", "")
    tool = Pose.from_xyz_rpy(r.vector(tool_node, "xyz", 3, "tool"), np.radians(r.vector(tool_node, "rpy_deg", 3, "tool")))
    pl = r.get(doc, "payload", "")
    payload = Payload.checked(r.number(pl, "mass", "payload", nonneg=True), r.vector(pl, "com", 3, "payload"),
                              r.vector(pl, "inertia", 6, "payload"), where=f"{path}: payload")

    drive_nodes = r.get(doc, "drives", "")
    if not isinstance(drive_nodes, list) or len(drive_nodes) != n:
        raise r.fail("drives", f"must list {n} drives, one per joint")
    drives = tuple(_drive(r, node, i, joints[i]) for i, node in enumerate(drive_nodes))
    _check_int32(r, drives, q_min, q_max, joints)

    par = None
    o = doc.get("opw")
    if o is not None:
        signs = r.vector(o, "signs", n, "opw")
        if not np.all(np.abs(signs) == 1.0):
            raise r.fail("opw.signs", f"must be +1 or -1, got {signs.tolist()}")
        par = opw_mod.OpwParameters(
            *(r.number(o, k, "opw") for k in ("a1", "a2", "b", "c1", "c2", "c3", "c4")),
            signs=tuple(signs), offsets=tuple(np.radians(r.vector(o, "offsets_deg", n, "opw"))))
        if n != 6:
            raise r.fail("opw", f"needs a 6-joint arm, {name} has {n}")
        _check_opw_matches_urdf(r, par, model, flange_id, q_min, q_max)

    return RobotDescription(
        name=name, description=str(doc.get("description", name)), source=path, urdf=urdf,
        joint_names=tuple(joints), model=model, flange_frame=flange_frame,
        q_min=_frozen(q_min), q_max=_frozen(q_max), v_max=_frozen(v_max), tau_max=_frozen(tau_max),
        a_max=_frozen(a_max), j_max=_frozen(j_max), q_home=_frozen(q_home),
        tool=tool, tool_name=str(tool_node.get("name", "tool")), payload=payload, drives=drives, opw=par,
    )
