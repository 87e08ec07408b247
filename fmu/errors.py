"""Exceptions of the servo FMU package; each message is one line naming what is wrong and where."""
from __future__ import annotations


class FmuError(Exception):
    """Base class of the errors raised by ``fmu``."""


class FmuBuildError(FmuError):
    """The FMU could not be built from its sources (missing tool, compiler error, missing file)."""


class ServoParameterError(FmuError, ValueError):
    """A servo parameter is unknown, out of range, or not changeable at run time."""


class ServoStepError(FmuError, ValueError):
    """A step was refused: bad input values or a communication step that is not a whole number of dt."""
