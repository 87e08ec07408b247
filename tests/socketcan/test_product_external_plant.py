"""The product on real SocketCAN with the plant in a process of its own: `hil drives --bus socketcan:vcan0` serves
six drives for the whole module, and around it, each in its own process:

- our controller, `hil run PROGRAM --bus socketcan:vcan0 --no-plant --no-bag` (boot, enable, a MOVJ and a
  short MOVL, disable), with can-utils' candump watching the wire from a third process;
- can-utils as the master: `cansend` an NMT reset and SDO uploads, `candump` reading the answers;
- the `canopen` library as the master from this (pytest's) process: SDO identity, PDO set-up, BaseNode402 to
  OPERATION ENABLED with PDOs, CSP set-points, then a following-error fault (velocity feed-forward off and a
  fast move), its EMCY seen by candump, the reset by a rising edge of controlword bit 7, enabled again.

The plant is SYNC-locked, so every master here paces SYNC by the answers (lockstep): the VM runs ~35x slower
than a host, and nothing here depends on the wall clock beyond generous bounds for a hung peer.
"""
from __future__ import annotations

import contextlib
import json
import math
import struct
import subprocess
import threading
from pathlib import Path

import can
import canopen
import numpy as np
import pytest
import yaml
from ruckig import InputParameter, OutputParameter, Result, Ruckig

import drives
import robots

from .conftest import HIL_WAIT, PEER_WAIT, HilProcess

pytestmark = pytest.mark.socketcan

PROGRAM = Path(__file__).parent / "programs" / "short_movl.yaml"
NODES = (1, 2, 3, 4, 5, 6)
SYNC, TPDO1, RPDO1, SDO_TX, SDO_RX, HEARTBEAT, EMCY = 0x080, 0x180, 0x200, 0x580, 0x600, 0x700, 0x080
EDS = canopen.import_od(str(drives.SERVO_EDS))


# ---- our controller in its own process --------------------------------------------------------------------------
def program_moves() -> list[tuple[str, dict]]:
    return [next(iter(item.items())) for item in yaml.safe_load(PROGRAM.read_text())["instructions"]]


def test_controller_process_runs_the_program_against_the_plant_process(drives_process, vcan0, candump, tmp_path):
    out = tmp_path / "run"
    dump = candump(vcan0)
    run = HilProcess(["run", PROGRAM, "--bus", f"socketcan:{vcan0}", "--no-plant", "--no-bag", "--out", out, "-q"],
                     tmp_path, name="run")
    code = run.wait(HIL_WAIT)
    seen = dump.stop()
    assert code == 0, run.describe()

    report = json.loads((out / "report.json").read_text())
    assert report["totals"]["stop_reason"] is None and report["summary"]["stop_reason"] is None, report["summary"]
    assert report["summary"]["bus"] == f"socketcan:{vcan0}" and report["totals"]["faults"]["count"] == 0
    assert [m["kind"] for m in report["moves"]] == ["MOVJ", "MOVL"]
    movl = report["moves"][1]
    target = np.array(program_moves()[1][1]["pose"]["xyz"]) * 1e-3
    assert np.allclose(movl["end"]["xyz"], target, atol=1e-6)
    assert movl["length"] == pytest.approx(np.linalg.norm(target - np.array(movl["start"]["xyz"])), abs=1e-6)

    logged = list(can.LogReader(out / "can.log"))
    ids = [f.arbitration_id for f in logged]
    cycles = ids.count(SYNC)
    assert cycles == report["summary"]["cycles"] > 0
    for n in NODES:
        # after the master's NMT reset each node booted, answered SDOs, and then every SYNC with its TPDO1;
        # the master sent an RPDO1 before every SYNC but the first (that one only asks where the axes are)
        assert any(f.arbitration_id == HEARTBEAT + n and bytes(f.data) == b"\x00" for f in logged), n
        assert ids.count(SDO_TX + n) == ids.count(SDO_RX + n) > 0
        assert ids.count(TPDO1 + n) == cycles and ids.count(RPDO1 + n) == cycles - 1

    # what the drives said on the wire: enabled during the program, disabled (READY TO SWITCH ON) at its end
    status = {n: [struct.unpack_from("<H", f.data)[0] for f in logged if f.arbitration_id == TPDO1 + n]
              for n in NODES}
    for n in NODES:
        assert any(sw & 0x6F == 0x27 for sw in status[n]), f"node {n} never OPERATION ENABLED"
        assert status[n][-1] & 0x6F == 0x21, f"node {n} ends in statusword 0x{status[n][-1]:04X}"
    # where the arm ended, from the motor encoders (which also see the gear's wind-up under gravity: < 2 mm)
    robot = robots.load("weld6")
    per_rad = [robot.drives[n - 1].encoder_increments * robot.drives[n - 1].gear_ratio / (2 * math.pi)
               for n in NODES]
    last = {f.arbitration_id - TPDO1: f for f in logged if TPDO1 < f.arbitration_id <= TPDO1 + 6}
    q = np.array([struct.unpack_from("<i", last[n].data, 2)[0] / per_rad[n - 1] for n in NODES])
    assert np.linalg.norm(robot.kinematics().fk(q).p - target) < 2e-3

    # candump, a third process on the wire, saw the same cyclic traffic, frame for frame, in the same order
    def per_id(frames, cob):
        return [bytes(f.data) for f in frames if f.arbitration_id == cob and not f.is_error_frame]
    for cob in (SYNC, *(TPDO1 + n for n in NODES), *(RPDO1 + n for n in NODES)):
        assert per_id(seen, cob) == per_id(logged, cob), hex(cob)
    assert {f.channel for f in seen} == {vcan0}


