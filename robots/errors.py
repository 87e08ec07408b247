"""Exceptions of the robots package: one class per kind of failure, each message one line."""


class RobotError(ValueError):
    """A robot description or a value given to a robot model is wrong (names the file or value and the fault)."""


class IKError(RobotError):
    """No joint solution for a pose: the message starts with the reason ("unreachable: ...",
    "outside joint limits: ...", "did not converge: ...")."""


class SingularityError(IKError):
    """The Jacobian is (too close to) singular to map a Cartesian velocity to joint velocities."""
