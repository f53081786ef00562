"""MAVLink over UDP: one datagram, one parse; and one frame, one decode (no I/O).

A datagram is whole frames or nothing: any byte that is not part of a valid frame
makes the whole datagram malformed. The parser is reset before each datagram, so
bytes of one can never join the next (pymavlink's parser otherwise carries them
over, and random bytes followed by a real frame once read as a false "disarmed").

:class:`FrameDecoder` decodes one frame as recorded (a logged sample) into its fields, or says in
pymavlink's words what is wrong with it.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from mavguide.mavlink.dialect import mavlink

__all__ = ["DatagramParser", "FrameDecoder", "Parsed"]


@dataclass(frozen=True)
class Parsed:
    """The frames of one datagram: the messages of our dialect, how many were unknown to it, and
    every frame in order (those of another dialect as pymavlink's ``UNKNOWN_<id>``)."""

    messages: list[Any]
    unknown: int
    frames: list[Any]


class DatagramParser:
    """Parses datagrams one at a time with one reusable pymavlink parser."""

    def __init__(self) -> None:
        self._parser = mavlink.MAVLink(None)
        self._parser.robust_parsing = True

    def parse(self, data: bytes) -> Parsed | None:
        """The datagram's frames, or None if anything in it is malformed."""
        p = self._parser
        p.buf, p.buf_index, p.have_prefix_error = bytearray(), 0, False
        p.expected_length = mavlink.HEADER_LEN_V1 + 2
        try:
            msgs = p.parse_buffer(data) or []
        except Exception:  # pymavlink raises more than MAVError on odd input
            return None
        if not msgs or p.buf_len() or any(m.get_type() == "BAD_DATA" for m in msgs):
            return None
        known = [m for m in msgs if not isinstance(m, mavlink.MAVLink_unknown)]
        return Parsed(known, len(msgs) - len(known), msgs)


class FrameDecoder:
    """Decodes single raw frames (MAVLink 1 or 2, the project's dialect) with one reusable pymavlink parser."""

    def __init__(self) -> None:
        self._parser = mavlink.MAVLink(None)

    def decode(self, frame: bytes) -> dict:
        """The message's fields (pymavlink's ``to_dict()``, with ``mavpackettype``).

        Raises
        ------
        ValueError
            Not one whole valid frame (bad magic, length or CRC), in pymavlink's words.
        """
        try:
            return self._parser.decode(bytearray(frame)).to_dict()
        except Exception as exc:  # pymavlink raises its own MAVError and others
            raise ValueError(f"undecodable MAVLink frame: {exc}") from None
