"""Plant side of the HIL rig: simulated CANopen CiA-402 servo drives and the seam sensor.

``drives.SERVO_EDS`` is the servo drive's EDS; ``drives.serve(bus, nodes, robot)`` puts a plant on a bus.
"""
from pathlib import Path

SERVO_EDS = Path(__file__).with_name("eds") / "servo.eds"


def serve(bus, nodes=range(1, 7), robot="weld6", **options):
    """Put a plant of simulated drives on ``bus``; returns the started ``drives.plant.Plant`` (a context manager)."""
    from drives.plant import serve as _serve
    return _serve(bus, nodes, robot, **options)
