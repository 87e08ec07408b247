"""Where the recordings nobody here made are (ROS 1/2 bags, damaged ones, laser profiles, a CAN log): the folder in
$HIL_SHARED_RECORDINGS, else ``shared/recordings`` beside the checkout, else the workplace's /work/shared/recordings.
The tests that read them fail, not skip, when none is there (each names the file it did not find): they are the
project's test inputs."""
from __future__ import annotations

import os
from pathlib import Path


def _find() -> Path:
    given = os.environ.get("HIL_SHARED_RECORDINGS")
    if given:
        return Path(given)
    for place in (Path(__file__).resolve().parents[2] / "shared" / "recordings", Path("/work/shared/recordings")):
        if place.is_dir():
            return place
    return Path("/work/shared/recordings")


SHARED = _find()

