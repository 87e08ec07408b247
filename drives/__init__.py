"""Plant side of the HIL rig: simulated CANopen CiA-402 servo drives and the seam sensor.

``drives.SERVO_EDS`` is the servo drive's EDS; ``drives.serve(bus, nodes, robot)`` puts a plant on a bus.
"""
from pathlib import Path

SERVO_EDS = Path(__file__).with_name("eds") / "servo.eds"
