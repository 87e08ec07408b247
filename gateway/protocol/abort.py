"""SDO abort codes (CiA 301, table "SDO abort codes") and the exception that carries one.

A server hook raises ``SdoAbort(code)`` to refuse a request; the SDO server turns it into the abort frame.
"""
from __future__ import annotations

TOGGLE_NOT_ALTERNATED = 0x05030000
TIMED_OUT = 0x05040000
UNKNOWN_COMMAND = 0x05040001
INVALID_BLOCK_SIZE = 0x05040002
INVALID_SEQUENCE = 0x05040003
CRC_ERROR = 0x05040004
OUT_OF_MEMORY = 0x05040005
UNSUPPORTED_ACCESS = 0x06010000
READ_WRITE_ONLY = 0x06010001
WRITE_READ_ONLY = 0x06010002
NO_OBJECT = 0x06020000
CANNOT_MAP = 0x06040041
PDO_LENGTH_EXCEEDED = 0x06040042
PARAMETER_INCOMPATIBLE = 0x06040043
INTERNAL_INCOMPATIBLE = 0x06040047
HARDWARE_ERROR = 0x06060000
LENGTH_MISMATCH = 0x06070010
LENGTH_TOO_HIGH = 0x06070012
LENGTH_TOO_LOW = 0x06070013
NO_SUBINDEX = 0x06090011
INVALID_VALUE = 0x06090030
VALUE_TOO_HIGH = 0x06090031
VALUE_TOO_LOW = 0x06090032
MAX_LESS_THAN_MIN = 0x06090036
NO_RESOURCE = 0x060A0023
GENERAL_ERROR = 0x08000000
CANNOT_STORE = 0x08000020
LOCAL_CONTROL = 0x08000021
DEVICE_STATE = 0x08000022
NO_OD = 0x08000023
NO_DATA = 0x08000024

TEXTS: dict[int, str] = {
    TOGGLE_NOT_ALTERNATED: "toggle bit not alternated",
    TIMED_OUT: "SDO protocol timed out",
    UNKNOWN_COMMAND: "client/server command specifier not valid or unknown",
    INVALID_BLOCK_SIZE: "invalid block size",
    INVALID_SEQUENCE: "invalid sequence number",
    CRC_ERROR: "CRC error",
    OUT_OF_MEMORY: "out of memory",
    UNSUPPORTED_ACCESS: "unsupported access to an object",
    READ_WRITE_ONLY: "attempt to read a write only object",
    WRITE_READ_ONLY: "attempt to write a read only object",
    NO_OBJECT: "object does not exist in the object dictionary",
    CANNOT_MAP: "object cannot be mapped to the PDO",
    PDO_LENGTH_EXCEEDED: "the number and length of the objects to be mapped would exceed PDO length",
    PARAMETER_INCOMPATIBLE: "general parameter incompatibility reason",
    INTERNAL_INCOMPATIBLE: "general internal incompatibility in the device",
    HARDWARE_ERROR: "access failed due to a hardware error",
    LENGTH_MISMATCH: "data type does not match, length of service parameter does not match",
    LENGTH_TOO_HIGH: "data type does not match, length of service parameter too high",
    LENGTH_TOO_LOW: "data type does not match, length of service parameter too low",
    NO_SUBINDEX: "sub-index does not exist",
    INVALID_VALUE: "invalid value for parameter",
    VALUE_TOO_HIGH: "value of parameter written too high",
    VALUE_TOO_LOW: "value of parameter written too low",
    MAX_LESS_THAN_MIN: "maximum value is less than minimum value",
    NO_RESOURCE: "resource not available: SDO connection",
    GENERAL_ERROR: "general error",
    CANNOT_STORE: "data cannot be transferred or stored to the application",
    LOCAL_CONTROL: "data cannot be transferred or stored to the application because of local control",
    DEVICE_STATE: "data cannot be transferred or stored to the application because of the present device state",
    NO_OD: "object dictionary dynamic generation fails or no object dictionary is present",
    NO_DATA: "no data available",
}


def lookup(code: int) -> str:
    """The standard text of an abort code ("unknown abort code" for codes CiA 301 does not define)."""
    return TEXTS.get(code, "unknown abort code")


def describe(code: int) -> str:
    return f"0x{code:08X} {lookup(code)}"


class SdoAbort(Exception):
    """An SDO transfer refused with a CiA 301 abort code; ``str()`` is e.g.
    ``0x06090031 value of parameter written too high``. ``detail`` (optional) says why, for logs."""

    def __init__(self, code: int, detail: str = ""):
        self.code = int(code)
        self.detail = detail
        super().__init__(describe(self.code) + (f" ({detail})" if detail else ""))
