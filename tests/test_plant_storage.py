"""Parameters stored by the drives (0x1010 "save") survive a restart of the plant; 0x1011 "load" and a reset
bring the factory values back. The tuning must also be what the physics runs with, not only what SDO reads."""
import struct

import pytest

from gateway.protocol import nmt
from plant_helpers import Lockstep

SAVE, LOAD = 0x65766173, 0x64616F6C
NODE = 2
TUNING = {0x2000: 20.0, 0x2001: 0.3, 0x2002: 0.05, 0x2003: 1200.0, 0x2004: 0.8, 0x2005: 0.5, 0x2006: 3e-4,
          0x2007: 1e-4}
FMU_NAMES = {0x2000: "pos_kp", 0x2001: "vel_kp", 0x2002: "vel_ti", 0x2003: "current_bw", 0x2004: "vel_ff_gain",
             0x2005: "torque_ff_gain", 0x2006: "vel_filter_tc", 0x2007: "torque_filter_tc"}


def remap_tpdo1(rig):
    """TPDO1 = statusword + velocity actual, sent every 2nd SYNC (CiA 301's re-mapping procedure)."""
    rig.write(NODE, 0x1800, 1, 0x80000182)
    rig.write(NODE, 0x1A00, 0, 0)
    rig.write(NODE, 0x1A00, 1, 0x60410010)
    rig.write(NODE, 0x1A00, 2, 0x606C0020)
    rig.write(NODE, 0x1A00, 0, 2)
    rig.write(NODE, 0x1800, 2, 2)
    rig.write(NODE, 0x1800, 1, 0x40000182)


def tpdo1_frames(rig, syncs):
    rig.start_operational(NODE)
    return [f for f in rig.sync(syncs) if f.cob_id == 0x182]


def effective(rig):
    params = rig.plant.axis(NODE).fmu.params
    return {i: getattr(params, name) for i, name in FMU_NAMES.items()}


def float32(x):
    return struct.unpack("<f", struct.pack("<f", x))[0]


def test_saved_tuning_and_mapping_come_back_in_a_new_plant(tmp_path):
    with Lockstep((NODE,), storage=tmp_path) as rig:
        factory = {i: rig.read(NODE, i) for i in TUNING}
        factory_window = rig.read(NODE, 0x6065)
        for index, value in TUNING.items():
            rig.write(NODE, index, 0, value)
        remap_tpdo1(rig)
        rig.write(NODE, 0x1010, 1, SAVE)
        rig.write(NODE, 0x6065, 0, 1234)                           # written after the save: not kept
        assert effective(rig) == pytest.approx({i: float32(v) for i, v in TUNING.items()})
    with Lockstep((NODE,), storage=tmp_path) as rig:
        assert {i: rig.read(NODE, i) for i in TUNING} == pytest.approx({i: float32(v) for i, v in TUNING.items()})
        assert effective(rig) == pytest.approx({i: float32(v) for i, v in TUNING.items()})
        assert rig.read(NODE, 0x6065) == factory_window
        assert [rig.read(NODE, 0x1A00, s) for s in (0, 1, 2)] == [2, 0x60410010, 0x606C0020]
        frames = tpdo1_frames(rig, 10)
        assert len(frames) == 5 and all(len(f.data) == 6 for f in frames)         # every 2nd SYNC, 16 + 32 bits
        statusword, velocity = struct.unpack("<Hi", frames[-1].data)
        assert statusword & 0x4F == 0x40 and velocity == rig.read(NODE, 0x606C)
        rig.write(NODE, 0x1011, 1, LOAD)
        # restore takes effect at the next reset: until then the drive runs with what it has
        assert rig.read(NODE, 0x2001) == pytest.approx(float32(TUNING[0x2001]))
        rig.nmt(nmt.RESET_NODE, NODE)
        assert {i: rig.read(NODE, i) for i in TUNING} == factory
        assert effective(rig) == pytest.approx(factory)
        assert [rig.read(NODE, 0x1A00, s) for s in (0, 1, 2)] == [2, 0x60410010, 0x60640020]
    with Lockstep((NODE,), storage=tmp_path) as rig:                 # and so it stays
        assert {i: rig.read(NODE, i) for i in TUNING} == factory
        frames = tpdo1_frames(rig, 4)
        assert len(frames) == 4 and all(len(f.data) == 6 for f in frames)
