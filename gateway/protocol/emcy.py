"""EMCY (CiA 301 §7.2.7): frame codec, error-register bits, the error codes this project uses.

Frame: error code u16 LE, error register (0x1001) u8, 5 manufacturer-specific bytes; COB-ID 0x80 + node id.
"""
from __future__ import annotations

import struct
from dataclasses import dataclass

EMCY_BASE = 0x080
_FRAME = struct.Struct("<HB5s")

# error register 0x1001 bits
GENERIC = 0x01
CURRENT = 0x02
VOLTAGE = 0x04
TEMPERATURE = 0x08
COMMUNICATION = 0x10
DEVICE_PROFILE = 0x20
MANUFACTURER = 0x80

NO_ERROR = 0x0000
GENERIC_ERROR = 0x1000
CONTINUOUS_OVERCURRENT = 0x2310
SHORT_CIRCUIT = 0x2320
DC_OVERVOLTAGE = 0x3210
DC_UNDERVOLTAGE = 0x3220
DEVICE_OVERTEMPERATURE = 0x4210
CONTACT_1 = 0x5441
SOFTWARE_INTERNAL = 0x6100
PARAMETER_ERROR = 0x6320
SENSOR = 0x7300
CAN_OVERRUN = 0x8110
CAN_ERROR_PASSIVE = 0x8120
HEARTBEAT = 0x8130
BUS_OFF_RECOVERED = 0x8140
PDO_LENGTH = 0x8210
PDO_LENGTH_EXCEEDED = 0x8220
SYNC_LENGTH = 0x8240
FOLLOWING_ERROR = 0x8611
REFERENCE_LIMIT = 0x8612
SYNC_CONTROLLER = 0x8700
MANUFACTURER_SPECIFIC = 0xFF00

#: names as CiA 301 / CiA 402 give them (402 names where the profile defines the code)
CODES: dict[int, str] = {
    NO_ERROR: "error reset or no error",
    GENERIC_ERROR: "generic error",
    CONTINUOUS_OVERCURRENT: "continuous over current",
    SHORT_CIRCUIT: "short circuit / earth leakage",
    DC_OVERVOLTAGE: "DC link over-voltage",
    DC_UNDERVOLTAGE: "DC link under-voltage",
    DEVICE_OVERTEMPERATURE: "excess temperature device",
    CONTACT_1: "contact 1 (enable input / safe torque off)",
    SOFTWARE_INTERNAL: "internal software",
    PARAMETER_ERROR: "parameter error",
    SENSOR: "sensor (position encoder)",
    CAN_OVERRUN: "CAN overrun (objects lost)",
    CAN_ERROR_PASSIVE: "CAN in error passive mode",
    HEARTBEAT: "life guard error or heartbeat error",
    BUS_OFF_RECOVERED: "recovered from bus off",
    PDO_LENGTH: "PDO not processed due to length error",
    PDO_LENGTH_EXCEEDED: "PDO length exceeded",
    SYNC_LENGTH: "unexpected SYNC data length",
    FOLLOWING_ERROR: "following error",
    REFERENCE_LIMIT: "reference limit",
    SYNC_CONTROLLER: "sync controller",
    MANUFACTURER_SPECIFIC: "manufacturer specific",
}


class EmcyError(ValueError):
    """A malformed EMCY frame or argument."""


def name(code: int) -> str:
    if code in CODES:
        return CODES[code]
    return CODES.get(code & 0xFF00, f"error 0x{code:04X}")


def register_bits_for(code: int) -> int:
    """Error-register bits CiA 301 associates with an error code's class (generic bit always set)."""
    if code == NO_ERROR:
        return 0
    bits = GENERIC
    top = code >> 12
    if top == 0x2:
        bits |= CURRENT
    elif top == 0x3:
        bits |= VOLTAGE
    elif top == 0x4:
        bits |= TEMPERATURE
    elif (code >> 8) in (0x81, 0x82):
        bits |= COMMUNICATION
    elif top == 0x8 or top == 0x7:
        bits |= DEVICE_PROFILE
    elif (code >> 8) == 0xFF:
        bits |= MANUFACTURER
    return bits


@dataclass(frozen=True)
class EmcyFrame:
    code: int
    register: int
    manufacturer: bytes = b"\x00" * 5

    @property
    def name(self) -> str:
        return name(self.code)


def encode(code: int, register: int, manufacturer: bytes = b"") -> bytes:
    if not 0 <= code <= 0xFFFF:
        raise EmcyError(f"EMCY error code 0x{code:X} does not fit 16 bits")
    if not 0 <= register <= 0xFF:
        raise EmcyError(f"EMCY error register 0x{register:X} does not fit 8 bits")
    manufacturer = bytes(manufacturer)
    if len(manufacturer) > 5:
        raise EmcyError(f"EMCY manufacturer field has {len(manufacturer)} bytes, at most 5 fit")
    return _FRAME.pack(code, register, manufacturer.ljust(5, b"\x00"))


def decode(data: bytes) -> EmcyFrame:
    if len(data) != 8:
        raise EmcyError(f"EMCY frame has {len(data)} data bytes, expected 8")
    code, register, manufacturer = _FRAME.unpack(bytes(data))
    return EmcyFrame(code, register, manufacturer)
