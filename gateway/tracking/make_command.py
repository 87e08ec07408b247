"""`hil bag make`: a seam recording along a weld program, from a seam description."""
from __future__ import annotations

import argparse
from pathlib import Path

from drives.sensors import DEFAULT_SENSOR


def add_parser(bag_subparsers) -> argparse.ArgumentParser:
    p = bag_subparsers.add_parser(
        "make", help="make a seam recording (ROS 2 MCAP) along a weld program from a seam description",
        description="Make a seam recording as the torch's laser sensor would have taken it along the program's "
                    "arc-on seams (each from its run-in on): the seam's lateral/height deviation along the path, "
                    "sensor noise, spatter outliers, dropouts and latency from the seam description (YAML, see "
                    "gateway/tracking/data/weld_fillets_seam.yaml), sensor poses and ground truth included.")
    p.add_argument("program", help="weld program (YAML)")
    p.add_argument("seam", help="seam description (YAML)")
    p.add_argument("--out", required=True, help="the recording to write (a .mcap file or a new folder)")
    p.add_argument("--sensor", default=str(DEFAULT_SENSOR), help="seam sensor description (default: the shipped one)")
    p.set_defaults(fn=run)
    return p


def run(args) -> int:
    from .program_recording import make_program_recording
    out = make_program_recording(Path(args.program), Path(args.seam), Path(args.out), sensor_path=Path(args.sensor))
    from gateway.recordings import read_seam
    track = read_seam(out)
    print(f"{len(track)} seam frames ({track.valid_fraction:.0%} valid) written to {out}")
    return 0
