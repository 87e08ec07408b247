"""Robot descriptions, kinematics and dynamics.

    import robots
    robot = robots.load("weld6")          # the constant model, cached per name
    kin, dyn = robot.kinematics(), robot.dynamics()   # workspaces, one per thread
    q = kin.ik(kin.fk(robot.q_home), q_near=robot.q_home)

A robot lives in robots/<name>/<name>.yaml (drive trains, OPW geometry, limits URDF cannot hold, tool, payload)
beside the URDF it names. SI units throughout: m, rad, s, kg, N·m.
"""
from __future__ import annotations

import threading
from pathlib import Path

from .description import Payload, RobotDescription, read
from .drivetrain import INT32_MAX, DriveTrain, Friction, Motor
from .dynamics import Dynamics
from .errors import IKError, RobotError, SingularityError
from .kinematics import Kinematics, Singularity
from .opw import OpwParameters
from .pose import Pose
from .robot import Robot

__all__ = [
    "available", "load", "load_file", "Robot", "Pose", "Payload", "Kinematics", "Dynamics", "Singularity",
    "DriveTrain", "Motor", "Friction", "OpwParameters", "RobotDescription", "RobotError", "IKError",
    "SingularityError", "INT32_MAX",
]

_HERE = Path(__file__).resolve().parent
_cache: dict[str, Robot] = {}
_lock = threading.Lock()


def available() -> list[str]:
    """Names of the robots shipped in this package."""
    return sorted(p.name for p in _HERE.iterdir() if p.is_dir() and (p / f"{p.name}.yaml").is_file())


def load(name: str) -> Robot:
    """The robot called name (built once, then the same object); RobotError if there is none."""
    with _lock:
        robot = _cache.get(name)
        if robot is None:
            names = available()
            if name not in names:
                raise RobotError(f"unknown robot {name!r}: available are {', '.join(names) or 'none'}")
            robot = _cache[name] = Robot(read(_HERE / name / f"{name}.yaml"))
        return robot


def load_file(path) -> Robot:
    """A robot from a description file anywhere (not cached); RobotError naming the fault."""
    return Robot(read(Path(path)))
