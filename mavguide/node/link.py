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
- with a signing key, only frames signed with it are taken, and only as signed on the
  vehicle's own link to us (its link id, ``vehicle_link_id``): a frame the vehicle
  signed for another link, relayed here, is refused, so its relay is never pinned;
  each refusal's reason is counted and said once (:meth:`NodeLink.new_refusals`);
- each message gets an *extended sequence number* (its 8-bit ``seq`` unwrapped
  against the highest seen), so the caller can tell a reordered, older message
  from a newer one.
"""
from __future__ import annotations

import contextlib
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

from mavguide.defaults import OFFBOARD_LINK_ID
from mavguide.mavlink.datagram import DatagramParser
from mavguide.mavlink.dialect import mavlink as mavlink2
from mavguide.mavlink.signing import (
    NOTHING_UNSIGNED,
    SignatureCheck,
    SigningPolicy,
    follow_clock,
    sign_outgoing,
)
from mavguide.mavlink.udp import Address, LinkError, bind_udp, join_packets, parse_endpoint, receive_datagrams
from mavguide.node.config import NodeConfig
from mavguide.node.exits import NodeError

__all__ = ["Received", "LinkCounters", "NodeLink", "open_link"]

MAX_CANDIDATES = 8  # vehicles greeted before one is pinned
AT_ONCE = 0.002  # s: an answer this prompt is a lockstep vehicle's (a step of the plant takes under 1 ms) ...
AT_ONCE_IN_ROW = 8  # ... when so many in a row are (a real-time vehicle's next frame may follow by chance)
NODE_LINK_ID = 2  # the signing link id of the node's frames (the plant's links are 0 and 1)

#: What each refusal of a signed link means, for the log and the error that ends the search.
REFUSAL_MEANING = {
    "unsigned": "not signed (does the vehicle have the key?)",
    "bad signature": "signed with another key",
    "wrong link id": "signed for another of the vehicle's links and relayed here (see --vehicle-link-id)",
    "replayed": "a timestamp already seen (a replay)",
    "stale": "signed more than a minute before our clock (the sender's clock is behind, or a recording)",
}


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
    refused: int = 0  # messages refused unsigned, forged, relayed, replayed or stale (signing on)
    refusals: dict = field(default_factory=dict)  # the refused messages by reason


class AnswerDelay:
    """Whether the peer answers at once: the first datagram after each of the last
    :data:`AT_ONCE_IN_ROW` sends came within :data:`AT_ONCE` (a lockstep vehicle, which waits on its
    answers), not on the peer's own clock."""

    def __init__(self) -> None:
        self._sent_at: float | None = None
        self._in_row = 0

    @property
    def at_once(self) -> bool:
        return self._in_row >= AT_ONCE_IN_ROW

    def sent(self) -> None:
        self._sent_at = time.monotonic()

    def heard(self) -> None:
        if self._sent_at is not None:
            self._in_row = self._in_row + 1 if time.monotonic() - self._sent_at <= AT_ONCE else 0
            self._sent_at = None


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
    vehicle_link_id : int
        The signing link id the vehicle signs its frames to us with (its link to us);
        signed frames with any other link id are refused.
    """

    url: str
    source_system: int
    source_component: int
    counters: LinkCounters = field(default_factory=LinkCounters)
    pinned: tuple[int, int, Address] | None = None  # (sysid, compid, address) of the vehicle
    candidates: list[Address] = field(default_factory=list)
    signing_key: bytes | None = field(default=None, repr=False)
    vehicle_link_id: int = OFFBOARD_LINK_ID

    def __post_init__(self) -> None:
        kind, addr = parse_endpoint(self.url)
        self._peer: Address | None = addr if kind == "udpout" else None
        self.sock = bind_udp(addr if kind == "udpin" else (_local_for(addr[0]), 0), self.url)
        self.mav = mavlink2.MAVLink(None, srcSystem=self.source_system, srcComponent=self.source_component)
        self._parser = DatagramParser()
        self._answer_delay = AnswerDelay()
        self._check = None
        self._refusals_said: dict[str, str] = {}  # reason -> the first refused message, described
        self._refusals_new: list[str] = []
        if self.signing_key is not None:
            self._check = SignatureCheck(SigningPolicy(self.signing_key, NOTHING_UNSIGNED, NODE_LINK_ID,
                                                       peer_link_id=self.vehicle_link_id))
            sign_outgoing(self.mav, self.signing_key, NODE_LINK_ID)
        self._sequences: dict[tuple[int, int], _Sequence] = {}
        self._held: dict[Address, list[bytes]] | None = None  # packets of a together() block, by destination

    # ------------------------------------------------------------------ sending
    def send(self, msg, to: Address | None = None) -> bytes | None:
        """Pack ``msg`` and send it to the pinned vehicle (or ``to``, a candidate).

        Returns the packed frame, or None when there is nobody to send to.
        """
        dest = to or (self.pinned[2] if self.pinned else self._peer)
        if dest is None:
            return None
        follow_clock(self.mav)
        buf = bytes(msg.pack(self.mav))
        self.mav.seq = (self.mav.seq + 1) % 256
        if self._held is not None:
            self._held.setdefault(dest, []).append(buf)
        else:
            self._send_datagram(buf, dest)
        return buf

    @contextlib.contextmanager
    def together(self) -> Iterator[None]:
        """What :meth:`send` packs inside leaves on leaving, to each destination as few datagrams as
        hold it: one turn's TIMESYNC reply, heartbeat and setpoint wake the vehicle once, not three
        times (a lockstep vehicle waits on the setpoint; PX4 parses every packet of a datagram)."""
        self._held = {}
        try:
            yield
        finally:
            held, self._held = self._held, None
            for dest, packets in held.items():
                for datagram in join_packets(packets):
                    self._send_datagram(datagram, dest)

    def _send_datagram(self, data: bytes, dest: Address) -> None:
        self._answer_delay.sent()
        try:
            self.sock.sendto(data, dest)
        except OSError:  # ECONNREFUSED from an earlier ICMP, unreachable host: the link is UDP
            self.counters.send_errors += 1

    @property
    def answers_at_once(self) -> bool:
        """Whether the vehicle answered what was last sent at once (:class:`AnswerDelay`: lockstep)."""
        return self._answer_delay.at_once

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
        datagrams = receive_datagrams(self.sock, timeout)
        if datagrams:
            self._answer_delay.heard()
        for data, addr in datagrams:
            for msg in self._parse(data, addr):
                accepted = self._accept(msg, addr)
                if accepted is not None:
                    out.append(accepted)
        return out

    def _parse(self, data: bytes, addr: Address) -> list[Any]:
        """Decode one datagram on its own; [] (and a count) if anything in it is malformed."""
        self.counters.datagrams += 1
        parsed = self._parser.parse(data)
        if parsed is None:
            self.counters.malformed += 1
            return []
        if self._check is None:
            return parsed.messages
        taken = []
        for msg in parsed.messages:
            reason = self._check.refusal(msg)
            if reason is None:
                taken.append(msg)
            else:
                self._refused(reason, msg, addr)
        return taken

    def _refused(self, reason: str, msg, addr: Address) -> None:
        self.counters.refused += 1
        self.counters.refusals[reason] = self.counters.refusals.get(reason, 0) + 1
        if reason not in self._refusals_said:
            what = (f"{msg.get_type()} of {msg.get_srcSystem()}/{msg.get_srcComponent()} from {addr[0]}:{addr[1]}: "
                    f"{REFUSAL_MEANING.get(reason, reason)}")
            self._refusals_said[reason] = what
            self._refusals_new.append(f"refused {reason} {what}")

    def new_refusals(self) -> list[str]:
        """One line for each kind of refusal seen for the first time since the last call."""
        lines, self._refusals_new = self._refusals_new, []
        return lines

    def refusal_summary(self) -> str:
        """The refusals so far, by reason, each with its first message (empty if none)."""
        return "; ".join(f"{self.counters.refusals[reason]} {reason} (first: {what})"
                         for reason, what in self._refusals_said.items())

    def _accept(self, msg, addr: Address) -> Received | None:
        source = (msg.get_srcSystem(), msg.get_srcComponent())
        if source == (self.source_system, self.source_component):
            return None  # our own frames looped back
        if self.pinned is not None and (source[0] != self.pinned[0] or addr != self.pinned[2]):
            self.counters.foreign += 1
            return None
        self.counters.messages += 1
        sequence = self._sequences.get(source) or self._sequences.setdefault(source, _Sequence())
        seq = sequence.extend(msg.get_seq())
        return Received(msg, addr, seq)

    def close(self) -> None:
        self.sock.close()


def open_link(config: NodeConfig) -> NodeLink:
    """The node's link, bound; a bad endpoint is a NodeError with exit code 2."""
    try:
        return NodeLink(config.mavlink, config.source_system, config.source_component,
                        signing_key=config.signing_key, vehicle_link_id=config.vehicle_link_id)
    except LinkError as exc:
        raise NodeError(str(exc), 2) from None
