"""Each refusal and stop of issue 3 on the whole stack: one line naming the reason, and the axes at rest."""
import numpy as np
import pytest

from gateway.motion import ProgramError
from gateway.protocol.cia402 import State
from gateway.rig import Rig, RunOptions
from programs import program

HEAD = program("stops", "  - MOVJ: {pose: {xyz: [1100, -100, 450], rpy: [180, -25, 180]}}\n")
WELD = "  - MOVL: {pose: {xyz: [1100, 100, 450], rpy: [180, -25, 180]}, speed: 50}\n"


def run(tmp_path, body: str, **options):
    path = tmp_path / "p.yaml"
    path.write_text(HEAD + body)
    speeds = []
    options.setdefault("plant", "inprocess")          # the checks read the drives' own states at the end
    rig = Rig(RunOptions(program=path, out=None, extra_cycles=200,
                         observer=lambda cmd, fb, q: speeds.append(np.abs(rig.plant.qd).max()), **options))
    result = rig.run()
    return rig, result, speeds


def at_rest(rig) -> bool:
    """The drives' truth: every link still (below 0.3°/s: what is left is the gears' ringing, decaying)."""
    return np.abs(rig.plant_final_qd).max() < 5e-3


@pytest.fixture(autouse=True)
def keep_final_state(monkeypatch):
    # the plant is closed at the end of run(); keep its last joint speeds and states for the checks
    orig = Rig._stop_plant

    def stop(self):
        if self.plant is not None:
            self.plant_final_qd = self.plant.qd
            self.plant_final_states = [a.state for a in self.plant.axes.values()]
        orig(self)
    monkeypatch.setattr(Rig, "_stop_plant", stop)


def one_line(text: str) -> bool:
    return bool(text) and "\n" not in text and "Traceback" not in text


def test_unreachable_target_is_refused_with_its_line(tmp_path):
    rig, result, _ = run(tmp_path, "  - MOVL: {pose: {xyz: [3500, 0, 450], rpy: [180, -25, 180]}, speed: 50}\n")
    assert result.stop_reason is not None and one_line(result.stop_reason)
    assert "line 13" in result.stop_reason and "unreachable" in result.stop_reason.lower()
    assert at_rest(rig)


def test_singular_movl_is_refused_before_it_starts(tmp_path):
    # through the wrist singularity: the torch straight down over the base axis region where q5 passes 0
    body = ("  - MOVJ: {joints: [0, 10, 0, 0, -30, 0]}\n"
            "  - MOVL: {pose: {xyz: [1400, 0, 1300], rpy: [0, 90, 0]}, speed: 50}\n")
    rig, result, speeds = run(tmp_path, body)
    assert result.stop_reason is not None and one_line(result.stop_reason)
    assert "singular" in result.stop_reason.lower() and "line 14" in result.stop_reason
    assert at_rest(rig)


def test_joint_limit_violation_is_refused(tmp_path):
    body = "  - MOVJ: {joints: [0, 0, 0, 0, -150, 0]}\n"     # B's range is -135..90
    with pytest.raises(ProgramError) as err:
        run(tmp_path, body)
    assert one_line(str(err.value)) and "p.yaml:13:" in str(err.value) and "J5" in str(err.value)


def test_movl_leaving_joint_limits_stops_before_it_starts(tmp_path):
    body = "  - MOVL: {pose: {xyz: [-1100, -100, 450], rpy: [180, -25, 180]}, speed: 50}\n"
    rig, result, _ = run(tmp_path, body)
    assert result.stop_reason is not None and one_line(result.stop_reason)
    assert "line 13" in result.stop_reason
    assert at_rest(rig)


def test_drive_fault_mid_move_quick_stops_every_axis(tmp_path):
    rig, result, speeds = run(tmp_path, WELD, faults=("collide:2:-2600@2.5+0.3",))
    assert result.stop_reason is not None and one_line(result.stop_reason)
    assert "node 2" in result.stop_reason and "0x8611" in result.stop_reason
    assert max(speeds) > 0.01                              # it was moving when the fault came
    assert at_rest(rig)
    states = rig.plant_final_states
    assert states[1] is State.FAULT
    assert all(s in (State.SWITCH_ON_DISABLED, State.QUICK_STOP_ACTIVE) for k, s in enumerate(states) if k != 1)


def test_heartbeat_lost_mid_move_quick_stops_every_axis(tmp_path):
    rig, result, speeds = run(tmp_path, WELD, faults=("drop:0x703@2.5",))
    assert result.stop_reason is not None and one_line(result.stop_reason)
    assert "node 3 heartbeat lost" in result.stop_reason
    assert at_rest(rig)
    assert all(s is State.SWITCH_ON_DISABLED for s in rig.plant_final_states)


@pytest.mark.parametrize("body, where", [
    ("  - MOVL: {pose: {xyz: [1100, 100, 450], rpy: [180, -25, 180]}, speed: -5}\n", 13),
    ("  - MOVL: {pose: {xyz: [1100, 100], rpy: [180, -25, 180]}, speed: 5}\n", 13),
    ("  - WELD_FASTER: {speed: 5}\n", 13),
    ("  - MOVL: {pose: {xyz: [1100, 100, 450], rpy: [180, -25, 180]}, sped: 5}\n", 13),
])
def test_malformed_program_is_refused_with_its_line(tmp_path, body, where):
    with pytest.raises(ProgramError) as err:
        run(tmp_path, body)
    assert one_line(str(err.value)) and f"p.yaml:{where}:" in str(err.value)
