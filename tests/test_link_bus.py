"""The process link (gateway/link_bus.py): CAN frames between two ends exactly as sent, in one packet per batch,
the plant's state beside them without being a frame, and an end that notices its peer is gone."""
import socket

import can
import pytest

from gateway.link_bus import BATCH_FRAMES, LinkBus, pair


@pytest.fixture
def ends():
    a, b = pair()
    run, plant = LinkBus(a, channel="rig0", spin=0.0), LinkBus(b, channel="rig0", spin=0.0)
    yield run, plant
    run.shutdown()
    plant.shutdown()


def _frame(cob, data=b"", **kw):
    return can.Message(arbitration_id=cob, data=data, is_extended_id=kw.pop("ext", False), **kw)


def test_frames_arrive_as_sent_in_order(ends):
    run, plant = ends
    sent = [_frame(0x201, bytes([1, 2, 3, 4, 5, 6, 7, 8]), timestamp=0.001),
            _frame(0x1ABCDEF, b"\x01", ext=True, timestamp=0.002),
            _frame(0x601, is_remote_frame=True, dlc=4, timestamp=0.003),
            _frame(0x080, timestamp=0.004)]                       # the SYNC sends the batch
    for m in sent:
        run.send(m)
    got = [plant.recv(1.0) for _ in sent]
    for m, g in zip(sent, got):
        assert (g.arbitration_id, g.is_extended_id, g.is_remote_frame, g.dlc, bytes(g.data), g.timestamp) == \
               (m.arbitration_id, m.is_extended_id, m.is_remote_frame, m.dlc, bytes(m.data), m.timestamp)
        assert g.is_rx and g.channel == "rig0"
    assert plant.recv(0) is None


def test_a_batch_goes_out_at_sync_or_when_the_sender_waits(ends):
    run, plant = ends
    run.send(_frame(0x201, b"\x00" * 8))
    assert plant.recv(0.05) is None                 # held: the sender has not waited nor sent SYNC
    assert run.recv(0.01) is None                   # the sender waits: what it held goes out first
    assert plant.recv(1.0).arbitration_id == 0x201
    for k in range(BATCH_FRAMES):                   # a full batch goes out by itself
        run.send(_frame(0x300 + k))
    assert len(plant.take_all()) == BATCH_FRAMES


def test_the_plant_state_travels_with_the_frames_and_is_not_a_frame(ends):
    run, plant = ends
    plant.send(_frame(0x181, b"\x37\x12", timestamp=0.005))
    plant.send_state(0.005, [0.1, 0.2], [1.0, -2.0])
    plant.flush()
    assert run.recv(1.0).arbitration_id == 0x181
    assert run.recv(0.05) is None                   # the state is no frame
    state = run.wait_state(0.005, 1.0)
    assert (state.stamp, state.q, state.qd) == (0.005, (0.1, 0.2), (1.0, -2.0))
    assert run.wait_state(0.006, 0.05) is None      # not this SYNC's


def test_an_end_notices_its_peer_has_gone(ends):
    run, plant = ends
    plant.shutdown()
    assert run.recv(0.5) is None
    assert run.peer_closed
    run.send(_frame(0x080))                         # nobody listens: the frame is lost, as on an empty bus
    assert run.recv(0) is None


def test_a_wait_does_the_idle_work_it_is_given(ends):
    run, plant = ends
    done = []
    r, w = socket.socketpair()
    plant.idle = lambda: (done.append(1), False)[1]  # nothing to do: the wait sleeps on the fd too
    plant.idle_fd = r.fileno()
    assert plant.recv(0.05) is None
    assert done                                       # asked at least once before it slept
    r.close()
    w.close()
