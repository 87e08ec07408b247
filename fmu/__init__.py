"""The servo-drive FMU: C sources in ``src/``, built with fmpy into a cached ``.fmu``, and ``ServoFmu``,
one simulated axis stepped once per communication cycle.

    from fmu import ServoFmu, ServoParams
    from fmu.variables import IN_MODE, IN_TARGET_POSITION, OUT_POSITION_ACTUAL, MODE_POSITION

    with ServoFmu(ServoParams(initial_link_position=0.3), name="axis1") as axis:
        axis.inputs[IN_MODE] = MODE_POSITION
        axis.inputs[IN_TARGET_POSITION] = axis.outputs[OUT_POSITION_ACTUAL] + 0.001
        axis.step(1e-3)
"""
from .build_cache import build, cache_dir
from .errors import FmuBuildError, FmuError, ServoParameterError, ServoStepError
from .params import ServoParams
from .servo import ServoFmu
from .variables import *  # noqa: F401,F403 (IN_*, OUT_*, MODE_*)

__all__ = ["build", "cache_dir", "ServoFmu", "ServoParams", "FmuError", "FmuBuildError", "ServoParameterError",
           "ServoStepError"]
