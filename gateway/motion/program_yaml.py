"""Reading a weld program from YAML (shop units: mm, deg, mm/s) into a Program (SI).

The file is composed into PyYAML nodes rather than loaded into plain dicts, so that every value keeps
the line it was written on and every mistake is reported as 'file:line: what is wrong'. The format is
described in PROGRAM.md beside this file.
"""
from __future__ import annotations

import math
import os

import numpy as np
import yaml

from robots.yaml_text import compose

from . import so3
from .program import (
    SINGULARITY_POLICIES, ArcOff, ArcOn, CartesianLimits, Defaults, Dwell, Limits, MovC, MovJ, MovL,
    Pose, Program, ProgramError, SpeedOverride, Tool, ToolChange, WeldSchedule,
)

MM = 1e-3
DEG = math.pi / 180.0
WIRE_FEED = 1.0 / 60.0   # m/min -> m/s

_STR = "tag:yaml.org,2002:str"
_INT = "tag:yaml.org,2002:int"
_FLOAT = "tag:yaml.org,2002:float"
_NULL = "tag:yaml.org,2002:null"


class _Reader:
    """Typed access to composed YAML nodes, raising ProgramError with the node's line."""

    def __init__(self, source: str):
        self.source = source
        self._constructor = yaml.constructor.SafeConstructor()

    def fail(self, node, text: str) -> ProgramError:
        return ProgramError(f"{self.source}:{node.start_mark.line + 1}: {text}")

    @staticmethod
    def _describe(node) -> str:
        if isinstance(node, yaml.MappingNode):
            return "a mapping"
        if isinstance(node, yaml.SequenceNode):
            return "a list"
        if node.tag == _NULL:
            return "nothing"
        return repr(node.value)

    def mapping(self, node, where: str, known: tuple, required: tuple = ()) -> dict:
        if not isinstance(node, yaml.MappingNode):
            raise self.fail(node, f"{where}: expected a mapping, got {self._describe(node)}")
        out = {}
        for key_node, value_node in node.value:
            if not isinstance(key_node, yaml.ScalarNode) or key_node.tag != _STR:
                raise self.fail(key_node, f"{where}: keys must be names, got {self._describe(key_node)}")
            key = key_node.value
            if key not in known:
                raise self.fail(key_node, f"{where}: unknown key '{key}' (known: {', '.join(known)})")
            if key in out:
                raise self.fail(key_node, f"{where}: key '{key}' given twice")
            out[key] = value_node
        for key in required:
            if key not in out:
                raise self.fail(node, f"{where}: missing '{key}'")
        return out

    def number(self, node, where: str, unit: str = "", positive: bool = False,
               nonnegative: bool = False, maximum: float | None = None) -> float:
        if not isinstance(node, yaml.ScalarNode) or node.tag not in (_INT, _FLOAT):
            raise self.fail(node, f"{where}: expected a number, got {self._describe(node)}")
        value = float(self._constructor.construct_object(node))
        shown = f"{node.value}{' ' + unit if unit else ''}"
        if not math.isfinite(value):
            raise self.fail(node, f"{where} {shown} is not a finite number")
        if positive and not value > 0:
            raise self.fail(node, f"{where} {shown} must be > 0")
        if nonnegative and value < 0:
            raise self.fail(node, f"{where} {shown} must be >= 0")
        if maximum is not None and value > maximum:
            raise self.fail(node, f"{where} {shown} must be <= {maximum:g}{' ' + unit if unit else ''}")
        return value

    def vector(self, node, where: str, n: int | None, unit: str = "") -> np.ndarray:
        if not isinstance(node, yaml.SequenceNode):
            raise self.fail(node, f"{where}: expected a list of numbers, got {self._describe(node)}")
        if n is not None and len(node.value) != n:
            raise self.fail(node, f"{where}: expected {n} numbers, got {len(node.value)}")
        if not node.value:
            raise self.fail(node, f"{where}: empty list")
        return np.array([self.number(item, where, unit) for item in node.value])

    def name(self, node, where: str) -> str:
        if not isinstance(node, yaml.ScalarNode) or node.tag != _STR or not node.value.strip():
            raise self.fail(node, f"{where}: expected a name, got {self._describe(node)}")
        return node.value

    def choice(self, node, where: str, options: tuple) -> str:
        value = self.name(node, where)
        if value not in options:
            raise self.fail(node, f"{where}: '{value}' is not one of {', '.join(options)}")
        return value


