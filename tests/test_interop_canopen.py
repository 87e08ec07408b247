"""The python ``canopen`` library as the master of our drives: the peer a user is most likely to point at them.

A threaded plant on a virtual channel; on the other side canopen.Network with BaseNode402 built from our EDS:
SDO read/write (expedited and segmented), PDO configuration through node.tpdo / node.rpdo read and save,
NMT, the 402 state machine by ``setup_402_state_machine`` and ``state = 'OPERATION ENABLED'``, then CSP motion
streamed by its RPDO on canopen's own SYNC producer, with a fault and ``reset_from_fault`` at the end.
"""
import time
import uuid

import canopen
import pytest
from ruckig import InputParameter, OutputParameter, Result, Ruckig

import drives
from gateway.bus import open_bus

NODE = 2
CYCLE = 0.004            # a relaxed SYNC period: two cores are shared with the rest of the suite


@pytest.fixture
def peer():
    channel = f"plant-interop-{uuid.uuid4().hex[:10]}"
    plant = drives.serve(f"virtual:{channel}", nodes=(1, NODE), robot="weld6")
    network = canopen.Network(open_bus(f"virtual:{channel}"))
    network.connect()
    node = canopen.BaseNode402(NODE, str(drives.SERVO_EDS))
    network.add_node(node)
    try:
        yield plant, network, node
    finally:
        network.sync.stop()
        for pdo in list(node.rpdo.values()):
            pdo.stop()
        network.disconnect()
        plant.close()
        plant.check()


def wait_until(condition, timeout=5.0):
    end = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < end, "not within the time a loaded machine needs"
        time.sleep(0.005)


def test_sdo_through_canopen(peer):
    plant, network, node = peer
    assert node.sdo["Device type"].raw == 0x00020192
    assert node.sdo[0x1008].raw == node.object_dictionary[0x1008].default        # segmented upload, the EDS's
    assert node.sdo["Axis name"].raw == "joint_2_l"
    window = node.sdo["Following error window"].raw
    node.sdo["Following error window"].raw = window // 2
    assert node.sdo["Following error window"].raw == window // 2
    assert plant.axis(NODE).dev.values[(0x6065, 0)] == window // 2
    node.sdo["Velocity loop gain"].raw = 0.25                               # REAL32 into the physics
    assert plant.axis(NODE).fmu.params.vel_kp == pytest.approx(0.25)
    with pytest.raises(canopen.SdoAbortedError) as err:
        node.sdo["Statusword"].raw = 0                                       # read-only
    assert err.value.code == 0x06010002
    with pytest.raises(canopen.SdoAbortedError) as err:
        node.sdo["Modes of operation"].raw = 2                               # velocity mode: not supported
    assert err.value.code == 0x06090030


def test_pdo_configuration_read_and_save_then_frames(peer):
    plant, network, node = peer
    node.tpdo.read()
    node.rpdo.read()
    assert [v.index for v in node.tpdo[1]] == [0x6041, 0x6064]
    assert [v.index for v in node.rpdo[1]] == [0x6040, 0x607A]
    t2 = node.tpdo[2]
    t2.clear()
    t2.add_variable("Velocity actual value")
    t2.add_variable("Torque actual value")
    t2.add_variable("Current actual value")
    t2.trans_type = 1
    t2.enabled = True
    t2.save()
    values = plant.axis(NODE).dev.values
    assert [values[(0x1A01, s)] for s in range(4)] == [3, 0x606C0020, 0x60770010, 0x60780010]
    node.nmt.state = "OPERATIONAL"
    network.sync.start(CYCLE)
    assert t2.wait_for_reception(timeout=2.0) is not None
    assert t2.wait_for_reception(timeout=2.0) is not None
    torque = t2["Torque actual value"].raw
    # the joint holds nothing yet (brake in): the TPDO carries what the dictionary says
    assert torque == values[(0x6077, 0)] == 0
    assert t2["Velocity actual value"].raw == values[(0x606C, 0)]


def test_base_node_402_enables_and_streams_a_csp_move(peer):
    plant, network, node = peer
    axis = plant.axis(NODE)
    node.sdo["Communication cycle period"].raw = round(CYCLE * 1e6)   # on this node only: the plant follows
    assert plant.cycle == CYCLE
    node.tpdo.read()
    node.rpdo.read()
    node.rpdo[1].trans_type = 1                        # the targets act at the next SYNC, as CSP wants
    node.rpdo[1].save()
    node.nmt.state = "OPERATIONAL"
    network.sync.start(CYCLE)
    node.setup_402_state_machine(read_pdos=False)
    wait_until(lambda: plant.synced)
    node.check_statusword(timeout=2.0)                 # a TPDO1 seen since the subscription
    assert node.state == "SWITCH ON DISABLED"
    node.op_mode = "CYCLIC SYNCHRONOUS POSITION"
    assert node.op_mode == "CYCLIC SYNCHRONOUS POSITION"
    node.tpdo[1].wait_for_reception(timeout=2.0)
    here = node.tpdo[1]["Position actual value"].raw
    node.rpdo[1]["Target position"].raw = here         # hold where it is when the power stage comes on
    node.rpdo[1].start(CYCLE)
    node.state = "OPERATION ENABLED"
    assert node.state == "OPERATION ENABLED" and axis.psm.state.value == "OPERATION ENABLED"

    # a jerk-limited 0.05 rad move of joint 2 planned on the master's side, one target per SYNC
    k = axis.model.increments_per_link_rad
    robot = plant.robot
    otg, inp, out = Ruckig(1, CYCLE), InputParameter(1), OutputParameter(1)
    inp.current_position, inp.current_velocity, inp.current_acceleration = [here / k], [0.0], [0.0]
    inp.target_position = [here / k + 0.05]
    inp.max_velocity, inp.max_acceleration, inp.max_jerk = [0.5], [robot.a_max[1]], [robot.j_max[1]]
    result = Result.Working
    while result == Result.Working:
        node.tpdo[1].wait_for_reception(timeout=2.0)   # one step per SYNC answered
        result = otg.update(inp, out)
        out.pass_to_input(inp)
        node.rpdo[1]["Target position"].raw = round(inp.current_position[0] * k)
        node.rpdo[1].update()
    goal = round((here / k + 0.05) * k)
    window = node.sdo["Position window"].raw
    wait_until(lambda: abs(node.tpdo[1]["Position actual value"].raw - goal) <= window)
    assert axis.fault_code == 0 and node.state == "OPERATION ENABLED"
    assert axis.link_position == pytest.approx(goal / k, abs=0.002)     # the arm is there (gravity sags)
    assert plant.time > 0.05 / 0.5                                        # the plant ran on canopen's SYNC

    # a following-error fault, then canopen's own recovery
    node.sdo["Following error window"].raw = 1000
    node.rpdo[1]["Target position"].raw = goal + 50 * 1000
    node.rpdo[1].update()
    wait_until(lambda: node.state == "FAULT")
    assert node.sdo["Error code"].raw == 0x8611
    node.sdo["Following error window"].raw = 7_000_000
    node.rpdo[1]["Target position"].raw = node.sdo["Position actual value"].raw
    node.rpdo[1].update()
    node.reset_from_fault()
    assert node.state == "OPERATION ENABLED" and axis.fault_code == 0
