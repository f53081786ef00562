"""MAVLink 2 message signing: keys, signing what we send, checking what we receive (no I/O but key files).

A signed frame ends with a 13-byte signature: ``link_id`` (1), a 48-bit timestamp
in 10 us units since 2015-01-01 (6), and the first 6 bytes of
``sha256(secret_key + frame[:-6])`` (6), per the MAVLink 2 signing spec.

Sending: pymavlink signs what we send (``MAVLink.signing``) but only adds one to the
timestamp per frame; :func:`follow_clock`, called before every frame is packed, moves
it up to the wall clock, so a sender's timestamps never decrease and are never behind
the clock (with one more per frame, a process that has run a minute is "stale" to
every new peer).

Checking is done here, because pymavlink's own check records a stream's timestamp
*before* it compares the signature, so one forged frame with a far-future timestamp
would lock the real sender out (every later timestamp is "old"). :class:`SignatureCheck`
compares the signature first, then the link id, then the timestamp:

- a policy may name the one link id its peer signs with (the node takes its vehicle's
  frames only as signed on the vehicle's link to it, not a recording of another link);
- a known stream ``(link_id, system, component)`` must move forward; the streams are a
  :class:`StreamTable`, which several checks may share (the plant's two links share
  one, so a frame recorded on one link is a replay on the other);
- a new stream may start at most a minute behind our clock (the spec's rule), so an
  old recording cannot be replayed on a fresh link either;
- at most :data:`MAX_STREAMS` streams are remembered (the oldest is forgotten), so a
  flood of made-up stream ids cannot grow memory.

Which unsigned messages a link still takes is its :class:`SigningPolicy`.
"""
from __future__ import annotations

import hashlib
import hmac
import os
import time
from collections import OrderedDict
from dataclasses import dataclass, field
from pathlib import Path

from mavguide.keyfiles import KeyFileError, read_private, write_file

__all__ = ["KEY_BYTES", "MAX_STREAMS", "SignatureCheck", "SigningPolicy", "SigningKeyError", "StreamTable",
           "load_key", "write_key", "timestamp_now", "sign_outgoing", "follow_clock", "READ_ONLY",
           "NOTHING_UNSIGNED", "REFUSALS"]

KEY_BYTES = 32
EPOCH = 1420070400  # 2015-01-01T00:00:00Z, the signing timestamp's origin
NEW_STREAM_SLACK = 60 * 100_000  # a minute, in 10 us units
MAX_STREAMS = 64
SIGNED_FLAG = 0x01  # MAVLINK_IFLAG_SIGNED in incompat_flags
SIGNATURE_LEN = 13
MAX_KEY_FILE = 4 * KEY_BYTES  # 64 hex digits with room for whitespace; a larger file is not a key

#: Why a frame is refused, in the order they are checked.
REFUSALS = ("unsigned", "bad signature", "wrong link id", "replayed", "stale")

#: Unsigned messages a ground-station link may still send: its heartbeat and requests that
#: only read (parameters, the mission list, time). Never a command, a mode change, a
#: parameter write, a stream-rate change or a setpoint.
READ_ONLY = frozenset({"HEARTBEAT", "PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "MISSION_REQUEST_LIST",
                       "MISSION_REQUEST_INT", "TIMESYNC"})
NOTHING_UNSIGNED: frozenset[str] = frozenset()


class SigningKeyError(ValueError):
    """A signing key file that cannot be used (the message says why)."""


def timestamp_now(wall: float | None = None) -> int:
    """The signing clock: 10 us units since 2015-01-01."""
    return int(((time.time() if wall is None else wall) - EPOCH) * 100_000)


def load_key(path: str | Path) -> bytes:
    """A 32-byte key from a file: 64 hex digits (what ``mavguide keygen`` writes) or 32 raw bytes.

    The file must be a regular file readable by its owner only, and the key must not
    be all zeros (what an unset key reads as); :class:`SigningKeyError` says which rule failed.
    """
    path = Path(path)
    try:
        data = read_private(path, MAX_KEY_FILE)
    except KeyFileError as exc:
        raise SigningKeyError(str(exc)) from None
    key = _key_bytes(data)
    if key is None:
        raise SigningKeyError(f"{path} is not a signing key (64 hex digits or 32 bytes)")
    if not any(key):
        raise SigningKeyError(f"{path} holds the null key (32 zero bytes): write a key with mavguide keygen")
    return key


