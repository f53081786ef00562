"""PX4's custom_mode codec (HEARTBEAT.custom_mode, SET_MODE, MAV_CMD_DO_SET_MODE).

PX4 packs its mode into the 32-bit custom_mode as bytes: main mode in bits 16-23,
sub mode in bits 24-31, bits 0-15 zero (``px4_custom_mode.h``). Sub modes are
defined for the AUTO main mode only. The tables name the modes PX4 reports;
values not in them still encode and decode, and get a numeric name.
"""
from __future__ import annotations

from enum import IntEnum

from mavguide.mavlink.dialect import mavlink as _m

__all__ = ["MainMode", "AutoSubMode", "encode", "decode", "mode_name", "is_offboard", "OFFBOARD", "AUTO_LOITER"]

_MAIN_SHIFT, _SUB_SHIFT, _BYTE = 16, 24, 0xFF


class MainMode(IntEnum):
    MANUAL = 1
    ALTCTL = 2
    POSCTL = 3
    AUTO = 4
    ACRO = 5
    OFFBOARD = 6
    STABILIZED = 7
    RATTITUDE = 8


class AutoSubMode(IntEnum):
    READY = 1
    TAKEOFF = 2
    LOITER = 3  # PX4's "Hold"
    MISSION = 4
    RTL = 5
    LAND = 6
    FOLLOW_TARGET = 8
    PRECLAND = 9


_MAIN_NAMES = {m.value: m.name for m in MainMode}
_AUTO_SUB_NAMES = {m.value: m.name for m in AutoSubMode}


def encode(main: int, sub: int = 0) -> int:
    """custom_mode of ``(main, sub)``; ValueError if either is not a byte."""
    for what, value in (("main", main), ("sub", sub)):
        if not 0 <= value <= _BYTE:
            raise ValueError(f"PX4 {what} mode {value} is not in 0..255")
    return (int(main) << _MAIN_SHIFT) | (int(sub) << _SUB_SHIFT)


def decode(custom_mode: int) -> tuple[int, int]:
    """``(main, sub)`` of a custom_mode (the inverse of :func:`encode`)."""
    return (custom_mode >> _MAIN_SHIFT) & _BYTE, (custom_mode >> _SUB_SHIFT) & _BYTE


def is_offboard(custom_mode: int) -> bool:
    return decode(custom_mode)[0] == MainMode.OFFBOARD


def mode_name(base_mode: int, custom_mode: int) -> str:
    """A readable mode name from a HEARTBEAT, PX4-style (``OFFBOARD``, ``AUTO.LOITER``).

    ``BASE_<base_mode>`` without the custom-mode flag, ``CUSTOM_<custom_mode>`` for an
    unknown main mode, ``AUTO.<number>`` for an unknown AUTO sub mode.
    """
    if not base_mode & _m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        return f"BASE_{base_mode}"
    main, sub = decode(custom_mode)
    name = _MAIN_NAMES.get(main)
    if name is None:
        return f"CUSTOM_{custom_mode}"
    if main == MainMode.AUTO and sub:
        return f"AUTO.{_AUTO_SUB_NAMES.get(sub, sub)}"
    return name


#: The two modes the plant implements: offboard, and PX4's Hold (AUTO.LOITER).
OFFBOARD = encode(MainMode.OFFBOARD)
AUTO_LOITER = encode(MainMode.AUTO, AutoSubMode.LOITER)
