"""Opening recordings: every shared recording reads or is refused with its own message; damaged copies."""
import shutil
import sqlite3
import struct
from pathlib import Path

import pytest
from mcap.reader import make_reader

from gateway.recordings import RecordingError, open_recording
from shared_recordings import SHARED

R = SHARED
SICK = R / "ros1/sick_scan_xd__rms_1xxx_lms_1xx_movement_off.bag"
HUSKY = R / "ros1/robot_localization__test1.bag"
EMBAG = R / "ros1/embag__test.bag"
REF = R / "rosbag2_reference"


def read_all(path):
    with open_recording(path) as rec:
        counts = {}
        for m in rec.messages():
            counts[m.topic] = counts.get(m.topic, 0) + 1
            rec.decode(m)                       # every message of every readable topic decodes
        return rec, counts


@pytest.mark.parametrize("path,storage,topics,messages", [
    (SICK, "ros1", 12, 518),
    (HUSKY, "ros1", 3, 16806),
    (EMBAG, "ros1", 3, 15),
    (REF / "mcap__cdr_test", "rosbag2-mcap", 2, 7),
    (REF / "sqlite3__cdr_test", "rosbag2-sqlite3", 2, 7),
    (REF / "mcap__wbag", "rosbag2-mcap", 8, 6074),
])
def test_healthy_recordings_read_completely(path, storage, topics, messages):
    rec, counts = read_all(path)
    assert rec.storage == storage
    assert len(rec.channels) == topics
    assert sum(counts.values()) == messages
    assert {t: c.count for t, c in rec.channels.items()} == counts
    assert rec.skipped == () and rec.notes == ()


def test_ros1_split_bags_open_together(tmp_path):
    from rosbags.rosbag1 import Writer
    from gateway.recordings import typestore
    store = typestore(1)
    Str = store.types["std_msgs/msg/String"]
    folder = tmp_path / "split"
    folder.mkdir()
    for part in range(2):
        with Writer(folder / f"run_{part}.bag") as w:
            c = w.add_connection("/chatter", "std_msgs/msg/String", typestore=store)
            for k in range(5):
                w.write(c, (part * 5 + k) * 1_000_000, store.serialize_ros1(Str(data=f"{part}.{k}"), c.msgtype))
    bags = sorted(folder.glob("*.bag"))
    for opened in (open_recording(bags), open_recording(folder)):
        with opened as rec:
            texts = [rec.decode(m).data for m in rec.messages()]
        assert texts == [f"{p}.{k}" for p in range(2) for k in range(5)]
        assert rec.storage == "ros1" and len(rec.files) == 2


def test_unknown_type_without_definition_is_skipped(tmp_path):
    bag = copy_folder(REF / "sqlite3__cdr_test", tmp_path / "nodefs")
    db = sqlite3.connect(bag / "cdr_test_0.db3")
    db.execute("delete from message_definitions")            # as older rosbag2 versions recorded
    db.commit()
    db.close()
    rec = open_recording(bag)
    assert rec.channels == {}
    assert {s.topic for s in rec.skipped} == {"/array_topic", "/test_topic"}
    assert all("unknown" in s.reason or "not a standard type" in s.reason for s in rec.skipped)
    rec.close()


def test_custom_ros1_type_decodes_from_its_embedded_definition():
    with open_recording(SICK) as rec:
        assert rec.channels["/radar"].msgtype == "sick_scan/msg/RadarScan"
        msg = rec.decode(next(rec.messages(["/radar"])))
        assert hasattr(msg, "header") and msg.header.frame_id


def test_service_event_topics_are_skipped_and_the_rest_is_read():
    rec, counts = read_all(REF / "mcap__bag_with_topics_and_service_events")
    assert set(rec.channels) == {"/events/write_split", "/test_topic1", "/test_topic2"}
    assert counts == {"/test_topic1": 1, "/test_topic2": 1}
    assert rec.channels["/events/write_split"].count == 0
    skipped = {s.topic: s for s in rec.skipped}
    assert set(skipped) == {"/test_service1/_service_event", "/test_service2/_service_event"}
    for s in skipped.values():
        assert s.msgtype == "test_msgs/srv/BasicTypes_Event" and s.count == 4
        assert "service-event" in s.reason and "\n" not in s.reason
    with open_recording(REF / "mcap__bag_with_topics_and_service_events") as r:
        assert r.decode(next(r.messages(["/test_topic1"]))).string_value_default1 == "Hello world!"


