"""MAVLink over UDP: one datagram, one parse; and one frame, one decode (no I/O).

A datagram is whole frames or nothing: any byte that is not part of a valid frame
makes the whole datagram malformed. Each datagram is cut into its frames on its own,
so bytes of one can never join the next (pymavlink's stream parser carries them
over, and random bytes followed by a real frame once read as a false "disarmed").

:class:`FrameDecoder` decodes one frame as recorded (a logged sample) into its fields, or says in
pymavlink's words what is wrong with it.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from mavguide.mavlink.dialect import mavlink
from mavguide.mavlink.framing import INCOMPAT_SIGNED, MAGIC_V2, frame_length

__all__ = ["DatagramParser", "FrameDecoder", "Parsed"]


@dataclass(frozen=True)
class Parsed:
    """The frames of one datagram: the messages of our dialect, how many were unknown to it, and
    every frame in order (those of another dialect as pymavlink's ``UNKNOWN_<id>``)."""

    messages: list[Any]
    unknown: int
    frames: list[Any]


class DatagramParser:
    """Parses datagrams one at a time with one reusable pymavlink parser.

    The datagram is cut into frames by their headers (:mod:`mavguide.mavlink.framing`) and pymavlink
    decodes each frame (CRC, payload, fields): its byte-at-a-time stream parser cost more than the
    decoding on a frame's datagram of several packets.
    """

    def __init__(self) -> None:
        self._parser = mavlink.MAVLink(None)

    def parse(self, data: bytes) -> Parsed | None:
        """The datagram's frames, or None if anything in it is malformed."""
        frames = _frames(data)
        if not frames:
            return None
        try:
            msgs = [self._parser.decode(frame) for frame in frames]
        except Exception:  # pymavlink raises more than MAVError on odd input
            return None
        known = [m for m in msgs if not isinstance(m, mavlink.MAVLink_unknown)]
        return Parsed(known, len(msgs) - len(known), msgs)


def _frames(data: bytes) -> list[bytearray] | None:
    """The whole frames ``data`` is made of, back to back; None if a byte is not in one (a bad magic,
    a torn frame, trailing bytes) or a MAVLink 2 header has an incompatibility flag it does not know."""
    frames, start = [], 0
    while start < len(data):
        length = frame_length(data, start)
        if length is None or start + length > len(data):
            return None
        if data[start] == MAGIC_V2 and data[start + 2] & ~INCOMPAT_SIGNED:
            return None
        frames.append(bytearray(data[start:start + length]))
        start += length
    return frames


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
