"""Seam sensor descriptions and the world seam a simulated sensor measures.

    from drives.sensors import SensorDescription, WorldSeam, DEFAULT_SENSOR
    desc = SensorDescription.from_yaml(DEFAULT_SENSOR)     # SensorDescriptionError('file:line: ...')
    seam = WorldSeam(points, valid, quality)               # N×3 m world, N bool, N 0..1
    cut = seam.cut(measuring_frame, desc.field_of_view)    # the laser plane ∩ the seam polyline

The description files live beside this module (``laser_seam.yaml`` is the default sensor).
"""
from pathlib import Path

from .description import FieldOfView, Mounting, SensorDescription, SensorDescriptionError
from .world_seam import Cut, WorldSeam, WorldSeamError

DEFAULT_SENSOR = Path(__file__).resolve().with_name("laser_seam.yaml")

__all__ = ["Cut", "DEFAULT_SENSOR", "FieldOfView", "Mounting", "SensorDescription", "SensorDescriptionError",
           "WorldSeam", "WorldSeamError"]
