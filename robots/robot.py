"""Robot: the constant model of one robot with its tool and payload (Pinocchio's Model side).

Workspaces that a step writes (Kinematics, Dynamics) are made from it, one per thread.
"""
from __future__ import annotations

import numpy as np
import pinocchio as pin

from .description import Payload, RobotDescription
from .drivetrain import DriveTrain
from .errors import RobotError
from .opw import OpwParameters
from .pose import Pose

TCP_FRAME = "tcp"


class Robot:
    """A robot model: geometry, limits, drive trains, tool and payload. Built once, never modified.

    Arrays are read-only, in rad, rad/s, rad/s², rad/s³ (joint order = joint_names = drive order).
    """

    def __init__(self, desc: RobotDescription, tool: Pose | None = None, payload: Payload | None = None,
                 tool_name: str | None = None):
        self._desc = desc
        self.name: str = desc.name
        self.description: str = desc.description
        self.joint_names: tuple[str, ...] = desc.joint_names
        self.n: int = len(desc.joint_names)
        self.q_min, self.q_max = desc.q_min, desc.q_max
        self.v_max, self.a_max, self.j_max = desc.v_max, desc.a_max, desc.j_max
        self.tau_max = desc.tau_max          # N·m, peak link torque (URDF effort)
        self.q_home = desc.q_home
        self.tool: Pose = desc.tool if tool is None else tool
        self.tool_name: str = tool_name or (desc.tool_name if tool is None else "tool")
        self.payload: Payload = desc.payload if payload is None else payload
        self.drives: tuple[DriveTrain, ...] = desc.drives
        self.opw: OpwParameters | None = desc.opw
        self.model: pin.Model = self._build_model()
        self.flange_frame_id: int = self.model.getFrameId(desc.flange_frame)
        self.tcp_frame_id: int = self.model.getFrameId(TCP_FRAME)

    def _build_model(self) -> pin.Model:
        model = pin.Model(self._desc.model)   # a copy: the description's bare model stays as read
        flange = model.frames[model.getFrameId(self._desc.flange_frame)]
        joint = flange.parentJoint
        load = pin.Inertia(self.payload.mass, np.array(self.payload.com), np.array(self.payload.inertia))
        model.inertias[joint] = model.inertias[joint] + flange.placement.act(load)
        tcp = flange.placement * self.tool.to_se3()
        model.addFrame(pin.Frame(TCP_FRAME, joint, model.getFrameId(self._desc.flange_frame), tcp,
                                 pin.FrameType.OP_FRAME))
        return model

    # --- derived models ----------------------------------------------------------------------------------
    def with_tool(self, pose: Pose, name: str = "tool") -> "Robot":
        """The same robot with another tool (flange → TCP); the payload stays (give the tool's mass with
        with_payload)."""
        if not isinstance(pose, Pose):
            raise RobotError(f"with_tool needs a robots.Pose (flange → TCP), got {type(pose).__name__}")
        return Robot(self._desc, tool=pose, payload=self.payload, tool_name=name)

    def with_payload(self, mass: float, com, inertia) -> "Robot":
        """The same robot carrying another payload instead of the current one.

        mass in kg, com (3,) in m in the flange frame, inertia (3, 3) or (ixx iyy izz ixy ixz iyz) in kg·m² about
        the COM in flange axes."""
        return Robot(self._desc, tool=self.tool, payload=Payload.checked(mass, com, inertia), tool_name=self.tool_name)

    # --- workspaces --------------------------------------------------------------------------------------
    def kinematics(self):
        from .kinematics import Kinematics
        return Kinematics(self)

    def dynamics(self):
        from .dynamics import Dynamics
        return Dynamics(self)

    # --- helpers -----------------------------------------------------------------------------------------
    @property
    def source(self):
        return self._desc.source

    def within_limits(self, q, tol: float = 1e-9) -> bool:
        q = np.asarray(q, dtype=float)
        return bool(np.all(q >= self.q_min - tol) and np.all(q <= self.q_max + tol))

    def __repr__(self) -> str:
        return (f"Robot({self.name!r}, n={self.n}, tool={self.tool_name!r}, payload={self.payload.mass:g} kg, "
                f"opw={'yes' if self.opw else 'no'})")
