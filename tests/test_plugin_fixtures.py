"""The pytest plugin's fixtures, used the way a user's HIL test would use them."""
import numpy as np

from gateway.protocol.cia402 import State


def test_master_fixture_gives_enabled_drives_holding_against_gravity(hil_master, hil_plant):
    for _ in range(300):                # the drives take the load over from the brakes
        fb = hil_master.cycle()
    assert all(s is State.OPERATION_ENABLED for s in fb.states)
    g = hil_plant.dyn.gravity(hil_plant.q)
    # J2 holds the arm: the gear carries the gravity torque the model predicts
    assert abs(hil_plant.axis(2).shaft_torque - g[1]) < 0.02 * abs(g[1])
    assert abs(g[1]) > 100


def test_master_fixture_moves_a_joint(hil_master, hil_plant):
    q0 = hil_master.feedback_positions
    for k in range(1, 501):
        q = q0.copy()
        q[0] += 0.1 * k / 500          # 0.2 rad/s ramp on J1
        hil_master.cycle(q)
    for _ in range(200):
        hil_master.cycle(q)
    assert abs(hil_plant.q[0] - (q0[0] + 0.1)) < 1e-4


def test_plant_alone_is_threaded_and_answers_sdo(hil_plant, hil_channel):
    from gateway.bus import open_bus
    from gateway.sdo_client import BusFrameIO, SdoClient
    assert hil_plant.threaded
    bus = open_bus(hil_channel)
    try:
        sdo = SdoClient(BusFrameIO(bus), 3, od=hil_plant.od)
        assert sdo.read(0x1000, 0) == 0x00020192
        assert sdo.read(0x6041, 0) & 0x4F == 0x40           # SWITCH ON DISABLED after power-on
    finally:
        bus.shutdown()


def test_each_test_gets_its_own_channel(hil_channel):
    assert hil_channel.startswith("virtual:hil-")