# ---- can-utils as the master ------------------------------------------------------------------------------------
def cansend(can_utils, channel: str, frame: str) -> None:
    done = subprocess.run([can_utils["cansend"], channel, frame], capture_output=True, text=True, timeout=PEER_WAIT)
    assert done.returncode == 0, f"cansend {frame}: {done.stderr.strip()}"


def test_cansend_nmt_reset_and_sdo_uploads_answered_to_candump(drives_process, vcan0, can_utils, candump):
    node = 3
    dump = candump(vcan0, ids=(HEARTBEAT + node, SDO_TX + node))
    cansend(can_utils, vcan0, "000#8103")                      # NMT reset node 3
    booted = dump.wait_for(lambda f: f.arbitration_id == HEARTBEAT + node)
    cansend(can_utils, vcan0, "603#4041600000000000")          # SDO upload 0x6041:00, the statusword
    status = dump.wait_for(lambda f: f.arbitration_id == SDO_TX + node)
    cansend(can_utils, vcan0, "603#4000100000000000")          # SDO upload 0x1000:00, the device type
    dtype = dump.wait_for(lambda f: f.arbitration_id == SDO_TX + node)
    dump.stop()

    assert bytes(booted.data) == b"\x00"                       # boot-up: one byte, 0
    # expedited upload of 2 bytes (0x4B) of 0x6041:00; after a reset the drive is SWITCH ON DISABLED
    assert bytes(status.data[:4]) == bytes([0x4B, 0x41, 0x60, 0x00]) and len(status.data) == 8
    statusword = int.from_bytes(status.data[4:6], "little")
    assert statusword & 0x4F == 0x40, f"statusword 0x{statusword:04X}"
    # expedited upload of 4 bytes (0x43) of 0x1000:00, the value the EDS gives
    assert bytes(dtype.data[:4]) == bytes([0x43, 0x00, 0x10, 0x00])
    assert int.from_bytes(dtype.data[4:8], "little") == EDS[0x1000].default


# ---- the canopen library as the master --------------------------------------------------------------------------
NODE = 6                   # the wrist's last joint: a small load, quick to move
CYCLE_US = 4000            # the period the plant advances by per SYNC (0x1006), set on this node


