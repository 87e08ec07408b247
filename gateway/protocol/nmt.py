"""NMT (CiA 301 §7.2.8): commands on COB-ID 0x000, node states and their heartbeat bytes."""
from __future__ import annotations

NMT_COB_ID = 0x000
HEARTBEAT_BASE = 0x700

START = 0x01
STOP = 0x02
ENTER_PRE_OPERATIONAL = 0x80
RESET_NODE = 0x81
RESET_COMMUNICATION = 0x82

COMMAND_NAMES = {
    START: "start remote node",
    STOP: "stop remote node",
    ENTER_PRE_OPERATIONAL: "enter pre-operational",
    RESET_NODE: "reset node",
    RESET_COMMUNICATION: "reset communication",
}

INITIALISING = "INITIALISING"
PRE_OPERATIONAL = "PRE-OPERATIONAL"
OPERATIONAL = "OPERATIONAL"
STOPPED = "STOPPED"

#: heartbeat / boot-up byte of each state (boot-up is sent once, leaving INITIALISING)
STATE_BYTE = {INITIALISING: 0x00, STOPPED: 0x04, OPERATIONAL: 0x05, PRE_OPERATIONAL: 0x7F}
BYTE_STATE = {v: k for k, v in STATE_BYTE.items()}
BOOT_UP = 0x00


class NmtError(ValueError):
    """A malformed NMT or heartbeat frame."""


def command_frame(command: int, node_id: int = 0) -> bytes:
    """NMT command frame data for a node (0 = all nodes)."""
    if command not in COMMAND_NAMES:
        raise NmtError(f"NMT command 0x{command:02X} is not one of {sorted(COMMAND_NAMES)}")
    if not 0 <= node_id <= 127:
        raise NmtError(f"NMT node id {node_id} is outside 0..127")
    return bytes((command, node_id))


def parse_command(data: bytes) -> tuple[int, int]:
    """(command, node id) of an NMT frame."""
    if len(data) != 2:
        raise NmtError(f"NMT frame has {len(data)} data bytes, expected 2")
    return data[0], data[1]


def heartbeat_frame(state: str) -> bytes:
    return bytes((STATE_BYTE[state] & 0x7F,))


def parse_heartbeat(data: bytes) -> str:
    """State named by a heartbeat (or boot-up) frame; the toggle bit 7 (node guarding) is ignored."""
    if len(data) != 1:
        raise NmtError(f"heartbeat frame has {len(data)} data bytes, expected 1")
    try:
        return BYTE_STATE[data[0] & 0x7F]
    except KeyError:
        raise NmtError(f"heartbeat state byte 0x{data[0]:02X} is not a CiA 301 state") from None
