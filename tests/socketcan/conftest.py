"""Fixtures for the socketcan tests: the vcan channels, and a peer in another process."""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from .can_peer import PEER_SCRIPT

# Inside the VM code runs ~35x slower and a Python process takes seconds to import python-can:
# bounds here are for a hung peer, never for speed.
PEER_WAIT = 60.0


def _need_link(name: str) -> str:
    if not Path("/sys/class/net", name).exists():
        pytest.fail(f"{name} does not exist: run these tests with `python tools/socketcan_tests.py`", pytrace=False)
    return name


@pytest.fixture
def vcan0() -> str:
    return _need_link("vcan0")


@pytest.fixture
def vcan1() -> str:
    return _need_link("vcan1")


@pytest.fixture
def can_utils() -> dict[str, str]:
    tools = {name: shutil.which(name) for name in ("cansend", "candump")}
    missing = [name for name, path in tools.items() if path is None]
    if missing:
        pytest.fail(f"{', '.join(missing)} not found: apt-get install -y can-utils", pytrace=False)
    return tools


@pytest.fixture
def peer():
    """Start `can_peer.py ARGS...` in another process; every one started is stopped at the end."""
    started: list[subprocess.Popen] = []

    def start(*args: str) -> subprocess.Popen:
        proc = subprocess.Popen([sys.executable, str(PEER_SCRIPT), *args], stdin=subprocess.PIPE,
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                env={**os.environ, "PYTHONUNBUFFERED": "1"})
        started.append(proc)
        return proc

    yield start
    for proc in started:
        if proc.poll() is None:
            proc.kill()
        proc.communicate()
