"""Exceptions of the recordings package: each message is one line naming the file (or place) and the problem."""
from __future__ import annotations


class RecordingError(ValueError):
    """A recording that cannot be read as asked: damaged, unknown, implausible. One line for the user."""


class SeamRecordingError(RecordingError):
    """A recording that opens but holds no seam data (no seam frames, no usable laser profiles)."""


class SeamDescriptionError(RecordingError):
    """A seam description (YAML or dict) that is invalid; the message names the file and line."""


class SensorPathError(ValueError):
    """A sensor path (capture times and poses) that is inconsistent."""