class Lockstep:
    """SYNC from canopen's network one at a time, each once the node's TPDO1 has answered the last one: the
    plant is SYNC-locked, so this is its clock however slow the machine is (DESIGN.md §2, lockstep)."""

    def __init__(self, network: canopen.Network, node: canopen.BaseNode402):
        self.network, self.node = network, node
        self.answered = threading.Event()
        self.cycles = 0
        node.tpdo[1].add_callback(lambda _map: self.answered.set())

    def cycle(self) -> None:
        """RPDO1 as it stands now, then SYNC; back when the TPDO1 of that SYNC is in."""
        self.node.rpdo[1].transmit()
        self.answered.clear()
        self.network.sync.transmit()
        if not self.answered.wait(PEER_WAIT):
            pytest.fail(f"no TPDO1 from node {self.node.id} within {PEER_WAIT:g} s of SYNC", pytrace=False)
        self.cycles += 1

    @contextlib.contextmanager
    def running(self):
        """Cycles in a thread meanwhile: for canopen's calls that block on TPDOs (its 402 state machine)."""
        stop, failed = threading.Event(), []

        def loop():
            try:
                while not stop.is_set():
                    self.cycle()
            except BaseException as exc:      # pytest.fail in the thread: report it in the test
                failed.append(exc)
        thread = threading.Thread(target=loop, daemon=True)
        thread.start()
        try:
            yield
        finally:
            stop.set()
            thread.join(PEER_WAIT)
        if failed:
            raise failed[0]

    @property
    def position(self) -> int:
        return self.node.tpdo[1]["Position actual value"].raw

    @property
    def statusword(self) -> int:
        return self.node.tpdo[1]["Statusword"].raw


@pytest.fixture
def canopen_node(drives_process, vcan0):
    """Node 6 through canopen.Network on vcan0, just reset (its defaults back), PRE-OPERATIONAL."""
    network = canopen.Network()
    network.connect(interface="socketcan", channel=vcan0)
    node = canopen.BaseNode402(NODE, str(drives.SERVO_EDS))
    network.add_node(node)
    node.sdo.RESPONSE_TIMEOUT = 5.0          # the drive answers within a cycle on a host; the VM is slow
    for name in ("TIMEOUT_RESET_FAULT", "TIMEOUT_SWITCH_OP_MODE", "TIMEOUT_SWITCH_STATE_FINAL",
                 "TIMEOUT_SWITCH_STATE_SINGLE", "TIMEOUT_CHECK_TPDO"):
        setattr(node, name, PEER_WAIT)
    booted = threading.Event()
    node.nmt.add_heartbeat_callback(lambda state: booted.set() if state == 0 else None)   # 0: boot-up
    try:
        node.nmt.send_command(0x81)                          # reset node
        assert booted.wait(PEER_WAIT), f"no boot-up from node {NODE} within {PEER_WAIT:g} s of NMT reset"
        yield network, node
    finally:
        for pdo in node.rpdo.values():
            pdo.stop()
        network.disconnect()


def enable_csp(network, node) -> Lockstep:
    """PDOs as canopen reads them, RPDO1 acting at SYNC, OPERATIONAL, CSP, then OPERATION ENABLED holding."""
    node.sdo["Communication cycle period"].raw = CYCLE_US
    node.setup_402_state_machine(read_pdos=True)
    assert [v.index for v in node.tpdo[1]] == [0x6041, 0x6064] and node.tpdo[1].trans_type == 1
    assert [v.index for v in node.rpdo[1]] == [0x6040, 0x607A]
    node.rpdo[1].trans_type = 1                              # a target acts at the next SYNC, as CSP wants
    node.rpdo[1].save()
    node.nmt.state = "OPERATIONAL"
    step = Lockstep(network, node)
    step.cycle()                                             # the first SYNC: the plant locks, TPDO1 comes
    assert step.statusword & 0x4F == 0x40                    # SWITCH ON DISABLED
    node.op_mode = "CYCLIC SYNCHRONOUS POSITION"             # (canopen only logs a failure here: check it)
    assert node.op_mode == "CYCLIC SYNCHRONOUS POSITION"
    node.rpdo[1]["Target position"].raw = step.position      # hold where it is when the power stage comes on
    with step.running():
        node.state = "OPERATION ENABLED"
    assert node.state == "OPERATION ENABLED" and step.statusword & 0x6F == 0x27
    return step


def increments_per_rad(node) -> float:
    """Link rad → wire increments, from what the drive says (0x608F, 0x6091)."""
    inc, revs = node.sdo[0x608F][1].raw, node.sdo[0x608F][2].raw
    motor, shaft = node.sdo[0x6091][1].raw, node.sdo[0x6091][2].raw
    return inc / revs * motor / shaft / (2 * math.pi)


def test_canopen_reads_identity_by_sdo(canopen_node):
    network, node = canopen_node
    assert node.sdo[0x1000].raw == EDS[0x1000].default == 0x00020192
    assert node.sdo[0x1018][0].raw >= 2
    for sub in (1, 2):                                       # vendor id, product code: as the EDS has them
        assert node.sdo[0x1018][sub].raw == EDS[0x1018][sub].default
    name = node.sdo[0x1008].raw                               # more than 4 bytes: a segmented upload
    assert isinstance(name, str) and len(name) > 4 and name.isprintable()
    assert node.nmt.state == "PRE-OPERATIONAL"


