"""MAVLink FTP: the plant has no file system.

Every request is answered at once, so that MAVProxy falls back to
PARAM_REQUEST_LIST instead of waiting for a parameter file: session resets and
terminations get an ACK, everything else a NAK with FileNotFound.
"""
from __future__ import annotations

from mavguide.mavlink.dialect import mavlink
from plant_sim.routing import Origin
from plant_sim.services.base import Service

# Payload header: seq u16, session u8, opcode u8, size u8, req_opcode u8,
# burst_complete u8, padding u8, offset u32; then the data.
HEADER_SIZE = 12
_FTP = mavlink.MAVLink_file_transfer_protocol_message
PAYLOAD_SIZE = _FTP.array_lengths[_FTP.fieldnames.index("payload")]
SEQ, SESSION, OPCODE, SIZE, REQ_OPCODE, DATA = 0, 2, 3, 4, 5, 12
SESSION_OPCODES = (mavlink.MAV_FTP_OPCODE_TERMINATESESSION, mavlink.MAV_FTP_OPCODE_RESETSESSION)


def reply_payload(request_payload) -> bytearray:
    """The answer payload to one request payload."""
    req = bytes(request_payload[:HEADER_SIZE]).ljust(HEADER_SIZE, b"\0")
    seq = (int.from_bytes(req[SEQ:SEQ + 2], "little") + 1) & 0xFFFF
    opcode = req[OPCODE]
    out = bytearray(PAYLOAD_SIZE)
    out[SEQ:SEQ + 2] = seq.to_bytes(2, "little")
    out[SESSION] = req[SESSION]
    out[REQ_OPCODE] = opcode
    if opcode in SESSION_OPCODES:
        out[OPCODE], out[SIZE] = mavlink.MAV_FTP_OPCODE_ACK, 0
    else:
        out[OPCODE], out[SIZE], out[DATA] = mavlink.MAV_FTP_OPCODE_NAK, 1, mavlink.MAV_FTP_ERR_FILENOTFOUND
    return out


class FtpService(Service):
    @property
    def messages(self):
        return {"FILE_TRANSFER_PROTOCOL": self.on_ftp}

    def on_ftp(self, msg, origin: Origin, wall: float) -> None:
        if self.vehicle.for_me(msg.target_system, msg.target_component):
            reply = _FTP(0, origin.src[0], origin.src[1], list(reply_payload(msg.payload)))
            self.vehicle.reply(reply, origin)
