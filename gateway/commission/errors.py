"""Why a commissioning session stops: one exception class per kind, each message one line naming the node."""
from __future__ import annotations


class CommissionError(RuntimeError):
    """A session that cannot go on; ``code`` is the command's exit code."""
    code = 1


class NodeSilent(CommissionError):
    """The node does not answer (no SDO response, no boot-up)."""


class NodeRefused(CommissionError):
    """The node aborted an SDO transfer; ``abort_code`` is what it answered."""

    def __init__(self, message: str, abort_code: int):
        super().__init__(message)
        self.abort_code = abort_code


class WrongNode(CommissionError):
    """The node is not the drive the robot description says sits there (device type, gear, encoder)."""


class UnsafeToTest(CommissionError):
    """The axis is where a test could hurt it: too near an end of its range, or not holding its load."""


class DriveFault(CommissionError):
    """The drive faulted (or the master had to stop it) during a test; ``emcy_code`` when an EMCY said why."""

    def __init__(self, message: str, emcy_code: int | None = None):
        super().__init__(message)
        self.emcy_code = emcy_code


class MeasurementError(CommissionError):
    """A test whose record cannot give its figures (saturation, no settling, lost TPDOs)."""


class TuningFailed(CommissionError):
    """The target cannot be reached (refused before writing anything) or was not met after tuning."""
