"""The node's MAVLink link: one UDP socket, pinned to one vehicle at one address.

Why not pymavlink's ``udpin`` connection: it answers every address that ever wrote
to it (300 junk source ports made the node send everything 301 times) and its
parser carries bytes across datagrams (random bytes made it read a false
"disarmed"). Here:

- each datagram is parsed on its own, and a datagram with anything malformed in
  it is dropped whole (a frame split across datagrams is not MAVLink over UDP);
- before the vehicle is pinned, the node answers only senders of a valid autopilot
  HEARTBEAT (at most :data:`MAX_CANDIDATES` of them); after, only the pinned
  address, and messages from any other system or address are counted and dropped;
- each message gets an *extended sequence number* (its 8-bit ``seq`` unwrapped
  against the highest seen), so the caller can tell a reordered, older message
  from a newer one.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from mavguide.mavlink.datagram import DatagramParser
from mavguide.mavlink.dialect import mavlink as mavlink2
from mavguide.mavlink.signing import NOTHING_UNSIGNED, SignatureCheck, SigningPolicy, sign_outgoing
from mavguide.mavlink.udp import Address, bind_udp, parse_endpoint, receive_datagrams

__all__ = ["Received", "LinkCounters", "NodeLink"]

MAX_CANDIDATES = 8  # vehicles greeted before one is pinned
NODE_LINK_ID = 2  # the signing link id of the node's frames (the plant's links are 0 and 1)


@dataclass(frozen=True)
class Received:
    """One message with its sender and its extended sequence number."""

    msg: Any  # a pymavlink message
    addr: Address
    seq: int

    @property
    def source(self) -> tuple[int, int]:
        return self.msg.get_srcSystem(), self.msg.get_srcComponent()


@dataclass
class LinkCounters:
    """What arrived and what was dropped, for the summary."""

    datagrams: int = 0
    messages: int = 0
    malformed: int = 0  # datagrams with anything that is not a whole valid frame
    foreign: int = 0  # messages from another system, component or address
    send_errors: int = 0
    refused: int = 0  # messages refused unsigned, forged, replayed or stale (signing on)


def _local_for(host: str) -> str:
    """The interface to send from: loopback for a loopback peer (nothing else can reach us then)."""
    return "127.0.0.1" if host.startswith("127.") else "0.0.0.0"


@dataclass
class _Sequence:
    """Unwraps one sender's 8-bit sequence numbers into a growing count."""

    highest: int | None = None

    def extend(self, seq: int) -> int:
        if self.highest is None:
            self.highest = seq
            return seq
        delta = (seq - self.highest) % 256
        ext = self.highest + (delta if delta < 128 else delta - 256)
        self.highest = max(self.highest, ext)
        return ext


@dataclass
class NodeLink:
    """A pinned MAVLink link over UDP.

    Parameters
    ----------
    url : str
        ``udpin:HOST:PORT`` or ``udpout:HOST:PORT``.
    source_system, source_component : int
        Our identity in the frames we send.
    signing_key : bytes, optional
        MAVLink 2 signing: everything sent is signed, and only frames signed with
        this key (and fresh) are taken; nothing unsigned, not even a heartbeat.
    """

    url: str
    source_system: int
    source_component: int
    counters: LinkCounters = field(default_factory=LinkCounters)
    pinned: tuple[int, int, Address] | None = None  # (sysid, compid, address) of the vehicle
    candidates: list[Address] = field(default_factory=list)
    signing_key: bytes | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        kind, addr = parse_endpoint(self.url)
        self._peer: Address | None = addr if kind == "udpout" else None
        self.sock = bind_udp(addr if kind == "udpin" else (_local_for(addr[0]), 0), self.url)
        self.mav = mavlink2.MAVLink(None, srcSystem=self.source_system, srcComponent=self.source_component)
        self._parser = DatagramParser()
        self._check = None
        if self.signing_key is not None:
            self._check = SignatureCheck(SigningPolicy(self.signing_key, NOTHING_UNSIGNED, NODE_LINK_ID))
            sign_outgoing(self.mav, self.signing_key, NODE_LINK_ID)
        self._sequences: dict[tuple[int, int], _Sequence] = {}

    # ------------------------------------------------------------------ sending
    def send(self, msg, to: Address | None = None) -> bytes | None:
        """Pack ``msg`` and send it to the pinned vehicle (or ``to``, a candidate).

        Returns the packed frame, or None when there is nobody to send to.
        """
        dest = to or (self.pinned[2] if self.pinned else self._peer)
        if dest is None:
            return None
        buf = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256
        try:
            self.sock.sendto(buf, dest)
        except OSError:  # ECONNREFUSED from an earlier ICMP, unreachable host: the link is UDP
            self.counters.send_errors += 1
        return bytes(buf)

    def greet(self, addr: Address) -> bool:
        """Whether ``addr`` may be answered before pinning (a bounded set of vehicles)."""
        if addr in self.candidates:
            return False
        if len(self.candidates) >= MAX_CANDIDATES:
            return False
        self.candidates.append(addr)
        return True

    def pin(self, sysid: int, compid: int, addr: Address) -> None:
        self.pinned = (sysid, compid, addr)

    # ------------------------------------------------------------------ receiving
    def receive(self, timeout: float) -> list[Received]:
        """The messages that arrived within ``timeout`` s (all pending ones, at least one wait)."""
        out: list[Received] = []
        for data, addr in receive_datagrams(self.sock, timeout):
            for msg in self._parse(data):
                accepted = self._accept(msg, addr)
                if accepted is not None:
                    out.append(accepted)
        return out

    def _parse(self, data: bytes) -> list[Any]:
        """Decode one datagram on its own; [] (and a count) if anything in it is malformed."""
        self.counters.datagrams += 1
        parsed = self._parser.parse(data)
        if parsed is None:
            self.counters.malformed += 1
            return []
        if self._check is None:
            return parsed.messages
        taken = [m for m in parsed.messages if self._check.accept(m)]
        self.counters.refused += len(parsed.messages) - len(taken)
        return taken

    def _accept(self, msg, addr: Address) -> Received | None:
        source = (msg.get_srcSystem(), msg.get_srcComponent())
        if source == (self.source_system, self.source_component):
            return None  # our own frames looped back
        if self.pinned is not None and (source[0] != self.pinned[0] or addr != self.pinned[2]):
            self.counters.foreign += 1
            return None
        self.counters.messages += 1
        seq = self._sequences.setdefault(source, _Sequence()).extend(msg.get_seq())
        return Received(msg, addr, seq)

    def close(self) -> None:
        self.sock.close()