def load_program(path) -> Program:
    """Read and validate a program file; raises ProgramError naming the file and line of a mistake."""
    source = os.path.basename(str(path))
    try:
        with open(path, "r", encoding="utf-8") as f:
            text = f.read()
    except OSError as e:
        raise ProgramError(f"{path}: cannot read the program: {e.strerror or e}") from None
    return parse_program(text, source)


def parse_program(text: str, source: str = "<program>") -> Program:
    """Parse program text; `source` is the name used in messages."""
    root = compose(text, source, ProgramError)
    if root is None:
        raise ProgramError(f"{source}:1: the file is empty")
    rd = _Reader(source)
    top = rd.mapping(root, "program file",
                     ("program", "robot", "defaults", "tools", "tool", "instructions"),
                     ("program", "robot", "defaults", "instructions"))
    name = rd.name(top["program"], "program")
    robot = rd.name(top["robot"], "robot")
    defaults = _defaults(rd, top["defaults"])
    tools = _tools(rd, top["tools"]) if "tools" in top else {}
    tool = None
    if "tool" in top:
        tool = _tool_ref(rd, top["tool"], "tool", tools)
    seq = top["instructions"]
    if not isinstance(seq, yaml.SequenceNode) or not seq.value:
        raise rd.fail(seq, "instructions: expected a non-empty list of instructions")
    instructions = tuple(_instruction(rd, item, defaults, tools) for item in seq.value)
    program = Program(name=name, robot=robot, defaults=defaults, tool=tool,
                      instructions=instructions, source=source, tools=tools)
    _check_sequence(program)
    return program


def _limits(rd: _Reader, node, where: str, unit: str, scale: float) -> Limits:
    m = rd.mapping(node, where, ("velocity", "acceleration", "jerk"), ("velocity", "acceleration", "jerk"))
    return Limits(
        velocity=rd.number(m["velocity"], f"{where}.velocity", f"{unit}/s", positive=True) * scale,
        acceleration=rd.number(m["acceleration"], f"{where}.acceleration", f"{unit}/s²", positive=True) * scale,
        jerk=rd.number(m["jerk"], f"{where}.jerk", f"{unit}/s³", positive=True) * scale,
    )


def _defaults(rd: _Reader, node) -> Defaults:
    m = rd.mapping(node, "defaults", ("linear", "angular", "joint_speed", "on_singularity"),
                   ("linear", "angular"))
    cart = CartesianLimits(linear=_limits(rd, m["linear"], "defaults.linear", "mm", MM),
                           angular=_limits(rd, m["angular"], "defaults.angular", "deg", DEG))
    joint_speed = 1.0
    if "joint_speed" in m:
        joint_speed = rd.number(m["joint_speed"], "defaults.joint_speed", "%", positive=True, maximum=100) / 100
    policy = "refuse"
    if "on_singularity" in m:
        policy = rd.choice(m["on_singularity"], "defaults.on_singularity", SINGULARITY_POLICIES)
    return Defaults(cartesian=cart, joint_speed=joint_speed, on_singularity=policy)


