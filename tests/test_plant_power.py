"""The CiA 402 power state machine of a plant drive, driven by controlwords on the bus.

Every transition 0-16 by RPDO1 (controlword + target) with the statusword of the TPDO1 after the next SYNC,
checked against the masks of DESIGN.md §7; the fault reset's rising edge; and what the option codes do to a
moving axis (quick stop 0x605A with 0x6085, shutdown 0x605B, disable operation 0x605C, fault reaction
0x605E), measured on the plant's motion and compared with the decelerations they name.

Joint 1 (the vertical axis: no gravity load) in a one-node plant, lockstep on a virtual bus.
"""
import pytest

from fmu.variables import OUT_MOTOR_POSITION, OUT_MOTOR_VELOCITY
from gateway.protocol.cia402 import State
from plant_helpers import Lockstep, tpdo1

NODE = 1
# DESIGN.md §7: (mask, value) of each state in the statusword
MASKS = {
    State.NOT_READY_TO_SWITCH_ON: (0x4F, 0x00), State.SWITCH_ON_DISABLED: (0x4F, 0x40),
    State.READY_TO_SWITCH_ON: (0x6F, 0x21), State.SWITCHED_ON: (0x6F, 0x23),
    State.OPERATION_ENABLED: (0x6F, 0x27), State.QUICK_STOP_ACTIVE: (0x6F, 0x07),
    State.FAULT_REACTION_ACTIVE: (0x4F, 0x0F), State.FAULT: (0x4F, 0x08),
}


def in_state(sw: int, state: State) -> bool:
    mask, value = MASKS[state]
    return sw & mask == value


class Drive:
    """Node 1 of a lockstep rig, commanded the way a cyclic master does: RPDO1 then SYNC."""

    def __init__(self, rig: Lockstep):
        self.rig = rig
        self.axis = rig.plant.axis(NODE)
        self.k = self.axis.model.increments_per_motor_rad
        rig.start_operational()
        self.target = rig.read(NODE, 0x6064)
        self.sw = None

    def cw(self, cw: int, cycles: int = 1) -> int:
        """Send the controlword (and the hold target), run ``cycles`` SYNCs; the last TPDO1 statusword."""
        self.rig.rpdo1(NODE, cw, self.target)
        frames = [f for f in self.rig.sync(cycles) if f.cob_id == 0x180 + NODE]
        self.sw = tpdo1(frames[-1])[0]
        return self.sw

    def transitions(self) -> list[int]:
        return [t for t, _ in self.axis.psm.log]


@pytest.fixture
def drive():
    with Lockstep((NODE,)) as rig:
        rig.write(NODE, 0x6060, 0, 8)                 # CSP, holding the target sent with each controlword
        yield Drive(rig)


def test_power_on_is_transitions_0_and_1(drive):
    assert drive.transitions() == [0, 1]
    (first,) = [f for f in drive.rig.sync() if f.cob_id == 0x181]
    assert in_state(tpdo1(first)[0], State.SWITCH_ON_DISABLED)


@pytest.mark.parametrize("steps", [
    # (controlword, state after it, transitions it made)
    [(0x06, State.READY_TO_SWITCH_ON, [2]), (0x07, State.SWITCHED_ON, [3]), (0x0F, State.OPERATION_ENABLED, [4]),
     (0x07, State.SWITCHED_ON, [5]), (0x06, State.READY_TO_SWITCH_ON, [6]), (0x00, State.SWITCH_ON_DISABLED, [7])],
    [(0x06, State.READY_TO_SWITCH_ON, [2]), (0x0F, State.OPERATION_ENABLED, [3, 4]),
     (0x06, State.READY_TO_SWITCH_ON, [8]), (0x02, State.SWITCH_ON_DISABLED, [7])],
    [(0x06, State.READY_TO_SWITCH_ON, [2]), (0x0F, State.OPERATION_ENABLED, [3, 4]),
     (0x00, State.SWITCH_ON_DISABLED, [9])],
    [(0x06, State.READY_TO_SWITCH_ON, [2]), (0x07, State.SWITCHED_ON, [3]), (0x00, State.SWITCH_ON_DISABLED, [10])],
    [(0x06, State.READY_TO_SWITCH_ON, [2]), (0x07, State.SWITCHED_ON, [3]), (0x02, State.SWITCH_ON_DISABLED, [10])],
    [(0x06, State.READY_TO_SWITCH_ON, [2]), (0x0F, State.OPERATION_ENABLED, [3, 4]),
     (0x02, State.SWITCH_ON_DISABLED, [11, 12])],                 # 0x605A = 2: ramp, then switch on disabled
], ids=["2-7", "8-7qs", "9", "10", "10qs", "11-12"])
def test_transitions_by_controlword(drive, steps):
    for cw, state, made in steps:
        before = len(drive.axis.psm.log)
        sw = drive.cw(cw, cycles=20)                  # at standstill a slow-down stop is over within 20 ms
        assert in_state(sw, state), f"controlword 0x{cw:02X}: statusword 0x{sw:04X}, expected {state}"
        assert drive.transitions()[before:] == made
        others = [s for s in MASKS if s is not state]
        assert not any(in_state(sw, s) for s in others if MASKS[s] != MASKS[state])


