"""How long a classic CAN frame occupies the wire (DESIGN.md §2, after Linux include/linux/can/length.h).

A standard (11-bit) frame with n data bytes is 44 + 8n bits from start of frame to end of frame, plus
3 bits of intermission; bit stuffing (after five equal bits) can add up to one bit per four in the stuffed
part (SOF to CRC), which gives 55 + 10n bits in the worst case.
"""
from __future__ import annotations

INTERMISSION = 3
_HEADER = {False: 19, True: 39}          # SOF + arbitration + control field, 11-bit / 29-bit identifier
_CRC = 15
_TRAILER = 1 + 2 + 7                     # CRC delimiter, ACK slot + delimiter, end of frame


def frame_bits(data_len: int, *, extended: bool = False, stuffing: bool = False, intermission: bool = True) -> int:
    """Bits a classic CAN data frame takes on the wire."""
    if not 0 <= data_len <= 8:
        raise ValueError(f"classic CAN carries 0..8 data bytes, not {data_len}")
    stuffed = _HEADER[extended] + 8 * data_len + _CRC
    bits = stuffed + _TRAILER
    if stuffing:
        bits += (stuffed - 1) // 4
    return bits + (INTERMISSION if intermission else 0)


def frame_time(data_len: int, bitrate: int, **kwargs) -> float:
    """Seconds on the wire at a bitrate."""
    return frame_bits(data_len, **kwargs) / bitrate
