"""A seam recording made along a weld program: what the torch's sensor would have seen on every arc-on seam.

Each seam is recorded from its run-in on (the Cartesian moves just before the arc goes on), so the sensor has
seen the seam's first look-ahead when the weld starts. The seam description's path position s runs along the
seams one after the other, with a gap of SEAM_GAP between them, so two seams do not share their deviations.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from drives.sensors import DEFAULT_SENSOR, SensorDescription

SEAM_GAP = 0.05          # m of s between the end of one seam and the start of the next


def program_sensor_path(nominal, sensor: SensorDescription):
    """One SensorPath over every arc-on stretch of the nominal path, s continuing from seam to seam."""
    from gateway.recordings import SensorPath
    arcs = nominal.arc_on()
    if not arcs:
        from .nominal import NominalPathError
        raise NominalPathError(f"{nominal.source}: the program never switches the arc on: no seam to record")
    tcp_to_meas = sensor.tcp_to_measuring(nominal.tool)
    d_first = nominal.d_range[0]
    parts, s_offset, previous_end = [], 0.0, d_first
    for arc in arcs:
        run_in = max(previous_end, arc.d0 - sensor.look_ahead - 0.01)
        path = nominal.sensor_path(tcp_to_meas, sensor.rate, interval=arc, torch=(run_in, arc.d1))
        parts.append((path, s_offset))
        s_offset += arc.length + SEAM_GAP
        previous_end = arc.d1
    t = np.concatenate([p.t for p, _ in parts])
    keep = np.concatenate([[True], np.diff(t) > 0])          # strictly increasing times across seams
    return SensorPath(t[keep], np.concatenate([p.position for p, _ in parts])[keep],
                      np.concatenate([p.orientation for p, _ in parts])[keep],
                      np.concatenate([np.asarray(p.s) + off for p, off in parts])[keep], parts[0][0].frame_id)


def make_program_recording(program_path: Path, seam_path: Path, out: Path, *, sensor_path: Path = DEFAULT_SENSOR,
                           robot=None) -> Path:
    """Write a seam recording (ROS 2 MCAP) for ``program_path`` with the seam of ``seam_path``."""
    import robots
    from gateway.motion import load_program
    from gateway.recordings import SeamDescription, make_recording
    from .nominal import NominalPath
    program = load_program(program_path)
    robot = robot or robots.load(program.robot)
    sensor = SensorDescription.from_yaml(Path(sensor_path))
    nominal = NominalPath.from_program(program, robot)
    seam = SeamDescription.from_yaml(Path(seam_path))
    return make_recording(Path(out), seam, program_sensor_path(nominal, sensor))