def test_quick_stop_option_6_stays_and_16_returns(drive):
    drive.rig.write(NODE, 0x605A, 0, 6)
    drive.cw(0x06)
    drive.cw(0x0F)
    sw = drive.cw(0x02, cycles=20)
    assert in_state(sw, State.QUICK_STOP_ACTIVE) and drive.transitions()[-1] == 11
    assert sw & 0x0400                                # target reached: standing in QUICK STOP ACTIVE
    sw = drive.cw(0x02, cycles=50)
    assert in_state(sw, State.QUICK_STOP_ACTIVE)      # stays
    sw = drive.cw(0x0F)
    assert in_state(sw, State.OPERATION_ENABLED) and drive.transitions()[-1] == 16
    drive.cw(0x02, cycles=20)
    sw = drive.cw(0x00)
    assert in_state(sw, State.SWITCH_ON_DISABLED) and drive.transitions()[-2:] == [11, 12]


def push_into_fault(drive, cw: int) -> list:
    """A collision: a link torque beyond the drive's peak until the following-error fault; the EMCY frames."""
    drive.rig.take()
    peak = drive.axis.model.drive.peak_link_torque
    drive.rig.plant.push(NODE, 1.7 * peak)
    for _ in range(200):
        drive.rig.rpdo1(NODE, cw, drive.target)
        drive.rig.sync()
        if drive.axis.psm.state is not State.OPERATION_ENABLED:
            break
    drive.rig.plant.push(NODE, 0.0)
    return drive.rig.take(0x080 + NODE)


def test_fault_13_14_and_reset_only_on_the_rising_edge(drive):
    drive.rig.write(NODE, 0x605E, 0, 0)               # fault reaction: torque off, brake: FAULT at once
    drive.cw(0x06)
    drive.cw(0x0F)
    sw = drive.cw(0x8F)                               # bit 7 high while enabled: nothing to reset, no change
    assert in_state(sw, State.OPERATION_ENABLED)
    emcy = push_into_fault(drive, 0x8F)
    assert [e.data[:2] for e in emcy] == [bytes((0x11, 0x86))]        # 0x8611 following error
    sw = drive.cw(0x8F, cycles=5)
    assert in_state(sw, State.FAULT) and drive.transitions()[-2:] == [13, 14]
    assert not sw & 0x0080                             # a fault is not a warning
    sw = drive.cw(0x8F)                               # bit 7 was already high: no edge, no reset
    assert in_state(sw, State.FAULT)
    sw = drive.cw(0x0F)
    assert in_state(sw, State.FAULT)
    sw = drive.cw(0x8F)                               # the rising edge
    assert in_state(sw, State.SWITCH_ON_DISABLED) and drive.transitions()[-1] == 15
    assert drive.rig.read(NODE, 0x603F) == 0 and drive.rig.read(NODE, 0x1001) == 0
    assert [e.data for e in drive.rig.take(0x080 + NODE)] == [bytes(8)]     # "error reset" EMCY
    drive.target = drive.rig.read(NODE, 0x6064)       # the collision moved the axis: hold where it is now
    drive.cw(0x06)
    assert in_state(drive.cw(0x0F, cycles=20), State.OPERATION_ENABLED)


