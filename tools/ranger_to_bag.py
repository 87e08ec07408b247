#!/usr/bin/env python3
"""Convert SICK Ranger E55 profiles (iCon Hi3D buffer: .dat + .xml) into a ROS 2 MCAP bag of
sensor_msgs/PointCloud2 profiles in the seam sensor's measuring frame, so that the laser-profile path
(gateway.recordings.read_seam with an extractor) can be run end to end on real data.

The buffer is uncalibrated: columns and rows are sensor pixels. The geometry assumed (pitch per column
and per row, origins, directions) is set by the options below and written into the bag's custom data;
see gateway/recordings/ranger.py for the layout and the conventions.

    python tools/ranger_to_bag.py /work/shared/recordings/laser_profiles/sick_ranger_e55__weld_test_buff.dat out_bag
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from gateway.recordings.errors import RecordingError
from gateway.recordings.ranger import RangerGeometry, read_ranger, write_profile_bag


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("buffer", type=Path, help="the .dat (or .xml) of the iCon buffer")
    ap.add_argument("out", type=Path, help="bag folder to create (must not exist)")
    ap.add_argument("--column-pitch-mm", type=float, default=0.1, help="lateral mm per sensor column (0.1)")
    ap.add_argument("--row-pitch-mm", type=float, default=0.1, help="height mm per sensor row (0.1)")
    ap.add_argument("--center-column", type=float, default=None,
                    help="sensor column at lateral 0 (default: middle of the .xml's field of view)")
    ap.add_argument("--center-row", type=float, default=None,
                    help="sensor row at height 0 (default: middle of the .xml's field of view)")
    ap.add_argument("--flip-lateral", action="store_true", help="columns increase to the right")
    ap.add_argument("--flip-height", action="store_true", help="rows increase towards the workpiece")
    ap.add_argument("--rate", type=float, default=100.0, help="profile rate in Hz, for the stamps (100)")
    ap.add_argument("--start", type=float, default=1.0, help="stamp of the first profile, s (1.0)")
    ap.add_argument("--topic", default="/ranger/profile")
    ap.add_argument("--frame-id", default="ranger_e55")
    args = ap.parse_args(argv)
    for name in ("column_pitch_mm", "row_pitch_mm"):
        if not getattr(args, name) > 0:
            print(f"ranger_to_bag: --{name.replace('_', '-')} must be positive", file=sys.stderr)
            return 2
    geometry = RangerGeometry(args.column_pitch_mm * 1e-3, args.row_pitch_mm * 1e-3, args.center_column,
                              args.center_row, args.flip_lateral, args.flip_height)
    try:
        scan = read_ranger(args.buffer)
        out = write_profile_bag(args.out, scan, geometry, rate_hz=args.rate, start_s=args.start,
                                topic=args.topic, frame_id=args.frame_id)
    except RecordingError as err:
        print(f"ranger_to_bag: {err}", file=sys.stderr)
        return 1
    print(f"{out}: {scan.lines} PointCloud2 profiles of {scan.range.shape[1]} columns on {args.topic}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
