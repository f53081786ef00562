"""The exports' MAVLink decoder: every message of the dialect gives what pymavlink's own
``decode(...).to_dict()`` gives, for whole and zero-truncated payloads, MAVLink 1 and signed frames,
and only whole frames decode (a decoded frame goes to the tlog); a refused one (bad CRC, length, magic)
raises a ValueError in pymavlink's words.
"""
from __future__ import annotations

import random
import struct

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from mavguide.mavlink.datagram import FrameDecoder
from mavguide.mavlink.framing import is_whole_frame

pytestmark = pytest.mark.timeout(120)


def _frame(msgid: int, payload: bytes, crc_extra: int, version: int = 2, seq: int = 0,
           signature: bytes | None = None) -> bytes:
    if version == 1:
        header = struct.pack("<BBBBBB", 0xFE, len(payload), seq, 1, 1, msgid)
    else:
        flags = 0x01 if signature is not None else 0
        header = struct.pack("<BBBBBBBHB", 0xFD, len(payload), flags, 0, seq, 1, 1, msgid & 0xFFFF, msgid >> 16)
    crc = mavlink2.x25crc(header[1:] + payload + bytes((crc_extra,))).crc
    return header + payload + struct.pack("<H", crc) + (signature or b"")


def _reference(frame: bytes) -> dict:
    return mavlink2.MAVLink(None).decode(bytearray(frame)).to_dict()


def _frames(rnd: random.Random):
    """Frames of every message of the dialect: random payloads, whole and truncated, v1, signed."""
    for msgid, cls in sorted(mavlink2.mavlink_map.items()):
        for trial in range(12):
            payload = bytes(rnd.getrandbits(8) for _ in range(cls.unpacker.size))
            if trial % 4 == 1:  # MAVLink 2 drops trailing zero bytes
                payload = payload[:rnd.randrange(1, len(payload) + 1)].rstrip(b"\0") or b"\0"
            if trial % 4 == 2 and msgid < 256:
                yield cls.msgname, _frame(msgid, payload, cls.crc_extra, version=1, seq=trial)
            elif trial % 4 == 3:
                yield cls.msgname, _frame(msgid, payload, cls.crc_extra, seq=trial, signature=rnd.randbytes(13))
            else:
                yield cls.msgname, _frame(msgid, payload, cls.crc_extra, seq=trial)


def test_every_message_decodes_as_pymavlink_decodes_it():
    decoder = FrameDecoder()
    count = 0
    for name, frame in _frames(random.Random(17)):
        fields = decoder.decode(frame)
        # repr: a float where pymavlink has an int (or a NaN) is a difference too.
        assert repr(fields) == repr(_reference(frame)), name
        assert is_whole_frame(frame)  # the writer relies on it: a decoded frame goes to the tlog
        count += 1
    assert count >= 12 * len(mavlink2.mavlink_map)


def test_a_refused_frame_reads_as_pymavlink_words_it():
    decoder = FrameDecoder()
    good = mavlink2.MAVLink_attitude_message(5, 0.0, 1.57, 0.0, 0, 0, 0).pack(mavlink2.MAVLink(None))
    bad_crc = good[:-1] + bytes((good[-1] ^ 0xFF,))
    cut = good[:-3]
    unknown = _frame(0xABCDE, b"\x01\x02\x03", 0)
    for frame in (bad_crc, cut, b"\x00" + good[1:], b"", good[:3]):
        with pytest.raises(ValueError, match="undecodable MAVLink frame"):
            decoder.decode(frame)
        with pytest.raises(Exception):  # noqa: B017 - pymavlink refuses it too
            _reference(frame)
    assert decoder.decode(unknown) == _reference(unknown)


def test_a_frame_of_another_dialect_reads_as_json_with_its_payload_in_hex():
    """pymavlink gives such a frame's payload as a bytearray: its JSON text (the JSONL's payload, the
    MCAP's message) holds the bytes as hex, in one compact line."""
    import json

    from mavguide.telemetry.network.keys import decode_sample

    unknown = _frame(0xABCDE, b"\x01\x02\x03", 0)
    decoded = decode_sample("application/x-mavlink", unknown, FrameDecoder())
    assert decoded.kind == "mavlink" and decoded.error is None
    data = _reference(unknown)["data"]
    assert decoded.text == b'{"mavpackettype":"UNKNOWN_703710","data":"%s"}' % bytes(data).hex().encode()
    assert json.loads(decoded.text)["data"] == bytes(data).hex()
