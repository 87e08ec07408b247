"""pytest plugin (entry point ``pytest11``): fixtures that give a test a fresh plant and a master.

    def test_j2_holds_against_gravity(hil_master, hil_plant):
        fb = hil_master.cycle()                       # booted, started, enabled: hold where it is
        assert abs(hil_plant.axis(2).shaft_torque) > 100

Fixtures:
- ``hil_channel``: a virtual CAN channel of this test alone (``virtual:<name>``).
- ``hil_settings``: a dict (robot, nodes, cycle) a test or conftest overrides to shape the other fixtures.
- ``hil_plant``: simulated drives on that channel. Cooperative (lockstep, deterministic) when the test also
  asks for ``hil_master``; threaded otherwise, so a controller of the user's own sees drives that answer by
  themselves, as real ones do.
- ``hil_master``: our CANopen master on the same channel, booted, started and enabled (CSP), pumping the plant.
Imports stay inside the fixtures: loading this plugin must not cost a test session anything.
"""
from __future__ import annotations

import itertools

import pytest

_counter = itertools.count()


@pytest.fixture
def hil_settings() -> dict:
    """Override in a test module or conftest: {"robot": "weld6", "nodes": (1, ..., 6), "cycle": 1e-3}."""
    return {"robot": "weld6", "nodes": (1, 2, 3, 4, 5, 6), "cycle": 1e-3}


@pytest.fixture
def hil_channel(request) -> str:
    name = "".join(c if c.isalnum() else "-" for c in request.node.name)[:40]
    return f"virtual:hil-{name}-{next(_counter)}"


@pytest.fixture
def hil_plant(request, hil_channel, hil_settings, tmp_path):
    from drives.plant import Plant
    cooperative = "hil_master" in request.fixturenames
    plant = Plant(hil_channel, hil_settings["nodes"], hil_settings["robot"], storage=tmp_path / "parameters",
                  threaded=not cooperative).start()
    yield plant
    plant.close()
    plant.check()


@pytest.fixture
def hil_master(hil_plant, hil_channel, hil_settings):
    from gateway.master import Master, MasterConfig
    config = MasterConfig(nodes=tuple(hil_settings["nodes"]), cycle=hil_settings["cycle"])
    master = Master(hil_channel, config, robot=hil_plant.robot,
                    pump=hil_plant.pump if not hil_plant.threaded else None)
    master.boot()
    master.start()
    master.enable()
    yield master
    master.close()
