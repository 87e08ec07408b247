"""The wire-time model of the virtual bus: frame lengths with exact stuffing, arbitration by identifier, late
frames when a cycle does not fit — measured against the frame-length formula of DESIGN.md §2."""
import random

import can
import numpy as np

import drives
from gateway.bus import open_bus
from gateway.busload import compute
from gateway.master import Master, MasterConfig
from gateway.pdo_layout import LAYOUTS
from gateway.protocol.cia402 import Mode
from gateway.protocol.framelen import frame_bits
from gateway.wire import stuffed_bits


def test_frame_length_formula_matches_the_bounds():
    assert [frame_bits(n) for n in (0, 8)] == [47, 111]
    assert [frame_bits(n, stuffing=True) for n in (0, 2, 8)] == [55, 75, 135]      # 55 + 10n


def test_exact_stuffing_lies_between_nominal_and_worst_case():
    rng = random.Random(3)
    for _ in range(500):
        n = rng.randint(0, 8)
        msg = can.Message(arbitration_id=rng.randint(0, 0x7FF), data=bytes(rng.randint(0, 255) for _ in range(n)),
                          is_extended_id=False)
        assert frame_bits(n) <= stuffed_bits(msg) <= frame_bits(n, stuffing=True)
    # all-zero data stuffs a bit every four after the first five: near the worst case
    zeros = stuffed_bits(can.Message(arbitration_id=0, data=bytes(8), is_extended_id=False))
    assert zeros > frame_bits(8) + 12


def test_sync_wins_arbitration_over_queued_rpdos():
    a = open_bus("virtual:wire-arb@1000000", wire_clock="sim")
    b = open_bus("virtual:wire-arb@1000000", wire_clock="sim")
    try:
        for k in range(6):       # six 8-byte RPDOs queued at 0.7 ms, SYNC due at 1 ms
            a.send(can.Message(arbitration_id=0x201 + k, data=bytes(8), timestamp=0.0007, is_extended_id=False))
        a.send(can.Message(arbitration_id=0x80, data=b"", timestamp=0.001, is_extended_id=False))
        a.advance(0.01)
        order = []
        while (m := b.recv(0)) is not None:
            order.append((m.arbitration_id, m.timestamp))
    finally:
        a.shutdown()
        b.shutdown()
    ids = [i for i, _ in order]
    # RPDOs whose transmission started before 1 ms go first; then SYNC beats the rest
    assert ids.index(0x80) not in (0, len(ids) - 1)
    assert ids[ids.index(0x80) + 1:] == sorted(ids[ids.index(0x80) + 1:])
    stamps = [t for _, t in order]
    assert stamps == sorted(stamps)
    assert stamps[-1] > 0.0007 + 6 * frame_bits(8) * 1e-6       # the wire was busy the whole time


def _late_frames(nodes, cycle: float, cycles: int = 300) -> tuple[int, int]:
    spec = f"virtual:wire-run-{len(nodes)}-{int(cycle * 1e6)}@1000000"
    # the first bus on the channel makes its wire: every frame as long as worst-case stuffing makes it
    keeper = open_bus(spec, wire_clock="sim", stuffing="worst")
    plant = drives.serve(spec, nodes=nodes, threaded=False)
    master = Master(spec, MasterConfig(nodes=tuple(nodes), cycle=cycle), pump=plant.pump)
    try:
        master.boot()
        master.start()
        master.enable()
        before = master.stats.late_frames
        for _ in range(cycles):
            master.cycle()
        return master.stats.late_frames - before, cycles
    finally:
        master.close()
        plant.close()
        keeper.shutdown()


def test_a_cycle_that_does_not_fit_shows_up_as_late_frames():
    # four axes at 1 ms need 113 % of the wire with worst-case stuffing: a backlog builds, TPDOs come late
    # (more axes starve the lowest-priority RPDOs altogether: the drives then never get their enable command)
    layout = LAYOUTS[Mode.CYCLIC_SYNC_POSITION]
    assert compute(layout, 4, 1e-3, 1_000_000).load_worst > 1.0
    late, n = _late_frames((1, 2, 3, 4), 1e-3)
    assert late > n // 2
    # three fit (87 %): nothing is late
    assert compute(layout, 3, 1e-3, 1_000_000).fits
    late, n = _late_frames((1, 2, 3), 1e-3)
    assert late == 0