def test_canopen_enables_by_its_402_state_machine_and_streams_csp(canopen_node):
    network, node = canopen_node
    step = enable_csp(network, node)
    k = increments_per_rad(node)
    here = step.position
    # a jerk-limited 0.02 rad move planned here, one target per SYNC
    robot = robots.load("weld6")
    dt = CYCLE_US * 1e-6
    otg, inp, out = Ruckig(1, dt), InputParameter(1), OutputParameter(1)
    inp.current_position, inp.target_position = [here / k], [here / k + 0.02]
    inp.max_velocity, inp.max_acceleration, inp.max_jerk = [0.5], [robot.a_max[NODE - 1]], [robot.j_max[NODE - 1]]
    lag = []
    result = Result.Working
    while result == Result.Working:
        result = otg.update(inp, out)
        out.pass_to_input(inp)
        node.rpdo[1]["Target position"].raw = round(inp.current_position[0] * k)
        step.cycle()
        lag.append(abs(node.rpdo[1]["Target position"].raw - step.position))
    goal = round((here / k + 0.02) * k)
    for _ in range(25):                                      # 0.1 s of settling at the goal
        step.cycle()
    window = node.sdo["Following error window"].raw
    assert len(lag) > 10 and max(lag) < window               # followed, never near a following error
    assert abs(step.position - goal) <= node.sdo["Position window"].raw
    assert node.state == "OPERATION ENABLED" and node.sdo["Error code"].raw == 0


def test_canopen_following_error_fault_emcy_and_reset(canopen_node, vcan0, candump):
    network, node = canopen_node
    dump = candump(vcan0, ids=(EMCY + NODE,))
    step = enable_csp(network, node)
    k = increments_per_rad(node)
    # without velocity feed-forward the position loop alone (gain Kp, 1/s) lags a ramp at v by v/Kp:
    # at 3 rad/s that is over the following-error window, so the drive must fault
    v = 3.0
    kp = node.sdo["Position loop gain"].raw
    window = node.sdo["Following error window"].raw
    assert v / kp * k > 1.5 * window
    node.sdo["Velocity feed-forward gain"].raw = 0.0
    target = step.position
    for _ in range(200):                                     # 0.8 s simulated at most
        target += round(v * CYCLE_US * 1e-6 * k)
        node.rpdo[1]["Target position"].raw = target
        step.cycle()
        if step.statusword & 0x4F == 0x08:
            break
    assert node.state == "FAULT", f"statusword 0x{step.statusword:04X}"
    assert node.sdo["Error code"].raw == 0x8611
    assert any(e.code == 0x8611 for e in node.emcy.log)      # canopen's EMCY consumer got it

    # the reset: hold where the axis is, feed-forward back, then the rising edge of controlword bit 7 only
    node.sdo["Velocity feed-forward gain"].raw = 1.0
    node.rpdo[1]["Target position"].raw = step.position
    node.rpdo[1]["Controlword"].raw = 0x00
    step.cycle()
    step.cycle()
    assert step.statusword & 0x4F == 0x08                    # bit 7 low: still FAULT
    node.rpdo[1]["Controlword"].raw = 0x80
    for _ in range(3):
        step.cycle()
    assert step.statusword & 0x4F == 0x40, f"statusword 0x{step.statusword:04X}"   # SWITCH ON DISABLED
    node.rpdo[1]["Target position"].raw = step.position
    with step.running():
        node.state = "OPERATION ENABLED"                     # enabled again by canopen's state machine
    for _ in range(10):
        step.cycle()
    assert node.state == "OPERATION ENABLED" and node.sdo["Error code"].raw == 0
    seen = dump.stop()

    # on the wire, seen from a third process: EMCY 0x8611 (error register bit 0 set), then 0x0000 at the reset
    codes = [(int.from_bytes(f.data[:2], "little"), f.data[2]) for f in seen if f.arbitration_id == EMCY + NODE]
    assert codes and codes[0][0] == 0x8611 and codes[0][1] & 0x01
    assert codes[-1] == (0x0000, 0x00)
