"""MAVLink 2 message signing: keys, signing what we send, checking what we receive (no I/O but key files).

A signed frame ends with a 13-byte signature: ``link_id`` (1), a 48-bit timestamp
in 10 us units since 2015-01-01 (6), and the first 6 bytes of
``sha256(secret_key + frame[:-6])`` (6), per the MAVLink 2 signing spec. pymavlink
signs what we send (``MAVLink.signing``); checking is done here, because
pymavlink's own check records a stream's timestamp *before* it compares the
signature, so one forged frame with a far-future timestamp would lock the real
sender out (every later timestamp is "old"). :class:`SignatureCheck` compares the
signature first, then the timestamp:

- a known stream ``(link_id, system, component)`` must move forward;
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
import stat
import time
from collections import OrderedDict
from dataclasses import dataclass, field
from pathlib import Path

__all__ = ["KEY_BYTES", "MAX_STREAMS", "SignatureCheck", "SigningPolicy", "SigningKeyError", "load_key", "write_key",
           "timestamp_now", "sign_outgoing", "READ_ONLY", "NOTHING_UNSIGNED"]

KEY_BYTES = 32
EPOCH = 1420070400  # 2015-01-01T00:00:00Z, the signing timestamp's origin
NEW_STREAM_SLACK = 60 * 100_000  # a minute, in 10 us units
MAX_STREAMS = 64
SIGNED_FLAG = 0x01  # MAVLINK_IFLAG_SIGNED in incompat_flags
SIGNATURE_LEN = 13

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
    """A 32-byte key from a file: 64 hex digits (what ``mavguide keygen`` writes) or 32 raw bytes."""
    path = Path(path)
    try:
        data = path.read_bytes()[: 4 * KEY_BYTES]
    except OSError as exc:
        raise SigningKeyError(f"cannot read {path}: {exc.strerror}") from None
    text = data.strip()
    if len(text) == 2 * KEY_BYTES:
        try:
            return bytes.fromhex(text.decode("ascii"))
        except (UnicodeDecodeError, ValueError):
            pass
    if len(data) == KEY_BYTES:
        return data
    raise SigningKeyError(f"{path} is not a signing key (64 hex digits or 32 bytes)")


def write_key(path: str | Path, overwrite: bool = False) -> None:
    """Write a new random key (64 hex digits) readable by its owner only (0600)."""
    path = Path(path)
    flags = os.O_WRONLY | os.O_CREAT | (os.O_TRUNC if overwrite else os.O_EXCL)
    try:
        fd = os.open(path, flags, stat.S_IRUSR | stat.S_IWUSR)
    except FileExistsError:
        raise SigningKeyError(f"{path} exists (use --force to replace it)") from None
    except OSError as exc:
        raise SigningKeyError(f"cannot write {path}: {exc.strerror}") from None
    with os.fdopen(fd, "w") as fh:
        os.fchmod(fh.fileno(), stat.S_IRUSR | stat.S_IWUSR)
        fh.write(os.urandom(KEY_BYTES).hex() + "\n")


def sign_outgoing(mav, key: bytes, link_id: int) -> None:
    """Make a pymavlink ``MAVLink`` encoder sign every frame it packs."""
    mav.signing.secret_key = key
    mav.signing.link_id = link_id
    mav.signing.timestamp = timestamp_now()
    mav.signing.sign_outgoing = True


@dataclass(frozen=True)
class SigningPolicy:
    """A link's key and the message names it still takes unsigned."""

    key: bytes
    unsigned: frozenset[str] = NOTHING_UNSIGNED
    link_id: int = 0

    def __post_init__(self):
        if len(self.key) != KEY_BYTES:
            raise ValueError(f"a signing key is {KEY_BYTES} bytes")


@dataclass
class SignatureCheck:
    """Checks received frames against a policy; counts what it refused, by reason."""

    policy: SigningPolicy
    streams: OrderedDict = field(default_factory=OrderedDict)  # (link, sys, comp) -> last timestamp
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
        """None if ``frame`` is signed with our key and fresh; else ``unsigned``, ``bad signature``,
        ``replayed`` or ``stale``."""
        if len(frame) < 10 + SIGNATURE_LEN or frame[0] != 0xFD or not frame[2] & SIGNED_FLAG:
            return "unsigned"
        digest = hashlib.sha256(self.policy.key + frame[:-6]).digest()[:6]
        if not hmac.compare_digest(digest, frame[-6:]):
            return "bad signature"
        link_id = frame[-13]
        stamp = int.from_bytes(frame[-12:-6], "little")
        key = (link_id, system, component)
        last = self.streams.get(key)
        if last is not None and stamp <= last:
            return "replayed"
        if last is None and stamp + NEW_STREAM_SLACK < timestamp_now(wall):
            return "stale"
        self.streams[key] = stamp
        self.streams.move_to_end(key)
        while len(self.streams) > MAX_STREAMS:
            self.streams.popitem(last=False)
        return None
