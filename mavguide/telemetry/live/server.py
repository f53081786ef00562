"""``mavguide foxglove``: the live Zenoh telemetry over the Foxglove WebSocket protocol.

A Zenoh subscriber feeds :class:`~mavguide.telemetry.live.view.TelemetryView` (the
channels of the MCAP file, the same topics and schemas) into the Foxglove SDK's
WebSocket server (``foxglove.websocket.v1``), so Foxglove (desktop or web)
connected to ``ws://localhost:8765`` shows the landing as it flies.

A viewer must never slow the flight: unlike the loggers, the subscriber uses a
ring channel (when the viewer falls behind, the oldest samples are dropped and
counted), and it is not announced as a logger (publishers do not wait for it).

Viewers connect through :class:`~mavguide.telemetry.live.origin.OriginGate`, which refuses
a browser page of another site (its ``Origin`` header); the SDK's server behind it
listens on loopback over TLS that only the gate trusts. The gate holds what viewers send
while a channel is declared: the SDK advertises a channel before it can take
subscriptions to it (see :mod:`~mavguide.telemetry.live.origin`).
"""
from __future__ import annotations

import threading
import time
from collections.abc import Callable
from contextlib import ExitStack
from dataclasses import dataclass, field

import foxglove
import zenoh

from mavguide.certificates import loopback_certificate
from mavguide.mavlink.datagram import FrameDecoder
from mavguide.telemetry.live.origin import OriginGate
from mavguide.telemetry.live.view import Channel, TelemetryView, sequence_of
from mavguide.telemetry.network.config import ConfigError, check_key_expr, open_session
from mavguide.telemetry.network.keys import decode_sample

__all__ = ["LiveOptions", "LiveStats", "run_live"]

POLL = 0.005  # s between looks at an idle channel (and at the stop flag)


@dataclass(frozen=True)
class LiveOptions:
    """Options of one live server.

    Attributes
    ----------
    key : str
        Key expression subscribed to.
    host, port : str, int
        Where the WebSocket server listens (``ws://host:port``).
    capacity : int
        Samples the ring channel holds; the oldest go first when the viewer is behind.
    allow_origins : frozenset of str
        Browser origins (``scheme://host[:port]``, normalized) let in besides this machine's.
    """

    key: str = "mavguide/**"
    host: str = "127.0.0.1"
    port: int = 8765
    capacity: int = 65536
    allow_origins: frozenset[str] = frozenset()


@dataclass
class LiveStats:
    """What a live server forwarded: ``samples`` received, ``messages`` logged on channels;
    viewers let in and refused for their Origin."""

    samples: int = 0
    messages: int = 0
    undecodable: int = 0
    viewers: int = 0
    origins_refused: int = 0


@dataclass(frozen=True)
class _Sink:
    """The view's channels as Foxglove SDK channels of one context; each is declared holding ``held``
    (the viewers' subscriptions wait until the server can take them)."""

    context: foxglove.Context
    stats: LiveStats
    held: threading.Lock
    channels: dict[str, foxglove.Channel] = field(default_factory=dict)

    def emit(self, channel: Channel, log_ns: int, pub_ns: int, seq: int, data: bytes) -> None:
        fox = self.channels.get(channel.topic)
        if fox is None:
            schema = foxglove.Schema(name=channel.schema_name, encoding=channel.schema_encoding,
                                     data=channel.schema_data)
            with self.held:
                fox = self.channels[channel.topic] = foxglove.Channel(
                    channel.topic, schema=schema, message_encoding=channel.message_encoding, context=self.context)
        fox.log(data, log_time=log_ns)
        self.stats.messages += 1


def _forward(sample: zenoh.Sample, view: TelemetryView, mav: FrameDecoder, stats: LiveStats) -> None:
    payload = sample.payload.to_bytes()
    log_ns = time.time_ns()
    stamp, attachment = sample.timestamp, sample.attachment
    pub_ns = log_ns if stamp is None else int(stamp.get_time_as_ntp64().as_secs_f64() * 1e9)
    seq = sequence_of(None if attachment is None else attachment.to_bytes().decode("utf-8", "replace"))
    decoded = decode_sample(str(sample.encoding), payload, mav)
    stats.samples += 1
    stats.undecodable += decoded.error is not None
    view.sample(str(sample.key_expr), log_ns, pub_ns, seq, payload, decoded)


def run_live(options: LiveOptions, config: zenoh.Config, stop: threading.Event,
             on_ready: Callable[[str], None] | None = None) -> LiveStats:
    """Serve until ``stop`` is set; ``on_ready(url)`` once listening and subscribed.

    Raises
    ------
    ConfigError
        Unusable key expression or Zenoh configuration, or the port cannot be listened on.
    """
    check_key_expr(options.key)
    context = foxglove.Context()
    ca, cert, private_key = loopback_certificate()
    stats = LiveStats()
    with ExitStack() as running:  # stopped in reverse: the session, the gate, the SDK's server
        try:
            server = foxglove.start_server(name="mavguide", host="127.0.0.1", port=0, context=context,
                                           tls_cert=cert, tls_key=private_key)
        except Exception as exc:  # the SDK raises its own error type
            raise ConfigError(f"cannot start the Foxglove server: {exc}") from None
        running.callback(server.stop)
        try:
            gate = OriginGate(options.host, options.port, server.port, ca, options.allow_origins).start()
        except OSError as exc:
            raise ConfigError(f"cannot serve on {options.host}:{options.port}: {exc.strerror or exc}") from None
        running.callback(gate.stop)
        session = open_session(config)
        running.callback(session.close)
        sub = session.declare_subscriber(options.key, zenoh.handlers.RingChannel(options.capacity))
        view = TelemetryView(_Sink(context, stats, gate.held).emit)
        mav = FrameDecoder()
        if on_ready is not None:
            on_ready(f"ws://{options.host}:{gate.port}")
        while not stop.is_set():
            sample = sub.handler.try_recv()
            if sample is None:
                stop.wait(POLL)
                continue
            _forward(sample, view, mav, stats)
        sub.undeclare()
    stats.viewers, stats.origins_refused = gate.accepted, gate.refused
    return stats