def test_fault_reaction_active_while_the_quick_stop_ramp_runs(drive):
    drive.rig.write(NODE, 0x605E, 0, 2)
    drive.cw(0x06)
    drive.cw(0x0F)
    push_into_fault(drive, 0x0F)
    sws = []
    for _ in range(1000):
        sws.append(drive.cw(0x0F))
        if in_state(sws[-1], State.FAULT):
            break
    assert in_state(sws[0], State.FAULT_REACTION_ACTIVE)
    assert in_state(sws[-1], State.FAULT) and drive.transitions()[-2:] == [13, 14]
    # the collision left the link moving: the reaction ramp took it to rest at 0x6085 before FAULT
    assert len(sws) > 10


# ---- option codes on a moving axis ---------------------------------------------------------------------------

V0 = 200.0          # rad/s, motor: 1.65 rad/s of joint 1


def run_at_speed(drive, **objects):
    """Profile velocity at V0 with the given objects (index: value) written first; returns when steady."""
    rig = drive.rig
    for index, value in objects.items():
        rig.write(NODE, int(index[1:], 16), 0, value)
    rig.write(NODE, 0x6060, 0, 3)
    rig.write(NODE, 0x60FF, 0, round(V0 * drive.k))
    drive.cw(0x06)
    drive.cw(0x0F, cycles=600)
    assert abs(drive.axis.out[OUT_MOTOR_VELOCITY] - V0) < 0.01 * V0


def stop(drive, cw: int, final: State, *, master_dies: bool = False, limit: int = 3000):
    """Give the controlword and run until the axis rests in ``final``; (distance, time) of the stop in motor
    rad and s, from the true motor shaft, and the states seen on the way."""
    rig = drive.rig
    p0 = drive.axis.out[OUT_MOTOR_POSITION]
    t0 = rig.t
    seen = []
    drive.t_slow = None
    rig.rpdo1(NODE, cw, drive.target)
    for _ in range(limit):
        if not master_dies:
            rig.send(0x77F, b"\x05")                  # the master's heartbeat
        frames = [f for f in rig.sync() if f.cob_id == 0x181]
        sw = tpdo1(frames[-1])[0]
        seen.append(next(s for s in MASKS if in_state(sw, s)))
        if drive.t_slow is None and abs(drive.axis.out[OUT_MOTOR_VELOCITY]) < 0.02 * V0:
            drive.t_slow = rig.t - t0
        if seen[-1] is final and abs(drive.axis.out[OUT_MOTOR_VELOCITY]) < 0.01:
            break
    assert seen[-1] is final, f"still {seen[-1]} after {limit} cycles"
    return drive.axis.out[OUT_MOTOR_POSITION] - p0, rig.t - t0, seen


def ramp_distance(v0: float, decel: float) -> float:
    return v0 * v0 / (2.0 * decel)


def brake_distance(drive, v0: float) -> float:
    """Coasting with the brake in: brake torque and Coulomb friction on the whole inertia the motor moves."""
    m = drive.axis.model
    p = drive.axis.fmu.params
    inertia = p.motor_inertia + drive.rig.plant.dyn.mass_matrix(drive.rig.plant.q)[0, 0] / p.gear_ratio ** 2
    return v0 * v0 * inertia / (2.0 * (p.brake_torque + m.drive.friction.coulomb))


def test_quick_stop_decelerates_at_0x6085(drive):
    distances = []
    for decel in (1200.0, 600.0):                     # rad/s², motor
        run_at_speed(drive, x6085=round(decel * drive.k), x605A=2)
        d, t, seen = stop(drive, 0x02, State.SWITCH_ON_DISABLED)
        assert State.QUICK_STOP_ACTIVE in seen
        assert d == pytest.approx(ramp_distance(V0, decel), rel=0.03)
        assert drive.t_slow == pytest.approx(V0 / decel, abs=0.01)   # 98 % of the speed gone
        distances.append(d)
        drive.target = drive.rig.read(NODE, 0x6064)
    assert distances[1] / distances[0] == pytest.approx(2.0, rel=0.03)