def _pose(rd: _Reader, node, where: str) -> Pose:
    m = rd.mapping(node, where, ("xyz", "rpy", "quat"), ("xyz",))
    p = rd.vector(m["xyz"], f"{where}.xyz", 3, "mm") * MM
    if ("rpy" in m) == ("quat" in m):
        raise rd.fail(node, f"{where}: give the orientation as exactly one of 'rpy' (deg) or 'quat' (w, x, y, z)")
    if "rpy" in m:
        R = so3.rpy_to_matrix(rd.vector(m["rpy"], f"{where}.rpy", 3, "deg") * DEG)
    else:
        qm = rd.mapping(m["quat"], f"{where}.quat", ("w", "x", "y", "z"), ("w", "x", "y", "z"))
        w, x, y, z = (rd.number(qm[k], f"{where}.quat.{k}") for k in ("w", "x", "y", "z"))
        norm = math.sqrt(w * w + x * x + y * y + z * z)
        if abs(norm - 1.0) > 1e-3:
            raise rd.fail(m["quat"], f"{where}.quat: norm {norm:.6g} is not 1 (a unit quaternion is expected)")
        R = so3.quat_to_matrix(w, x, y, z)
    return Pose(p=p, R=R)


def _tools(rd: _Reader, node) -> dict:
    if not isinstance(node, yaml.MappingNode) or not node.value:
        raise rd.fail(node, "tools: expected a mapping of tool names to frames")
    names = tuple(k.value for k, _ in node.value if isinstance(k, yaml.ScalarNode))
    m = rd.mapping(node, "tools", names)
    return {name: Tool(name=name, frame=_pose(rd, value, f"tools.{name}")) for name, value in m.items()}


def _tool_ref(rd: _Reader, node, where: str, tools: dict) -> Tool:
    name = rd.name(node, where)
    if name not in tools:
        known = ", ".join(tools) if tools else "none defined"
        raise rd.fail(node, f"{where}: unknown tool '{name}' (tools: {known})")
    return tools[name]


_KINDS = ("MOVJ", "MOVL", "MOVC", "ARC_ON", "ARC_OFF", "DWELL", "TOOL", "SPEED")