def test_folder_without_metadata_is_opened_file_by_file():
    rec, counts = read_all(REF / "mcap__reindex_test_bags__multiple_files")
    files = sorted((REF / "mcap__reindex_test_bags__multiple_files").glob("*.mcap"))
    expected = 0
    for f in files:                             # counted independently with the mcap library
        with f.open("rb") as fh:
            expected += sum(1 for _ in make_reader(fh).iter_messages())
    assert counts == {"/chatter": expected}
    assert len(rec.files) == 3
    assert len(rec.notes) == 1 and "metadata.yaml is missing" in rec.notes[0] and "one by one" in rec.notes[0]


@pytest.mark.parametrize("path,words", [
    (R / "laser_profiles/sick_ranger_e55__weld_test_buff.dat", "tools/ranger_to_bag.py"),
    (R / "laser_profiles/sick_ranger_e55__weld_test_buff.xml", "not a recording"),
    (R / "can/python-can__issue_1256.asc", "not a recording"),
    (R / "no_such.bag", "no such file"),
])
def test_files_that_are_not_recordings_are_refused(path, words):
    with pytest.raises(RecordingError, match=words) as err:
        open_recording(path)
    assert "\n" not in str(err.value) and str(path.name) in str(err.value)


# -- damaged copies -----------------------------------------------------------------------------------

