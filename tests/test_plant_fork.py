"""The plant forked onto the second core (gateway/plant_fork.py), the default on the virtual bus: the run gets the
same frames, the same true link angles and the same record as with the plant in its own process; faults injected
into it and its own death stop the run with their reason; it writes the record, and ends with the run."""
import json
import os
import signal

import can
import numpy as np
import pytest

from gateway.plant_fork import ForkedPlant
from gateway.rig import Rig, RunOptions, plant_mode
from gateway.bus import BusSpec
from programs import SHORT_WELD, program

SHORT = program("fork", SHORT_WELD)
WELD = program("fork_weld", """
  - MOVJ: {pose: {xyz: [1100, -100, 450], rpy: [180, -25, 180]}}
  - MOVL: {pose: {xyz: [1100, 100, 450], rpy: [180, -25, 180]}, speed: 50}
""")


def _cyclic(folder):
    streams = {}
    for m in can.LogReader(str(folder / "can.log")):
        if m.arbitration_id == 0x080 or 0x181 <= m.arbitration_id <= 0x57F:
            streams.setdefault((m.arbitration_id, m.is_rx), []).append(bytes(m.data))
    return streams


@pytest.fixture(scope="module")
def both(tmp_path_factory):
    """The short program with the plant in the run's process and forked, each with its record and q_act."""
    tmp = tmp_path_factory.mktemp("fork")
    path = tmp / "short.yaml"
    path.write_text(SHORT)
    runs = {}
    for plant in ("inprocess", "process"):
        q_act = []
        rig = Rig(RunOptions(program=path, out=tmp / plant, extra_cycles=50, plant=plant,
                             observer=lambda cmd, fb, q: q_act.append(np.array(q))))
        result = rig.run()
        assert result.stop_reason is None, result.stop_reason
        runs[plant] = (tmp / plant, np.array(q_act), result)
    return runs


def test_on_the_virtual_bus_the_plant_is_forked_where_two_cores_are_there():
    spec = BusSpec.parse("virtual:rig0")
    assert plant_mode("process", spec) == "fork"
    assert plant_mode("inprocess", spec) == "inprocess"
    assert plant_mode("auto", spec) == ("fork" if len(os.sched_getaffinity(0)) >= 2 else "inprocess")
    assert plant_mode("auto", BusSpec.parse("socketcan:vcan0")) == "process"


def test_a_forked_plant_gives_the_run_what_a_plant_in_its_process_gives(both):
    (a, qa, ra), (b, qb, rb) = both["inprocess"], both["process"]
    assert ra.cycles == rb.cycles
    assert _cyclic(a) == _cyclic(b)                       # every SYNC, RPDO and TPDO, byte for byte
    assert np.array_equal(qa, qb)                         # the true link angles, from the child's states
    ja, jb = (json.loads((f / "report.json").read_text()) for f in (a, b))
    assert ja["totals"]["following_error_rad"] == jb["totals"]["following_error_rad"]
    assert ja["moves"] == jb["moves"]                     # the actual TCP's deviations: FK of those angles


def test_the_forked_plant_writes_the_record_and_ends_with_the_run(both):
    folder, _, result = both["process"]
    assert {"can.log", "run.mcap", "report.json"} <= {p.name for p in folder.iterdir()}
    cycles = [json.loads((both[k][0] / "report.json").read_text())["totals"]["cycles"] for k in both]
    assert cycles[0] == cycles[1] > 1000
    assert not [e for _, e in result.summary["events"] if "plant process" in e]    # it ended with exit 0


def test_a_fault_injected_into_the_forked_plant_quick_stops_every_axis(tmp_path, monkeypatch):
    final = {}
    stop_plant = Rig._stop_plant

    def keep_final(self):                 # the child's last state, as the run last had it
        if self.plant is not None:
            final["qd"] = self.plant.qd
        stop_plant(self)
    monkeypatch.setattr(Rig, "_stop_plant", keep_final)
    path = tmp_path / "weld.yaml"
    path.write_text(WELD)
    speeds = []                           # the child's true speeds, as the run gets them each cycle
    rig = Rig(RunOptions(program=path, out=None, extra_cycles=200, faults=("collide:2:-2600@2.5+0.3",),
                         observer=lambda cmd, fb, q: speeds.append(float(np.abs(rig.plant.qd).max()))))
    result = rig.run()
    assert result.stop_reason is not None and "\n" not in result.stop_reason
    assert "node 2" in result.stop_reason and "0x8611" in result.stop_reason
    assert max(speeds) > 0.01                              # it was moving when the fault came
    assert np.abs(final["qd"]).max() < 5e-3                 # every link at rest (the child's true speeds)


def test_a_plant_process_that_dies_stops_the_run_with_its_reason(tmp_path):
    path = tmp_path / "weld.yaml"
    path.write_text(WELD)
    seen = []

    def kill_once(cmd, fb, q):
        seen.append(fb.t)
        if len(seen) == 500:
            assert isinstance(rig.plant, ForkedPlant)
            os.kill(rig.plant.pid, signal.SIGKILL)
    rig = Rig(RunOptions(program=path, out=tmp_path / "run", extra_cycles=50, observer=kill_once))
    result = rig.run()
    assert result.stop_reason is not None and "\n" not in result.stop_reason
    assert "no TPDO from nodes 1, 2, 3, 4, 5, 6" in result.stop_reason
    assert any("the plant process ended with exit -9" in e for _, e in result.summary["events"])
    # the record it was writing is closed from what it wrote: repaired, with a report
    report = json.loads((tmp_path / "run" / "report.json").read_text())
    assert any("died before it closed the record" in e[1] for e in report["summary"]["events"])
    assert report["totals"]["cycles"] > 100


def test_in_real_time_the_forked_plant_follows_the_wall_clock_sync(tmp_path):
    path = tmp_path / "short.yaml"
    path.write_text(SHORT)
    # 4 ms: a Python master on a shared 2-core machine keeps a 1 ms deadline only most of the time (hil bench)
    rig = Rig(RunOptions(program=path, out=None, extra_cycles=20, realtime=True, cycle=4e-3))
    result = rig.run()
    assert result.stop_reason is None, result.stop_reason
    jitter = result.summary["sync_jitter"]
    assert 0 <= jitter["median"] <= jitter["p99"] <= jitter["max"]
    # paced by the wall clock: the cycles took (about) as long as they simulate
    assert 0.9 * result.summary["cycles_sim_time"] <= result.summary["cycles_wall_time"]