def _instruction(rd: _Reader, item, defaults: Defaults, tools: dict):
    if isinstance(item, yaml.ScalarNode) and item.tag == _STR:
        kind, body = item.value, None
    elif isinstance(item, yaml.MappingNode) and len(item.value) == 1:
        key, body = item.value[0]
        if not isinstance(key, yaml.ScalarNode) or key.tag != _STR:
            raise rd.fail(item, "instruction: expected a name such as MOVL")
        kind = key.value
        if body.tag == _NULL:
            body = None
    else:
        raise rd.fail(item, "instruction: expected one of "
                            f"{', '.join(_KINDS)} (a name, or a name with its parameters)")
    line = item.start_mark.line + 1
    if kind not in _KINDS:
        raise rd.fail(item, f"unknown instruction '{kind}' (known: {', '.join(_KINDS)})")
    if body is None and kind not in ("ARC_OFF",):
        raise rd.fail(item, f"{kind}: parameters missing")
    if kind == "ARC_OFF":
        if body is not None and not (isinstance(body, yaml.MappingNode) and not body.value):
            raise rd.fail(body, "ARC_OFF: takes no parameters")
        return ArcOff(line=line)
    if kind == "DWELL":
        return Dwell(line=line, duration=rd.number(body, "DWELL: duration", "s", positive=True))
    if kind == "SPEED":
        return SpeedOverride(line=line, fraction=rd.number(body, "SPEED: override", "%", positive=True,
                                                                  maximum=100) / 100)
    if kind == "TOOL":
        return ToolChange(line=line, tool=_tool_ref(rd, body, "TOOL", tools))
    if kind == "ARC_ON":
        m = rd.mapping(body, "ARC_ON", ("current", "voltage", "wire_feed"), ("current", "voltage", "wire_feed"))
        return ArcOn(line=line, schedule=WeldSchedule(
            current=rd.number(m["current"], "ARC_ON: current", "A", positive=True),
            voltage=rd.number(m["voltage"], "ARC_ON: voltage", "V", positive=True),
            wire_feed=rd.number(m["wire_feed"], "ARC_ON: wire_feed", "m/min", positive=True) * WIRE_FEED))
    if kind == "MOVJ":
        m = rd.mapping(body, "MOVJ", ("joints", "pose", "speed"))
        if ("joints" in m) == ("pose" in m):
            raise rd.fail(body, "MOVJ: give exactly one of 'joints' (deg) or 'pose'")
        joints = rd.vector(m["joints"], "MOVJ: joints", None, "deg") * DEG if "joints" in m else None
        pose = _pose(rd, m["pose"], "MOVJ: pose") if "pose" in m else None
        speed = None
        if "speed" in m:
            speed = rd.number(m["speed"], "MOVJ: speed", "%", positive=True, maximum=100) / 100
        return MovJ(line=line, joints=joints, pose=pose, speed=speed)
    # MOVL / MOVC
    keys = ("pose", "speed", "zone", "on_singularity") + (("via",) if kind == "MOVC" else ())
    required = ("pose", "speed") + (("via",) if kind == "MOVC" else ())
    m = rd.mapping(body, kind, keys, required)
    vmax = defaults.cartesian.linear.velocity
    speed = rd.number(m["speed"], f"{kind}: speed", "mm/s", positive=True) * MM
    if speed > vmax * (1 + 1e-12):
        raise rd.fail(m["speed"], f"{kind}: speed {m['speed'].value} mm/s exceeds defaults.linear.velocity "
                                  f"{vmax / MM:g} mm/s")
    zone = rd.number(m["zone"], f"{kind}: zone", "mm", nonnegative=True) * MM if "zone" in m else 0.0
    policy = rd.choice(m["on_singularity"], f"{kind}: on_singularity", SINGULARITY_POLICIES) \
        if "on_singularity" in m else None
    pose = _pose(rd, m["pose"], f"{kind}: pose")
    if kind == "MOVL":
        return MovL(line=line, pose=pose, speed=speed, zone=zone, on_singularity=policy)
    via = rd.vector(m["via"], "MOVC: via", 3, "mm") * MM
    if np.linalg.norm(via - pose.p) < 1e-6:
        raise rd.fail(m["via"], "MOVC: via point coincides with the end point")
    return MovC(line=line, via=via, pose=pose, speed=speed, zone=zone, on_singularity=policy)


def _check_sequence(program: Program) -> None:
    """Rules that concern the order of instructions, not one instruction alone."""
    arc_on = None
    ins = program.instructions
    for i, step in enumerate(ins):
        if isinstance(step, ArcOn):
            if arc_on is not None:
                raise program.error(step, f"the arc is already on (ARC_ON at line {arc_on.line})")
            arc_on = step
        elif isinstance(step, ArcOff):
            if arc_on is None:
                raise program.error(step, "the arc is not on")
            arc_on = None
        elif isinstance(step, MovJ) and arc_on is not None:
            raise program.error(step, f"joint move while the arc is on (ARC_ON at line {arc_on.line}); "
                                      "weld with MOVL or MOVC")
        elif isinstance(step, ToolChange) and arc_on is not None:
            raise program.error(step, f"tool change while the arc is on (ARC_ON at line {arc_on.line})")
        if isinstance(step, (MovL, MovC)) and step.zone > 0:
            nxt = ins[i + 1] if i + 1 < len(ins) else None
            if not isinstance(nxt, MovL):
                after = f"{nxt.kind} at line {nxt.line}" if nxt is not None else "the end of the program"
                raise program.error(step, f"zone {step.zone / MM:g} mm needs a MOVL right after it to blend into "
                                          f"(next is {after})")
            if isinstance(step, MovC):
                raise program.error(step, "zone on a MOVC is not supported (blends join two MOVL lines)")
    if arc_on is not None:
        raise program.error(arc_on, "the arc is switched on and never off (ARC_OFF missing)")
