"""MAVLink framing: a frame's length and header from its first bytes (MAVLink 1 and 2), no decoding."""
from __future__ import annotations

__all__ = ["MAGIC_V1", "MAGIC_V2", "frame_length", "is_whole_frame", "frame_header"]

MAGIC_V1, MAGIC_V2 = 0xFE, 0xFD
HEADER_V1, HEADER_V2 = 6, 10
CRC_LEN = 2
SIGNATURE_LEN = 13
INCOMPAT_SIGNED = 0x01


def frame_length(buf: bytes, start: int = 0) -> int | None:
    """Length of the MAVLink frame starting at ``buf[start]``, or None.

    None when the byte there is no MAVLink magic, or the header is incomplete.
    The length may run past the end of ``buf`` (a torn frame).
    """
    if start >= len(buf):
        return None
    magic = buf[start]
    if magic == MAGIC_V1:
        if start + 2 > len(buf):
            return None
        return HEADER_V1 + buf[start + 1] + CRC_LEN
    if magic == MAGIC_V2:
        if start + 3 > len(buf):
            return None
        signed = buf[start + 2] & INCOMPAT_SIGNED
        return HEADER_V2 + buf[start + 1] + CRC_LEN + (SIGNATURE_LEN if signed else 0)
    return None


def is_whole_frame(packet: bytes) -> bool:
    """True if ``packet`` is exactly one MAVLink frame by its magic and length."""
    return frame_length(packet) == len(packet)


def frame_header(packet: bytes) -> tuple[int, int, int] | None:
    """``(header length, message id, payload end)`` of a frame whose length matches its header, else None.

    The CRC follows the payload end; a signature, if any, follows the CRC.
    """
    if frame_length(packet) != len(packet) or len(packet) < HEADER_V1 + CRC_LEN:
        return None
    if packet[0] == MAGIC_V2:
        if len(packet) < HEADER_V2 + CRC_LEN:
            return None
        return HEADER_V2, int.from_bytes(packet[7:10], "little"), HEADER_V2 + packet[1]
    return HEADER_V1, packet[5], HEADER_V1 + packet[1]
