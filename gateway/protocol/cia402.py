"""CiA 402 words both sides read: statusword states, controlword commands, modes of operation.

The masks and values are those of DESIGN.md §7 (CiA 402-2). The device's state machine lives in
``drives/cia402.py``; the master only decodes statuswords and builds controlwords with these.
"""
from __future__ import annotations

import enum


class State(enum.Enum):
    NOT_READY_TO_SWITCH_ON = "NOT READY TO SWITCH ON"
    SWITCH_ON_DISABLED = "SWITCH ON DISABLED"
    READY_TO_SWITCH_ON = "READY TO SWITCH ON"
    SWITCHED_ON = "SWITCHED ON"
    OPERATION_ENABLED = "OPERATION ENABLED"
    QUICK_STOP_ACTIVE = "QUICK STOP ACTIVE"
    FAULT_REACTION_ACTIVE = "FAULT REACTION ACTIVE"
    FAULT = "FAULT"

    def __str__(self) -> str:
        return self.value


# (mask, value, state); the 0x4F masks first so that bit 5 does not matter where the standard says so.
STATUS_PATTERNS = (
    (0x4F, 0x00, State.NOT_READY_TO_SWITCH_ON),
    (0x4F, 0x40, State.SWITCH_ON_DISABLED),
    (0x6F, 0x21, State.READY_TO_SWITCH_ON),
    (0x6F, 0x23, State.SWITCHED_ON),
    (0x6F, 0x27, State.OPERATION_ENABLED),
    (0x6F, 0x07, State.QUICK_STOP_ACTIVE),
    (0x4F, 0x0F, State.FAULT_REACTION_ACTIVE),
    (0x4F, 0x08, State.FAULT),
)

# The state bits a device shows in each state (bit 5 "quick stop" is active low: set when *not* quick-stopping).
STATE_BITS = {
    State.NOT_READY_TO_SWITCH_ON: 0x0000,
    State.SWITCH_ON_DISABLED: 0x0040,
    State.READY_TO_SWITCH_ON: 0x0021,
    State.SWITCHED_ON: 0x0023,
    State.OPERATION_ENABLED: 0x0027,
    State.QUICK_STOP_ACTIVE: 0x0007,
    State.FAULT_REACTION_ACTIVE: 0x000F,
    State.FAULT: 0x0008,
}

# Statusword bits beside the state.
SW_VOLTAGE_ENABLED = 1 << 4
SW_QUICK_STOP = 1 << 5
SW_WARNING = 1 << 7
SW_REMOTE = 1 << 9
SW_TARGET_REACHED = 1 << 10
SW_INTERNAL_LIMIT = 1 << 11
SW_OMS12 = 1 << 12          # CSP/CSV/CST: drive follows the command value; PP: set-point acknowledge;
                            # PV: speed = 0; HM: homing attained
SW_OMS13 = 1 << 13          # CSP/PP: following error; HM: homing error; PV: max slippage

# Controlword commands (value, mask) — CiA 402 table "device control commands".
CW_SHUTDOWN = 0x06
CW_SWITCH_ON = 0x07
CW_ENABLE_OPERATION = 0x0F
CW_DISABLE_VOLTAGE = 0x00
CW_QUICK_STOP = 0x02
CW_DISABLE_OPERATION = 0x07
CW_FAULT_RESET = 0x80
CW_NEW_SET_POINT = 1 << 4       # PP; HM: homing operation start
CW_CHANGE_SET_IMMEDIATELY = 1 << 5
CW_ABS_REL = 1 << 6
CW_HALT = 1 << 8


class Command(enum.Enum):
    SHUTDOWN = "shutdown"
    SWITCH_ON = "switch on"
    ENABLE_OPERATION = "enable operation"
    DISABLE_VOLTAGE = "disable voltage"
    QUICK_STOP = "quick stop"
    DISABLE_OPERATION = "disable operation"   # same bits as switch on; meaning depends on the state
    NONE = "none"


def decode_command(controlword: int) -> Command:
    """The device-control command in a controlword (bit 7, fault reset, is an edge: see the device)."""
    if controlword & 0x02 == 0:
        return Command.DISABLE_VOLTAGE
    if controlword & 0x06 == 0x02:
        return Command.QUICK_STOP
    if controlword & 0x07 == 0x06:
        return Command.SHUTDOWN
    if controlword & 0x0F == 0x07:
        return Command.SWITCH_ON
    if controlword & 0x0F == 0x0F:
        return Command.ENABLE_OPERATION
    return Command.NONE


def decode_state(statusword: int) -> State:
    for mask, value, state in STATUS_PATTERNS:
        if statusword & mask == value:
            return state
    # Every 7-bit pattern not listed is reserved; report it as "not ready" rather than guess.
    return State.NOT_READY_TO_SWITCH_ON


class Mode(enum.IntEnum):
    """Modes of operation (0x6060 / 0x6061)."""
    NONE = 0
    PROFILE_POSITION = 1
    PROFILE_VELOCITY = 3
    HOMING = 6
    CYCLIC_SYNC_POSITION = 8
    CYCLIC_SYNC_VELOCITY = 9
    CYCLIC_SYNC_TORQUE = 10

    @property
    def short(self) -> str:
        return _SHORT[self]


_SHORT = {Mode.NONE: "-", Mode.PROFILE_POSITION: "PP", Mode.PROFILE_VELOCITY: "PV", Mode.HOMING: "HM",
          Mode.CYCLIC_SYNC_POSITION: "CSP", Mode.CYCLIC_SYNC_VELOCITY: "CSV", Mode.CYCLIC_SYNC_TORQUE: "CST"}

# 0x6502 supported drive modes: bit n-1 for mode n (pp=bit0, pv=bit2, hm=bit5, csp=bit7, csv=bit8, cst=bit9).
SUPPORTED_MODES_BITS = sum(1 << (m - 1) for m in Mode if m != Mode.NONE)


def describe_statusword(statusword: int) -> str:
    """One line for humans: state and the flags set."""
    flags = [name for bit, name in ((SW_VOLTAGE_ENABLED, "voltage"), (SW_WARNING, "warning"),
                                    (SW_REMOTE, "remote"), (SW_TARGET_REACHED, "target reached"),
                                    (SW_INTERNAL_LIMIT, "internal limit"), (SW_OMS12, "bit12"),
                                    (SW_OMS13, "bit13")) if statusword & bit]
    return f"0x{statusword:04X} {decode_state(statusword)}" + (f" ({', '.join(flags)})" if flags else "")
