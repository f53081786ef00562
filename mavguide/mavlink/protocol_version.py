"""PROTOCOL_VERSION (message 300), the one message the plant needs that pymavlink's ``common`` lacks.

MAVLink defines it in ``standard.xml``; pymavlink 2.4's generated ``common`` does not carry it,
yet QGroundControl asks for it (MAV_CMD_REQUEST_MESSAGE 300) to learn that a vehicle speaks
MAVLink 2. The class below is what mavgen generates for the definition (the fields in wire
order, CRC extra 217: ``tests/test_mavlink.py`` derives both from the XML with pymavlink's own
parser), and :func:`register` adds it to the dialect's id map so that parsers decode it.
"""
from __future__ import annotations

import struct

from mavguide.mavlink.dialect import mavlink

__all__ = ["MAVLINK_MSG_ID_PROTOCOL_VERSION", "ProtocolVersionMessage", "register"]

MAVLINK_MSG_ID_PROTOCOL_VERSION = 300


class ProtocolVersionMessage(mavlink.MAVLink_message):
    """PROTOCOL_VERSION: version, min_version, max_version (x100), two 8-byte git hashes."""

    id = MAVLINK_MSG_ID_PROTOCOL_VERSION
    msgname = "PROTOCOL_VERSION"
    fieldnames = ["version", "min_version", "max_version", "spec_version_hash", "library_version_hash"]
    ordered_fieldnames = fieldnames
    fieldtypes = ["uint16_t", "uint16_t", "uint16_t", "uint8_t", "uint8_t"]
    fielddisplays_by_name: dict[str, str] = {}
    fieldenums_by_name: dict[str, str] = {}
    fieldunits_by_name: dict[str, str] = {}
    native_format = bytearray(b"<HHHBB")
    orders = [0, 1, 2, 3, 4]
    lengths = [1, 1, 1, 8, 8]
    array_lengths = [0, 0, 0, 8, 8]
    crc_extra = 217
    unpacker = struct.Struct("<HHH8B8B")
    instance_field = None
    instance_offset = -1

    def __init__(self, version: int, min_version: int, max_version: int, spec_version_hash, library_version_hash):
        mavlink.MAVLink_message.__init__(self, self.id, self.msgname)
        self._fieldnames = self.fieldnames
        self._instance_field = self.instance_field
        self._instance_offset = self.instance_offset
        self.version, self.min_version, self.max_version = version, min_version, max_version
        self.spec_version_hash = list(spec_version_hash)
        self.library_version_hash = list(library_version_hash)

    def pack(self, mav, force_mavlink1: bool = False) -> bytes:
        payload = self.unpacker.pack(self.version, self.min_version, self.max_version,
                                     *self.spec_version_hash[:8], *self.library_version_hash[:8])
        return self._pack(mav, self.crc_extra, payload, force_mavlink1=force_mavlink1)


def register() -> None:
    """Make the dialect's parsers decode message 300 (idempotent)."""
    mavlink.mavlink_map.setdefault(MAVLINK_MSG_ID_PROTOCOL_VERSION, ProtocolVersionMessage)
