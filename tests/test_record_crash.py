"""A recorder killed mid-run: can.log complete up to its last flush, run.mcap salvaged by repair()."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap

import can
import numpy as np
import pytest
from mcap.reader import make_reader
from rosbags.highlevel import AnyReader
from rosbags.highlevel.anyreader import AnyReaderError

from gateway.record import RepairError, repair, repair_mcap
from gateway.record.synthetic import SyntheticSpec, record_synthetic, synthetic_stream
from gateway.report import rebuild_report

SPEC = SyntheticSpec(cycles=20000, movj_time=0.3)
KILL_AFTER = 900            # cycles fed before the child says so; the kill lands a little later

CHILD = textwrap.dedent(f"""
    import sys
    from pathlib import Path
    from gateway.record import RunRecorder
    from gateway.record.synthetic import SyntheticSpec, synthetic_stream
    spec = SyntheticSpec(cycles={SPEC.cycles}, movj_time={SPEC.movj_time})
    rec = RunRecorder(Path(sys.argv[1]), robot="weld6", nodes=range(1, 7), bitrate=1_000_000,
                      epoch=1_700_000_000, flush_seconds=0.01, chunk_seconds=0.1)
    n = 0
    for kind, item in synthetic_stream(spec):
        if kind == "frame":
            rec.can_frame(*item)
        elif kind == "cycle":
            rec.cycle(item)
            n += 1
            if n == {KILL_AFTER}:
                print("fed", n, flush=True)
        elif kind == "seam":
            rec.seam_frame(*item)
        elif kind == "move":
            rec.move(item)
