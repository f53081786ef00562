"""UDP MAVLink links: one socket per link, pymavlink encode/parse, garbage counting.

Like PX4 SITL, a link sends to a configured address and also answers every peer
that sent it a valid MAVLink packet. What the vehicle says in one turn of its loop
(a frame's streams, the replies to one message) leaves as one datagram per peer,
whole packets back to back up to :data:`~mavguide.mavlink.udp.MAX_SEND` bytes, as ArduPilot packs its UDP
links: one system call and one wake-up of the reader per turn instead of one per
message. Datagrams are parsed one at a time, each on its own
(a UDP datagram holds whole packets; a partial packet must not leak into the next
datagram). A datagram with anything wrong in it (bad
prefix, CRC, length, trailing bytes) is dropped whole and counted.
"""
from __future__ import annotations

import logging
import socket
from collections import OrderedDict
from dataclasses import dataclass

from mavguide.mavlink.datagram import DatagramParser
from mavguide.mavlink.dialect import mavlink
from mavguide.mavlink.signing import SignatureCheck, SigningPolicy, StreamTable, follow_clock, sign_outgoing
from mavguide.mavlink.udp import join_packets
from plant_sim.config import COMPID, SYSID, Address

log = logging.getLogger("plant_sim.links")

MAX_DATAGRAM = 65535
MAX_PEERS = 8  # the configured target plus the most recent senders
MAX_BURST = 256  # datagrams read per call, so one flooding peer cannot starve the loop


@dataclass
class LinkCounters:
    datagrams: int = 0
    messages: int = 0
    malformed: int = 0  # datagrams dropped as corrupt
    unknown: int = 0  # well-framed packets of an unknown message id
    send_errors: int = 0
    refused: int = 0  # messages refused by the signing policy (unsigned, forged, replayed, stale)


class UdpLink:
    """One MAVLink link over UDP.

    Parameters
    ----------
    name : str
        ``"gcs"`` or ``"offboard"`` (for logs and routing).
    target : (host, port)
        Where to send when nobody has talked to the link yet (and always).
    bind_host : str
        Local interface.
    local_port : int
        Local UDP port; 0 = ephemeral.
    sysid : int
        The vehicle's system id (the packets' source).
    signing : SigningPolicy, optional
        Sign everything sent, and take only what the policy accepts (docs/plant_sim.md).
    replay_table : StreamTable, optional
        The signing streams seen, shared by all the vehicle's links (a frame taken on one
        link is a replay on another); a table of its own without it.
    """

    def __init__(self, name: str, target: Address, bind_host: str = "127.0.0.1", local_port: int = 0,
                 sysid: int = SYSID, signing: SigningPolicy | None = None, replay_table: StreamTable | None = None):
        self.name = name
        self.target = target
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.bind((bind_host, local_port))
        except OSError:
            self.sock.close()
            raise
        self.sock.setblocking(False)
        self._encoder = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=COMPID)
        table = StreamTable() if replay_table is None else replay_table
        self.check = None if signing is None else SignatureCheck(signing, table)
        self._refusals_said: set[str] = set()
        if signing is not None:
            sign_outgoing(self._encoder, signing.key, signing.link_id)
        self._parser = DatagramParser()
        self._peers: OrderedDict[Address, None] = OrderedDict()
        self._pending: dict[Address, list[bytes]] = {}
        self.counters = LinkCounters()

    @property
    def local_port(self) -> int:
        return self.sock.getsockname()[1]

    def peers(self) -> list[Address]:
        return [self.target, *[p for p in self._peers if p != self.target]]

    def send(self, msg, addr: Address | None = None) -> None:
        """Pack ``msg`` (MAVLink 2, this link's sequence) for ``addr`` or for every peer; it leaves
        with the next :meth:`flush`."""
        follow_clock(self._encoder)
        buf = msg.pack(self._encoder)
        self._encoder.seq = (self._encoder.seq + 1) % 256
        for dest in [addr] if addr is not None else self.peers():
            self._pending.setdefault(dest, []).append(buf)

    def flush(self) -> None:
        """Send what :meth:`send` packed: to each peer its packets in order, as few datagrams of at
        most :data:`~mavguide.mavlink.udp.MAX_SEND` bytes as hold them."""
        pending, self._pending = self._pending, {}
        for dest, packets in pending.items():
            for datagram in join_packets(packets):
                try:
                    self.sock.sendto(datagram, dest)
                except OSError as exc:  # e.g. ECONNREFUSED from an earlier ICMP, unreachable host
                    self.counters.send_errors += 1
                    log.debug("%s: send to %s failed: %s", self.name, dest, exc)

    def receive(self) -> list[tuple[mavlink.MAVLink_message, Address]]:
        """Read the pending datagrams; return the valid messages with their sender."""
        out: list[tuple[mavlink.MAVLink_message, Address]] = []
        for _ in range(MAX_BURST):
            try:
                data, addr = self.sock.recvfrom(MAX_DATAGRAM)
            except BlockingIOError:
                break
            except OSError as exc:  # ICMP port unreachable from a previous send, etc.
                log.debug("%s: recv error: %s", self.name, exc)
                continue
            msgs = self.parse(data)
            if self.check is not None:
                msgs = self._signed_only(msgs, addr)
            if msgs:  # a sender the policy refused entirely is not a peer: nothing is sent to it
                self._remember(addr)
                out.extend((m, addr) for m in msgs)
        return out

    def _signed_only(self, msgs: list, addr: Address) -> list:
        """The messages the signing policy takes; each kind of refusal is logged once."""
        assert self.check is not None
        taken = []
        for m in msgs:
            reason = self.check.refusal(m)
            if reason is None:
                taken.append(m)
                continue
            self.counters.refused += 1
            if reason not in self._refusals_said:
                self._refusals_said.add(reason)
                log.warning("%s: refused %s %s from %s (further refusals counted, not logged)",
                            self.name, reason, m.get_type(), addr)
        return taken

    def parse(self, data: bytes) -> list:
        """Decode one datagram; [] (and a count) if anything in it is malformed."""
        self.counters.datagrams += 1
        parsed = self._parser.parse(data)
        if parsed is None:
            self.counters.malformed += 1
            return []
        self.counters.unknown += parsed.unknown
        self.counters.messages += len(parsed.messages)
        return parsed.messages

    def _remember(self, addr: Address) -> None:
        self._peers[addr] = None
        self._peers.move_to_end(addr)
        while len(self._peers) > MAX_PEERS:
            self._peers.popitem(last=False)

    def close(self) -> None:
        self.sock.close()
