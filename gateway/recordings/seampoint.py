"""What an extractor returns for one profile."""
from __future__ import annotations

from dataclasses import dataclass, field

from .msgtypes import JointType


@dataclass(frozen=True)
class SeamPoint:
    """The seam found in one profile, in the measuring frame (m); ``reason`` says why it is invalid."""
    valid: bool
    lateral: float
    height: float
    quality: float            # 0..1
    joint_type: JointType
    gap: float                # m (see SeamFrame.msg)
    reason: str = ""
    detail: dict = field(default_factory=dict, compare=False, repr=False)   # fitted lines etc., for plots

    @classmethod
    def invalid(cls, joint_type: JointType, reason: str) -> "SeamPoint":
        return cls(False, float("nan"), float("nan"), 0.0, joint_type, 0.0, reason)