def test_quick_stop_option_6_ramps_then_holds_and_16_resumes(drive):
    decel = 900.0
    run_at_speed(drive, x6085=round(decel * drive.k), x605A=6)
    p0 = drive.axis.out[OUT_MOTOR_POSITION]
    _, _, seen = stop(drive, 0x02, State.QUICK_STOP_ACTIVE)
    assert set(seen) == {State.QUICK_STOP_ACTIVE}
    sw = drive.cw(0x02, cycles=800)                   # standing in QUICK STOP ACTIVE, torque on, holding
    assert in_state(sw, State.QUICK_STOP_ACTIVE) and sw & 0x0400
    assert abs(drive.rig.read(NODE, 0x60F4)) < drive.rig.read(NODE, 0x6067)   # on the ramp's end
    assert drive.axis.out[OUT_MOTOR_POSITION] - p0 == pytest.approx(ramp_distance(V0, decel), rel=0.03)
    assert drive.axis.fmu.inputs[8] == 0.0            # brake open: the drive holds, not the brake
    sw = drive.cw(0x0F, cycles=600)                   # transition 16: the profile velocity takes over again
    assert in_state(sw, State.OPERATION_ENABLED) and drive.transitions()[-1] == 16
    assert drive.axis.out[OUT_MOTOR_VELOCITY] == pytest.approx(V0, rel=0.01)


@pytest.mark.parametrize("cw,obj,then", [(0x07, "x605C", State.SWITCHED_ON),
                                         (0x06, "x605B", State.READY_TO_SWITCH_ON)],
                         ids=["disable-operation", "shutdown"])
def test_shutdown_and_disable_operation_codes(drive, cw, obj, then):
    decel = 500.0
    run_at_speed(drive, x6084=round(decel * drive.k), **{obj: 1})          # 1: slow down, then disable
    d, t, seen = stop(drive, cw, then)
    assert seen[0] is State.OPERATION_ENABLED          # slowing down on 0x6084 before the transition
    assert d == pytest.approx(ramp_distance(V0, decel), rel=0.03)
    assert drive.axis.fmu.inputs[8] == 1.0             # brake in after the slow-down
    drive.target = drive.rig.read(NODE, 0x6064)
    run_at_speed(drive, x6084=round(decel * drive.k), **{obj: 0})          # 0: torque off at once, brake
    d, t, seen = stop(drive, cw, then)
    assert seen[0] is then                              # the transition at once, the axis coasting on the brake
    assert d == pytest.approx(brake_distance(drive, V0), rel=0.2)
    assert d < 0.3 * ramp_distance(V0, decel)


@pytest.mark.parametrize("code", [0, 1, 2, 3])
def test_fault_reaction_codes_on_a_lost_master(drive, code):
    slow, quick = 400.0, 1600.0
    rig = drive.rig
    rig.write(NODE, 0x1029, 1, 1)                      # stay OPERATIONAL: keep the TPDOs coming
    rig.write(NODE, 0x1016, 1, (0x7F << 16) | 20)      # watch the master's heartbeat, 20 ms
    run_at_speed(drive, x6084=round(slow * drive.k), x6085=round(quick * drive.k), x605E=code)
    for _ in range(10):                                # heartbeats: from the first one on, it is watched
        rig.send(0x77F, b"\x05")
        rig.sync()
    rig.take()
    t0 = rig.t
    d, t, seen = stop(drive, 0x0F, State.FAULT, master_dies=True)
    emcy = rig.take(0x081)
    assert [e.data[:2] for e in emcy] == [bytes((0x30, 0x81))]       # one EMCY 0x8130: heartbeat lost
    assert rig.read(NODE, 0x603F) == 0x8130
    last_beat = t0 - rig.plant.cycle                                  # seen before the SYNC that made t0
    assert 0.020 < emcy[0].t - last_beat <= 0.021                     # noticed once the 20 ms are over
    # the step under way when it was noticed runs out at speed; the reaction starts with the next one
    coast = V0 * (emcy[0].t - t0 + rig.plant.cycle)
    expected = {0: brake_distance(drive, V0), 1: ramp_distance(V0, slow), 2: ramp_distance(V0, quick)}
    if code in expected:
        assert d - coast == pytest.approx(expected[code], rel=0.1 if code == 0 else 0.03)
    else:                                               # 3: at the torque limit, far harder than either ramp
        assert d - coast < 0.5 * ramp_distance(V0, quick)
    if code:
        assert State.FAULT_REACTION_ACTIVE in seen