""")


@pytest.fixture(scope="module")
def killed(tmp_path_factory):
    folder = tmp_path_factory.mktemp("crash") / "run"
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    child = subprocess.Popen([sys.executable, "-c", CHILD, str(folder)], stdout=subprocess.PIPE, text=True, env=env)
    try:
        line = child.stdout.readline()
        assert line.strip() == f"fed {KILL_AFTER}", line
        os.kill(child.pid, signal.SIGKILL)
        child.wait(timeout=30)
    finally:
        if child.poll() is None:
            child.kill()
    assert child.returncode == -signal.SIGKILL
    # what the child was given, in the same order (the stream is deterministic)
    frames, cycles, frames_at_cycle_end = [], [], []
    for kind, item in synthetic_stream(SPEC):
        if kind == "frame":
            frames.append(item)
        elif kind == "cycle":
            cycles.append(item)
            frames_at_cycle_end.append(len(frames))
            if len(cycles) > KILL_AFTER + 3000:
                break
    return folder, frames, cycles, frames_at_cycle_end


def test_can_log_is_complete_up_to_a_flushed_cycle(killed):
    folder, frames, cycles, ends = killed
    text = (folder / "can.log").read_text()
    assert text.endswith("\n")                 # whole lines only
    got = list(can.LogReader(folder / "can.log"))
    # flushed at least at the last 10 ms mark before the child said "fed" (cycle KILL_AFTER − 1 at the latest)
    assert len(got) >= ends[KILL_AFTER - 11]
    assert len(got) in ends                     # and it ends where a cycle ended
    for m, (msg, rx) in zip(got, frames):
        assert (m.arbitration_id, bytes(m.data), m.is_rx) == (msg.arbitration_id, bytes(msg.data), rx)
        assert m.timestamp == pytest.approx(1_700_000_000 + msg.timestamp, abs=0.6e-6)


def test_the_cut_record_does_not_open_but_repair_makes_it_whole(killed, tmp_path):
    folder, frames, cycles, ends = killed
    cut = folder / "run.mcap"
    assert not (folder / "metadata.yaml").exists()
    with pytest.raises((AnyReaderError, FileNotFoundError)):
        with AnyReader([folder]):
            pass
    size = cut.stat().st_size
    result = repair_mcap(cut)
    assert result.path == cut and result.backup == folder / "run.mcap.damaged"
    assert result.backup.stat().st_size == size
    assert result.metadata == folder / "metadata.yaml"
    assert "repaired" in result.describe()
    with AnyReader([folder]) as reader:
        rows = [(ts, reader.deserialize(raw, conn.msgtype)) for conn, ts, raw in
                reader.messages(connections=[c for c in reader.connections if c.topic == "/joint_states"])]
    n = len(rows)
    # whole chunks (0.1 s = 100 cycles each) survive: all but the one being filled when the kill came
    assert (KILL_AFTER // 100 - 1) * 100 <= n <= len(cycles)
    for (ts, js), s in zip(rows, cycles):
        assert ts == 1_700_000_000 * 1_000_000_000 + round(s.t * 1e9)
        np.testing.assert_array_equal(js.position, s.q_act)
    # and the report can be made from the repaired record alone
    report = json.loads(rebuild_report(folder, plots=False).read_text())
    assert report["totals"]["cycles"] == n
    assert "not closed" in report["totals"]["stop_reason"]
    expected = max(abs(c.following_error[0]) for c in cycles[:n])
    assert report["totals"]["following_error_rad"]["joint_1_s"]["max"] == expected


def test_repair_of_a_complete_file_changes_nothing(tmp_path):
    folder, _ = record_synthetic(tmp_path / "run", SyntheticSpec(cycles=300, movj_time=0.1), report=False)
    before = (folder / "run.mcap").read_bytes()
    result = repair_mcap(folder / "run.mcap")
    assert result.complete_already and "nothing to repair" in result.describe()
    assert (folder / "run.mcap").read_bytes() == before
    assert not (folder / "run.mcap.damaged").exists()


def _joint_states_per_chunk(path):
    """(end offset, /joint_states messages) of each chunk, read with the mcap stream reader."""
    from mcap.records import Channel, Chunk, Message
    from mcap.stream_reader import StreamReader, breakup_chunk
    out, topic_of = [], {}
    with path.open("rb") as f:
        for rec in StreamReader(f, emit_chunks=True).records:
            if isinstance(rec, Channel):
                topic_of[rec.id] = rec.topic
            elif isinstance(rec, Chunk):
                n = sum(1 for r in breakup_chunk(rec) if isinstance(r, Message) and topic_of[r.channel_id] == "/joint_states")
                out.append((f.tell(), n))
    return out


def test_repair_of_a_file_cut_anywhere_keeps_the_whole_chunks_before_the_cut(tmp_path):
    folder, fed = record_synthetic(tmp_path / "run", SyntheticSpec(cycles=500, movj_time=0.1), report=False)
    data = (folder / "run.mcap").read_bytes()
    chunks = _joint_states_per_chunk(folder / "run.mcap")
    assert sum(n for _, n in chunks) == 500
    kept = []
    for cut_at in (chunks[1][0] - 10, (chunks[2][0] + chunks[3][0]) // 2, len(data) - 40):
        src = tmp_path / f"cut_{cut_at}.mcap"
        src.write_bytes(data[:cut_at])
        out = repair(src, tmp_path / f"fixed_{cut_at}.mcap")
        with out.open("rb") as f:
            summary = make_reader(f).get_summary()
        js = sum(n for cid, n in summary.statistics.channel_message_counts.items()
                 if summary.channels[cid].topic == "/joint_states")
        assert js == sum(n for end, n in chunks if end <= cut_at)
        kept.append(js)
    assert 0 < kept[0] < kept[1] < kept[2] == 500
    assert src.exists()             # repair to another file leaves the cut one as it was


def test_repair_refuses_what_it_cannot_use(tmp_path):
    with pytest.raises(RepairError, match="no such file"):
        repair(tmp_path / "none.mcap")
    (tmp_path / "x.mcap").write_bytes(b"not an mcap at all")
    with pytest.raises(RepairError, match="not an MCAP file"):
        repair(tmp_path / "x.mcap")
    (tmp_path / "y.mcap").write_bytes(b"\x89MCAP0\r\n\x01")
    with pytest.raises(RepairError, match="nothing to salvage"):
        repair(tmp_path / "y.mcap")
