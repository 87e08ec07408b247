"""Seam recordings: reading ROS bags, the seam-frame type, laser-profile extractors, making recordings.

Reading::

    from gateway.recordings import open_recording, info, read_seam
    print(info(path))                      # per-topic counts, rates, gaps, time going backwards, skipped
    track = read_seam(path)                # SeamTrack: t, lateral, height, quality, valid, ... (+ pose, truth)

Making::

    from gateway.recordings import SeamDescription, SensorPath, make_recording
    desc = SeamDescription.from_yaml("seam.yaml")
    poses = SensorPath(t, positions, quaternions_xyzw, s)      # capture poses along the nominal path
    make_recording(Path("out_bag"), desc, poses)

Errors are RecordingError (damaged, implausible), SeamRecordingError (no seam data),
SeamDescriptionError (bad description, with file:line), SensorPathError; all one line.
The message type is ``hil_msgs/msg/SeamFrame`` (``msg/SeamFrame.msg``, conventions documented there);
the extractors are documented in ``EXTRACTORS.md``.
"""
from .bag import Channel, Message, Recording, Skipped, open_recording
from .description import Polyline, Ramp, SeamDescription, SensorModel, Sine, Step
from .errors import RecordingError, SeamDescriptionError, SeamRecordingError, SensorPathError
from .fillet import FilletExtractor, FilletParams
from .groove import GrooveExtractor, GrooveParams
from .info import BagInfo, TopicStats, info
from .make import make_recording, simulate_frames
from .msgtypes import SEAM_FRAME, JointType, seam_frame_definition, typestore
from .profiles import Profile, ProfileDecoder, ProfileGeometry
from .ranger import RangerFormatError, RangerGeometry, RangerScan, read_ranger, write_profile_bag
from .seam import read_seam
from .seampoint import SeamPoint
from .sensor_path import SensorPath
from .track import SanityLimits, SeamTrack, SeamTruth

__all__ = [
    "BagInfo", "Channel", "FilletExtractor", "FilletParams", "GrooveExtractor", "GrooveParams", "JointType",
    "Message", "Polyline", "Profile", "ProfileDecoder", "ProfileGeometry", "Ramp", "RangerFormatError",
    "RangerGeometry", "RangerScan", "Recording", "RecordingError", "SEAM_FRAME", "SanityLimits",
    "SeamDescription", "SeamDescriptionError", "SeamPoint", "SeamRecordingError", "SeamTrack", "SeamTruth",
    "SensorModel", "SensorPath", "SensorPathError", "Sine", "Skipped", "Step", "TopicStats", "info",
    "make_recording", "open_recording", "read_ranger", "read_seam", "seam_frame_definition",
    "simulate_frames", "typestore", "write_profile_bag",
]
