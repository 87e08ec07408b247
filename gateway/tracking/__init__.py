"""Seam tracking: sensor frames -> world seam points -> a queue by path distance -> filtered correction.

    from gateway.tracking import (NominalPath, SeamFrameDecoder, SeamTracker, TrackerConfig, TrueSeam,
                                  sync_sensor_clock, world_seam_from_track)
    nominal = NominalPath.from_program(program, robot)              # dry run, d -> pose, timing, arc-on
    tracker = SeamTracker(nominal, sensor_description, TrackerConfig(mode="queue"), cycle=1e-3)
    decoder = SeamFrameDecoder(sensor_description.node_id).listen(master)

Per cycle: ``tracker.correction()`` before ``runner.step``, ``tracker.observe(fb.t, tcp_estimate, cmd)`` and
``tracker.add_frames(decoder.take())`` after it; ``tracker.stop_reason`` asks for a controlled stop.
Figures: ``TrueSeam.from_track(track).errors(t, tcp_actual, mask=arc_on).to_dict()``.
TRACKING.md beside this file explains the filter, the step limit and the figures.
"""
from pathlib import Path

from .frames import SeamFrameDecoder, SeamFrameError, SensorFrame, sync_sensor_clock
from .metrics import ErrorFigures, MetricsError, SeamErrors, TrueSeam
from .nominal import ArcInterval, NominalPath, NominalPathError
from .pose_history import PoseHistory, tcp_from_encoders
from .seam_queue import Estimate, QueueOptions, SeamQueue
from .setup import SeamSetup
from .tracker import MODES, SeamTracker, TraceRow, TrackerConfig, TrackerError, TrackerStats
from .world_seam import WorldSeamSourceError, nominal_capture_poses, world_seam_from_track

DATA = Path(__file__).resolve().parent / "data"
DEFAULT_RECORDING = DATA / "weld_fillets_seam"     # a rosbag2 folder, made from weld_fillets_seam.yaml by `hil bag make`

__all__ = [
    "DATA", "DEFAULT_RECORDING",
    "ArcInterval", "ErrorFigures", "Estimate", "MODES", "MetricsError", "NominalPath", "NominalPathError",
    "PoseHistory", "QueueOptions", "SeamErrors", "SeamFrameDecoder", "SeamFrameError", "SeamQueue",
    "SeamSetup", "SeamTracker", "SensorFrame", "TraceRow", "TrackerConfig", "TrackerError", "TrackerStats", "TrueSeam",
    "WorldSeamSourceError", "nominal_capture_poses", "sync_sensor_clock", "tcp_from_encoders", "world_seam_from_track",
]
