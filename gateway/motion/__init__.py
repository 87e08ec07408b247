"""Weld programs and motion: MOVJ/MOVL/MOVC with arc on/off, planned on Ruckig, one command per cycle.

    from gateway.motion import load_program, MotionRunner
    program = load_program(gateway.motion.DEMO_PROGRAM)        # ProgramError('file:line: ...') if wrong
    runner = MotionRunner(robots.load(program.robot), program, cycle=1e-3)
    runner.start(q_actual)
    cmd = runner.step(correction=None)                         # CycleCommand, until cmd.done

The program format is in PROGRAM.md beside this file.
"""
from pathlib import Path

from .program import (
    ArcOff, ArcOn, CartesianLimits, Defaults, Dwell, Limits, MovC, MovJ, MovL, Pose, Program, ProgramError,
    SpeedOverride, Tool, ToolChange, WeldSchedule,
)
from .program_yaml import load_program, parse_program

PROGRAMS = Path(__file__).resolve().parent / "programs"
DEMO_PROGRAM = PROGRAMS / "weld_demo.yaml"        # every instruction kind, blends and an arc: the motion showcase
RUN_PROGRAM = PROGRAMS / "weld_fillets.yaml"      # two tracked fillet seams: the default of `hil run`


def __getattr__(name):
    # the runner side needs robots (and pinocchio): import it when asked for, not with the program loader
    if name in ("MotionRunner", "RunnerOptions", "CycleCommand", "MotionEvent", "MoveRecord"):
        from . import runner
        return getattr(runner, name)
    if name in ("compare_sync_modes", "SyncComparison"):
        from . import compare
        return getattr(compare, name)
    raise AttributeError(f"module 'gateway.motion' has no attribute {name!r}")


__all__ = [
    "load_program", "parse_program", "Program", "ProgramError", "MovJ", "MovL", "MovC", "ArcOn", "ArcOff",
    "Dwell", "ToolChange", "SpeedOverride", "Limits", "CartesianLimits", "Defaults", "Pose", "Tool",
    "WeldSchedule", "MotionRunner", "RunnerOptions", "CycleCommand", "MotionEvent", "MoveRecord",
    "compare_sync_modes", "PROGRAMS", "DEMO_PROGRAM", "RUN_PROGRAM",
]
