"""`hil` on bad input: one line on stderr naming what is wrong and where, a non-zero exit, never a traceback.

The recordings in ../shared/recordings are inputs nobody here made: each that is not a seam recording, and each
damaged copy, must give its own clear message from `hil run` (before anything moves)."""
import shutil
from pathlib import Path

import pytest

from gateway.cli import main
from shared_recordings import SHARED



def hil(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def assert_one_line(err: str, *words):
    lines = [ln for ln in err.strip().splitlines() if ln]
    assert len(lines) == 1, err
    assert "Traceback" not in err
    for w in words:
        assert w in lines[0], (w, lines[0])


@pytest.mark.parametrize("bag, words", [
    ("ros1/robot_localization__test1.bag", ["not a seam recording", "/imu/data"]),
    ("ros1/embag__test.bag", ["several laser-profile topics", "/luminar_pointcloud"]),
    ("rosbag2_reference/mcap__cdr_test", ["not a seam recording", "test_msgs/msg/BasicTypes"]),
    ("rosbag2_reference/sqlite3__cdr_test", ["not a seam recording"]),
    ("rosbag2_reference/mcap__wbag", ["not a seam recording", "std_msgs/msg/String"]),
    ("rosbag2_reference/mcap__bag_with_topics_and_service_events", ["not a seam recording"]),
    ("rosbag2_reference/mcap__reindex_test_bags__multiple_files", ["not a seam recording", "/chatter"]),
    ("laser_profiles/sick_ranger_e55__weld_test_buff.dat", ["not a recording", "ranger_to_bag"]),
    ("can/python-can__issue_1256.asc", ["not a recording"]),
])
def test_run_refuses_recordings_that_are_not_seam_recordings(capsys, tmp_path, bag, words):
    code, out, err = hil(capsys, "run", "--bag", str(SHARED / bag), "--out", str(tmp_path / "run"), "-q")
    assert code != 0
    assert_one_line(err, bag.split("/")[-1], *words)


def test_run_refuses_a_laser_scanner_that_is_no_seam_sensor(capsys, tmp_path):
    bag = SHARED / "ros1/sick_scan_xd__rms_1xxx_lms_1xx_movement_off.bag"
    code, out, err = hil(capsys, "run", "--bag", str(bag), "--bag-topic", "/sick_lms_1xx/scan",
                         "--out", str(tmp_path / "run"), "-q")
    assert code != 0
    assert_one_line(err, "/sick_lms_1xx/scan", "more than a seam sensor sees")


def damaged(tmp_path, how):
    from gateway.tracking import DEFAULT_RECORDING
    src = DEFAULT_RECORDING
    dst = tmp_path / "bag"
    shutil.copytree(src, dst)
    mcap = next(dst.glob("*.mcap"))
    if how == "truncated":
        data = mcap.read_bytes()
        mcap.write_bytes(data[: len(data) // 3])
        (dst / "metadata.yaml").unlink()
        return mcap
    if how == "no metadata":
        (dst / "metadata.yaml").unlink()
        return dst
    if how == "garbage":
        mcap.write_bytes(b"\x89MCAP0\r\n" + b"\x00garbage" * 100)
        (dst / "metadata.yaml").unlink()
        return mcap
    if how == "empty":
        mcap.write_bytes(b"")
        return dst
    raise ValueError(how)


@pytest.mark.parametrize("how, words", [
    ("garbage", ["weld_fillets_seam.mcap"]),
    ("empty", ["weld_fillets_seam.mcap"]),
    ("truncated", ["weld_fillets_seam.mcap", "no MCAP footer"]),
])
def test_run_gives_damaged_recordings_their_own_message(capsys, tmp_path, how, words):
    bag = damaged(tmp_path, how)
    code, out, err = hil(capsys, "run", "--bag", str(bag), "--out", str(tmp_path / "run"), "-q")
    assert code != 0
    assert_one_line(err, *words)


@pytest.mark.parametrize("argv, words", [
    (["run", "--bus", "foo:bar"], ["unknown interface 'foo'"]),
    (["run", "--cycle", "fast"], ["is not a duration"]),
    (["run", "/nonexistent/prog.yaml", "--no-bag"], ["/nonexistent/prog.yaml"]),
    (["run", "--fault", "drop:zz@1"], ["fault 'drop:zz@1'"]),
    (["run", "--robot", "nosuchrobot", "--no-bag"], ["unknown robot 'nosuchrobot'"]),
    (["busload", "--cycle", "0ms"], ["must be > 0"]),
    (["drives", "--bus", "virtual", "--nodes", "1-6"], ["expected INTERFACE:CHANNEL"]),
    (["drives", "--bus", "virtual:x", "--nodes", "7-9"], ["node 7 has no joint on weld6"]),
    (["bag", "info", "/nonexistent.bag"], ["/nonexistent.bag"]),
    (["log", "convert", "/nonexistent.log", "/tmp/out.blf"], ["/nonexistent.log"]),
    (["log", "convert", str(Path(__file__)), "/tmp/out.nosuchformat"], ["out.nosuchformat"]),
])
def test_bad_arguments_give_one_line_and_non_zero_exit(capsys, tmp_path, argv, words):
    try:
        code, out, err = hil(capsys, *argv)
    except SystemExit as exc:                 # argparse refuses usage errors itself (exit 2)
        code = exc.code
        out, err = capsys.readouterr()
        err = err.strip().splitlines()[-1]    # argparse prints its usage line first
    assert code != 0
    assert_one_line(err, *words)


def test_malformed_program_names_file_and_line(capsys, tmp_path):
    prog = tmp_path / "bad.yaml"
    prog.write_text("program: x\nrobot: weld6\ndefaults: {linear: {velocity: 100, acceleration: 1000, "
                    "jerk: 10000}, angular: {velocity: 90, acceleration: 360, jerk: 3600}}\ninstructions:\n"
                    "  - MOVL: {pose: {xyz: [1, 2, 3], rpy: [0, 0, 0]}, speed: -5}\n")
    code, out, err = hil(capsys, "run", str(prog), "--no-bag", "--out", str(tmp_path / "run"), "-q")
    assert code != 0
    assert_one_line(err, "bad.yaml:5:", "speed")