def test_truncated_ros1_bag(tmp_path):
    data = HUSKY.read_bytes()
    cut = tmp_path / "cut.bag"
    cut.write_bytes(data[:len(data) // 3])
    with pytest.raises(RecordingError) as err:
        open_recording(cut)
    text = str(err.value)
    assert "cut.bag" in text and "truncated file" in text and "rosbag reindex" in text and "\n" not in text
    assert f"{len(data) // 3} bytes" in text


def test_empty_and_foreign_files(tmp_path):
    (tmp_path / "empty.bag").write_bytes(b"")
    (tmp_path / "text.mcap").write_bytes(b"not an mcap file at all\n" * 4)
    (tmp_path / "text.bag").write_bytes(b"#ROSBAG V1.2\n" + b"\0" * 100)
    with pytest.raises(RecordingError, match="empty.bag: empty file"):
        open_recording(tmp_path / "empty.bag")
    with pytest.raises(RecordingError, match="text.mcap: not an MCAP file"):
        open_recording(tmp_path / "text.mcap")
    with pytest.raises(RecordingError, match="text.bag: not a ROS 1 bag"):
        open_recording(tmp_path / "text.bag")


def mcap_footer_start(data: bytes) -> int:
    """Offset of the Footer record: opcode 0x02, length 20, then 20 bytes, then the 8-byte magic."""
    at = len(data) - 8 - 9 - 20
    assert data[at] == 0x02 and struct.unpack_from("<Q", data, at + 1)[0] == 20
    return at


def mcap_summary_start(data: bytes) -> int:
    return struct.unpack_from("<Q", data, mcap_footer_start(data) + 9)[0]


def copy_folder(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst)
    for p in dst.iterdir():
        p.chmod(0o644)
    return dst


def test_mcap_without_footer_is_salvaged(tmp_path):
    src = REF / "mcap__wbag/wbag_2.mcap"
    data = src.read_bytes()
    crashed = tmp_path / "crashed.mcap"            # what a recorder that died leaves: data, no summary, no footer
    crashed.write_bytes(data[:mcap_summary_start(data)])
    with src.open("rb") as fh:
        expected = {}
        for _, channel, _ in make_reader(fh).iter_messages():
            expected[channel.topic] = expected.get(channel.topic, 0) + 1
    rec, counts = read_all(crashed)
    assert rec.storage == "mcap-salvaged"
    assert counts == expected
    assert len(rec.notes) == 1 and "no MCAP footer" in rec.notes[0] and "mcap stream reader" in rec.notes[0]
    # only the footer gone: the same
    (tmp_path / "nofooter.mcap").write_bytes(data[:mcap_footer_start(data)])
    assert read_all(tmp_path / "nofooter.mcap")[1] == expected


def test_mcap_cut_before_its_first_chunk_ends(tmp_path):
    data = (REF / "mcap__cdr_test/cdr_test_0.mcap").read_bytes()
    (tmp_path / "cut.mcap").write_bytes(data[:len(data) // 2])   # one chunk holds all its messages
    with pytest.raises(RecordingError) as err:
        open_recording(tmp_path / "cut.mcap")
    text = str(err.value)
    assert "cut.mcap" in text and "no MCAP footer" in text and "salvaged no message" in text and "\n" not in text


def test_folder_with_metadata_and_a_footerless_file(tmp_path):
    bag = copy_folder(REF / "mcap__wbag", tmp_path / "wbag")
    last = bag / "wbag_4.mcap"
    data = last.read_bytes()
    last.write_bytes(data[:mcap_summary_start(data)])
    rec, counts = read_all(bag)
    assert sum(counts.values()) == 6074
    assert rec.storage == "mcap-salvaged"
    assert any("wbag_4.mcap: no MCAP footer" in n for n in rec.notes)


def test_deleted_metadata_yaml(tmp_path):
    bag = copy_folder(REF / "mcap__wbag", tmp_path / "wbag")
    (bag / "metadata.yaml").unlink()
    rec, counts = read_all(bag)
    assert sum(counts.values()) == 6074 and len(rec.files) == 5
    assert "metadata.yaml is missing" in rec.notes[0]


def test_damaged_metadata_yaml(tmp_path):
    bag = copy_folder(REF / "mcap__cdr_test", tmp_path / "cdr")
    text = (bag / "metadata.yaml").read_text()
    (bag / "metadata.yaml").write_text(text.replace("storage_identifier", "storage_ident"))
    with pytest.raises(RecordingError, match="metadata") as err:
        open_recording(bag)
    assert "\n" not in str(err.value) and str(bag) in str(err.value)


def test_truncated_sqlite_bag(tmp_path):
    bag = copy_folder(REF / "sqlite3__cdr_test", tmp_path / "sq")
    db = bag / "cdr_test_0.db3"
    data = db.read_bytes()
    db.write_bytes(data[:len(data) // 2])
    with pytest.raises(RecordingError) as err:
        open_recording(bag)
    text = str(err.value)
    assert "cdr_test_0.db3: truncated file" in text and "pages" in text
    # independent check of the premise: sqlite itself calls it malformed
    with pytest.raises(sqlite3.DatabaseError):
        sqlite3.connect(db).execute("select count(*) from messages").fetchall()


def test_messages_of_an_unknown_topic():
    with open_recording(REF / "mcap__cdr_test") as rec:
        with pytest.raises(RecordingError, match="no decodable topic '/nope'"):
            list(rec.messages(["/nope"]))
    with pytest.raises(RecordingError, match="closed"):
        list(rec.messages())


ALL = [SICK, HUSKY, EMBAG] + sorted(p for p in REF.iterdir()) + sorted((R / "laser_profiles").iterdir()) + \
      sorted((R / "can").iterdir())


@pytest.mark.parametrize("path", ALL, ids=lambda p: p.name)
def test_info_on_every_shared_recording_reads_or_refuses_in_one_line(path):
    from gateway.recordings import info
    try:
        text = info(path).render()
    except RecordingError as err:
        assert "\n" not in str(err) and path.name in str(err)
    else:
        assert str(path) in text.splitlines()[0]


def test_damage_inside_a_chunk_is_one_line(tmp_path):
    data = bytearray(HUSKY.read_bytes())
    for k in range(60_357, 60_357 + 64):          # inside an lz4/bz2 chunk of the bag
        data[k] ^= 0xA5
    bad = tmp_path / "bad.bag"
    bad.write_bytes(bytes(data))
    with pytest.raises(RecordingError) as err:
        read_all(bad)
    assert str(err.value).startswith(f"{bad}: damaged") and "\n" not in str(err.value)