def _key_bytes(data: bytes) -> bytes | None:
    text = data.strip()
    if len(text) == 2 * KEY_BYTES:
        try:
            return bytes.fromhex(text.decode("ascii"))
        except (UnicodeDecodeError, ValueError):
            pass
    return data if len(data) == KEY_BYTES else None


def write_key(path: str | Path, overwrite: bool = False) -> None:
    """Write a new random key (64 hex digits) readable by its owner only (0600); a symbolic
    link at ``path`` is replaced, never followed (:func:`mavguide.keyfiles.write_file`)."""
    try:
        write_file(path, (os.urandom(KEY_BYTES).hex() + "\n").encode("ascii"), overwrite=overwrite)
    except KeyFileError as exc:
        raise SigningKeyError(str(exc)) from None


def sign_outgoing(mav, key: bytes, link_id: int) -> None:
    """Make a pymavlink ``MAVLink`` encoder sign every frame it packs."""
    mav.signing.secret_key = key
    mav.signing.link_id = link_id
    mav.signing.timestamp = timestamp_now()
    mav.signing.sign_outgoing = True


def follow_clock(mav, wall: float | None = None) -> None:
    """Before packing a frame: its timestamp at least the clock, and above the last one sent."""
    if mav.signing.sign_outgoing:
        mav.signing.timestamp = max(mav.signing.timestamp, timestamp_now(wall))


@dataclass(frozen=True)
class SigningPolicy:
    """A link's key, the message names it still takes unsigned, the link id it signs with
    (``link_id``) and the one link id it takes signed frames with (``peer_link_id``, None: any)."""

    key: bytes
    unsigned: frozenset[str] = NOTHING_UNSIGNED
    link_id: int = 0
    peer_link_id: int | None = None

    def __post_init__(self):
        if len(self.key) != KEY_BYTES:
            raise ValueError(f"a signing key is {KEY_BYTES} bytes")


@dataclass
class StreamTable:
    """The newest timestamp of each signing stream ``(link_id, system, component)``, bounded."""

    streams: OrderedDict = field(default_factory=OrderedDict)

    def last(self, stream: tuple[int, int, int]) -> int | None:
        return self.streams.get(stream)

    def record(self, stream: tuple[int, int, int], stamp: int) -> None:
        self.streams[stream] = stamp
        self.streams.move_to_end(stream)
        while len(self.streams) > MAX_STREAMS:
            self.streams.popitem(last=False)

    def __len__(self) -> int:
        return len(self.streams)


@dataclass
class SignatureCheck:
    """Checks received frames against a policy; counts what it refused, by reason.

    ``table`` is the replay table: give several checks the same one for one vehicle.
    """

    policy: SigningPolicy
    table: StreamTable = field(default_factory=StreamTable)
    refused: dict = field(default_factory=dict)  # reason -> count
    accepted_signed: int = 0

    def accept(self, msg, wall: float | None = None) -> bool:
        """Whether to take ``msg``: signed with our key and fresh, or unsigned and allowed."""
        return self.refusal(msg, wall) is None

    def refusal(self, msg, wall: float | None = None) -> str | None:
        """Why ``msg`` is refused (counted in ``refused``), or None if it is taken."""
        reason = self.check(bytes(msg.get_msgbuf()), msg.get_srcSystem(), msg.get_srcComponent(), wall)
        if reason == "unsigned" and msg.get_type() in self.policy.unsigned:
            return None
        if reason is None:
            self.accepted_signed += 1
            return None
        self.refused[reason] = self.refused.get(reason, 0) + 1
        return reason

    def check(self, frame: bytes, system: int, component: int, wall: float | None = None) -> str | None:
        """None if ``frame`` is signed with our key, on the expected link, and fresh; else one of
        :data:`REFUSALS`."""
        if len(frame) < 10 + SIGNATURE_LEN or frame[0] != 0xFD or not frame[2] & SIGNED_FLAG:
            return "unsigned"
        digest = hashlib.sha256(self.policy.key + frame[:-6]).digest()[:6]
        if not hmac.compare_digest(digest, frame[-6:]):
            return "bad signature"
        link_id = frame[-13]
        if self.policy.peer_link_id is not None and link_id != self.policy.peer_link_id:
            return "wrong link id"
        stamp = int.from_bytes(frame[-12:-6], "little")
        stream = (link_id, system, component)
        last = self.table.last(stream)
        if last is not None and stamp <= last:
            return "replayed"
        if last is None and stamp + NEW_STREAM_SLACK < timestamp_now(wall):
            return "stale"
        self.table.record(stream, stamp)
        return None
