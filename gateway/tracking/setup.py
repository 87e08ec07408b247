"""SeamSetup: everything a run with seam tracking needs before the first cycle, from the program, the robot,
the recording and the sensor description; one call, one line of error if any input is wrong.

    setup = SeamSetup.prepare(program, robot, "seam_bag", q_start=plant.q)
    sensor = SeamSensor(setup.sensor, setup.world, plant.robot, tool=setup.nominal.tool).attach(plant)
    tracker = setup.tracker(TrackerConfig(mode="queue"), cycle=1e-3)
    ...after the run: setup.figures(t, tcp_actual, welding)     # None without ground truth
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from drives.sensors import DEFAULT_SENSOR, SensorDescription, WorldSeam

from .metrics import MetricsError, TrueSeam
from .nominal import NominalPath
from .tracker import SeamTracker, TrackerConfig
from .world_seam import world_seam_from_track


@dataclass(frozen=True)
class SeamSetup:
    nominal: NominalPath
    sensor: SensorDescription
    track: object                     # gateway.recordings.SeamTrack
    world: WorldSeam
    truth: TrueSeam | None            # ground truth, where the recording has it
    notes: tuple[str, ...]            # what the reader and the placement assumed (one line each)

    @classmethod
    def prepare(cls, program, robot, recording, sensor=DEFAULT_SENSOR, *, q_start=None, start: float | None = None,
                topic: str | None = None, nominal: NominalPath | None = None) -> "SeamSetup":
        """Dry-run the program (unless ``nominal`` is given), read the recording, place it in the world.

        ``sensor``: a SensorDescription or the path of its file. ``start``: the nominal time (s) of the
        recording's first frame when it has no sensor poses (default: the first arc-on instant).
        Raises the readers' own one-line errors: RecordingError / SeamRecordingError (the bag),
        SensorDescriptionError, NominalPathError, WorldSeamSourceError.
        """
        from gateway.recordings import read_seam

        desc = sensor if isinstance(sensor, SensorDescription) else SensorDescription.from_yaml(Path(sensor))
        nominal = nominal or NominalPath.from_program(program, robot, q_start=q_start)
        track = read_seam(recording, topic)
        notes = list(track.notes)
        if track.pose is None:
            notes.append("sensor poses from the nominal path (the recording has none)")
        world = world_seam_from_track(track, nominal, desc.tcp_to_measuring(nominal.tool), start=start)
        try:
            truth = TrueSeam.from_track(track)
        except MetricsError:
            truth = None
            notes.append("no ground truth in the recording: no torch-to-seam figures")
        return cls(nominal, desc, track, world, truth, tuple(notes))

    def tracker(self, config: TrackerConfig | None = None, *, cycle: float = 1e-3, keep_trace: bool = False):
        return SeamTracker(self.nominal, self.sensor, config, cycle=cycle, tool=self.nominal.tool,
                           keep_trace=keep_trace)

    def figures(self, t, tcp_actual, welding) -> dict | None:
        """report.json figures (mm) of the torch-to-seam error while ``welding``, or None without truth."""
        if self.truth is None:
            return None
        try:
            return self.truth.errors(t, tcp_actual, welding).to_dict()
        except MetricsError:
            return None
