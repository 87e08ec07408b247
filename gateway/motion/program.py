"""The weld program as data: instructions, limits, tools, weld schedules (SI units throughout).

A Program is the model (built once by the loader, never changed); its execution state lives in the
runner. Every instruction keeps the line of the file it came from, so that whatever goes wrong later,
in the planner or mid-move, can name that line.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar, Optional, Union

import numpy as np


class ProgramError(ValueError):
    """A program that cannot be run as written; the message is one line: 'file:line: what is wrong'."""


@dataclass(frozen=True)
class Limits:
    """Velocity, acceleration and jerk bounds of one quantity (m or rad based)."""
    velocity: float
    acceleration: float
    jerk: float

    def scaled_velocity(self, k: float) -> "Limits":
        return Limits(self.velocity * k, self.acceleration, self.jerk)


@dataclass(frozen=True)
class CartesianLimits:
    """TCP limits: linear (m/s, m/s², m/s³) and angular (rad/s, rad/s², rad/s³)."""
    linear: Limits
    angular: Limits


SINGULARITY_POLICIES = ("refuse", "movj")


@dataclass(frozen=True)
class Defaults:
    cartesian: CartesianLimits
    joint_speed: float = 1.0          # fraction of the robot's joint velocity limits for MOVJ
    on_singularity: str = "refuse"    # what a MOVL/MOVC through a wrist singularity does


@dataclass(frozen=True, eq=False)
class Pose:
    """A frame in the world (or a tool frame on the flange): position (m), rotation matrix."""
    p: np.ndarray
    R: np.ndarray


@dataclass(frozen=True, eq=False)
class Tool:
    """Tool centre point relative to the flange."""
    name: str
    frame: Pose


@dataclass(frozen=True)
class WeldSchedule:
    """What the arc is asked for; the gateway carries it, the power source is not simulated."""
    current: float      # A
    voltage: float      # V
    wire_feed: float    # m/s


@dataclass(frozen=True, eq=False)
class Instruction:
    kind: ClassVar[str] = ""
    line: int


@dataclass(frozen=True, eq=False)
class MovJ(Instruction):
    """Joint-space move to joints (rad) or to a TCP pose (solved on the branch nearest the start)."""
    kind: ClassVar[str] = "MOVJ"
    joints: Optional[np.ndarray] = None
    pose: Optional[Pose] = None
    speed: Optional[float] = None     # fraction of the joint velocity limits; None: defaults.joint_speed


@dataclass(frozen=True, eq=False)
class MovL(Instruction):
    """Straight line to a pose at a travel speed (m/s); zone (m) > 0 blends into the next move."""
    kind: ClassVar[str] = "MOVL"
    pose: Pose = None
    speed: float = 0.0
    zone: float = 0.0
    on_singularity: Optional[str] = None   # None: defaults.on_singularity


@dataclass(frozen=True, eq=False)
class MovC(Instruction):
    """Circular arc from the current position through `via` (m) to the pose."""
    kind: ClassVar[str] = "MOVC"
    via: np.ndarray = None
    pose: Pose = None
    speed: float = 0.0
    zone: float = 0.0
    on_singularity: Optional[str] = None


@dataclass(frozen=True, eq=False)
class ArcOn(Instruction):
    kind: ClassVar[str] = "ARC_ON"
    schedule: WeldSchedule = None


@dataclass(frozen=True, eq=False)
class ArcOff(Instruction):
    kind: ClassVar[str] = "ARC_OFF"


@dataclass(frozen=True, eq=False)
class Dwell(Instruction):
    kind: ClassVar[str] = "DWELL"
    duration: float = 0.0   # s


@dataclass(frozen=True, eq=False)
class ToolChange(Instruction):
    kind: ClassVar[str] = "TOOL"
    tool: Tool = None


@dataclass(frozen=True, eq=False)
class SpeedOverride(Instruction):
    """Scales the speed of the moves that follow (travel speed and MOVJ joint speed)."""
    kind: ClassVar[str] = "SPEED"
    fraction: float = 1.0


Move = Union[MovJ, MovL, MovC]
CARTESIAN_MOVES = (MovL, MovC)


@dataclass(frozen=True, eq=False)
class Program:
    name: str
    robot: str
    defaults: Defaults
    tool: Optional[Tool]             # None: the robot description's own tool
    instructions: tuple
    source: str = "<program>"        # file name used in messages
    tools: dict = field(default_factory=dict)

    def where(self, line: int) -> str:
        return f"{self.source}:{line}"

    def error(self, instruction: Instruction, text: str) -> ProgramError:
        return ProgramError(f"{self.where(instruction.line)}: {instruction.kind}: {text}")
