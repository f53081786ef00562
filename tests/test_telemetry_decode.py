"""The exports' short ways are checked against the general ones they replace.

- :class:`MavlinkDecoder` decodes a frame per message id from pymavlink's class of that id:
  every message of the dialect gives exactly what pymavlink's own ``decode(...).to_dict()``
  gives, for whole and zero-truncated payloads, MAVLink 1 and signed frames; a frame it
  refuses (bad CRC, length, magic) raises pymavlink's error.
- :class:`CsvAppender` writes a row shaped like the first one as text, without the csv
  writer: the file is byte for byte the one the csv writer's path writes, for any cells
  (text that needs quoting or escaping included).
"""
from __future__ import annotations

import random
import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mavlink2

from mavguide.mavlink.framing import is_whole_frame
from mavguide.telemetry.live.decode import MavlinkDecoder
from mavguide.telemetry.record.files import CsvAppender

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
    decoder = MavlinkDecoder()
    count = 0
    for name, frame in _frames(random.Random(17)):
        fields = decoder.decode(frame)
        # repr: a float where pymavlink has an int (or a NaN) is a difference too.
        assert repr(fields) == repr(_reference(frame)), name
        assert is_whole_frame(frame)  # the writer relies on it: a decoded frame goes to the tlog
        count += 1
    assert count >= 12 * len(mavlink2.mavlink_map)


def test_the_hot_messages_take_the_short_way():
    decoder = MavlinkDecoder()
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    for msg in (mavlink2.MAVLink_heartbeat_message(9, 0, 129, 6 << 16, 4, 3),
                mavlink2.MAVLink_local_position_ned_message(10, -40.0, 12.0, -9000.0, -2.0, 1.0, 300.0),
                mavlink2.MAVLink_statustext_message(4, b"engine relit", 0, 0)):
        frame = msg.pack(mav)
        assert decoder._fast(frame) == _reference(frame) == decoder.decode(frame)


def test_a_refused_frame_reads_as_pymavlink_words_it():
    decoder = MavlinkDecoder()
    good = mavlink2.MAVLink_attitude_message(5, 0.0, 1.57, 0.0, 0, 0, 0).pack(mavlink2.MAVLink(None))
    bad_crc = good[:-1] + bytes((good[-1] ^ 0xFF,))
    cut = good[:-3]
    unknown = _frame(0xABCDE, b"\x01\x02\x03", 0)
    for frame in (bad_crc, cut, b"\x00" + good[1:], b"", good[:3]):
        assert decoder._fast(frame) is None
        with pytest.raises(ValueError, match="undecodable MAVLink frame"):
            decoder.decode(frame)
        with pytest.raises(Exception):  # noqa: B017 - pymavlink refuses it too
            _reference(frame)
    assert decoder._fast(unknown) is None  # pymavlink decides: its UNKNOWN_<id>
    assert decoder.decode(unknown) == _reference(unknown)


_text = st.text(alphabet=st.sampled_from(list('ab ,"\n\r\\;x\u00e9')), max_size=6)
_cell = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-10**6, 10**6), st.booleans(),
                  st.none(), _text)


@st.composite
def _rows(draw):
    """Payloads sharing the first one's keys (most of them shaped like it, some not)."""
    n = draw(st.integers(1, 5))
    lengths = draw(st.lists(st.integers(-1, 3), min_size=n, max_size=n))
    keys = [f"k{i}" for i in range(n)]

    def payload():
        shape = lengths if draw(st.integers(0, 4)) else draw(st.lists(st.integers(-1, 3), min_size=n, max_size=n))
        return {k: draw(_cell) if m < 0 else draw(st.lists(_cell, min_size=m, max_size=m))
                for k, m in zip(keys, shape, strict=True)}
    return [payload() for _ in range(draw(st.integers(2, 6)))]


@settings(max_examples=200, deadline=None)
@given(rows=_rows(), zid=st.one_of(st.none(), _text), ts=st.one_of(st.none(), st.floats(0, 2e9)))
def test_shaped_rows_are_the_csv_writers_rows(tmp_path_factory, rows, zid, ts):
    out = tmp_path_factory.mktemp("csv")
    short, general = CsvAppender(out / "short.csv"), CsvAppender(out / "general.csv")
    for k, payload in enumerate(rows):
        short.write(1e9 + k, ts, payload, zid, k)
        general.write(1e9 + k, ts, payload, zid, k)
        general._shape = None  # always the csv writer's path
    assert short._shape is not None or not rows[0] or any(type(v) is list and not v for v in rows[0].values())
    short.close(sync=False)
    general.close(sync=False)
    assert (out / "short.csv").read_bytes() == (out / "general.csv").read_bytes()
