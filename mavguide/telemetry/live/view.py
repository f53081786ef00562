"""The Foxglove view of the telemetry: channels, schemas and messages, for any sink.

One :class:`TelemetryView` turns each received sample into messages on channels,
the same for the MCAP file (:class:`~mavguide.telemetry.record.files.McapSink`) and the live
WebSocket server (:mod:`~mavguide.telemetry.live.server`):

- every JSON topic ``mavguide/<vehicle>/<topic>``: the payload as received, JSON
  encoding, a JSON Schema (``mavguide.<topic>``) inferred from its first sample;
- every MAVLink key ``mavguide/<vehicle>/mavlink/<NAME>``: the decoded fields, JSON,
  schema ``mavlink.<NAME>``;
- ``mavguide/<vehicle>/mavlink_frames``: every raw frame as received (message
  encoding ``mavlink``, no schema), the tlog's content;
- derived from each state, Foxglove's well-known schemas (protobuf):
  ``view/transform`` (foxglove.FrameTransform ``pad`` -> ``<vehicle>``),
  ``view/pose`` (foxglove.PoseInFrame in ``pad``), ``view/fix`` (foxglove.LocationFix
  from the local position and the plant's home, :data:`mavguide.defaults.HOME`), and
  ``view/scene`` (foxglove.SceneUpdate: the pad, the flown trajectory in pieces of
  :data:`TRAJECTORY_PIECE` states, and the planned path of each plan).

Frames: ``pad`` is the pad-centred ENU frame of the state's ``pos_enu``.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import orjson
from foxglove import messages as fm

import mavguide.telemetry.network.keys as keys
from mavguide.defaults import HOME
from mavguide.model.frames import enu_to_geodetic
from mavguide.model.vehicle import G0

__all__ = ["TelemetryView", "Channel", "json_schema", "sequence_of", "FRAMES_TOPIC", "DERIVED"]

FRAMES_TOPIC = "mavlink_frames"
#: Derived topic -> Foxglove schema class.
DERIVED: dict[str, Any] = {"view/transform": fm.FrameTransform, "view/pose": fm.PoseInFrame, "view/fix": fm.LocationFix,
           "view/scene": fm.SceneUpdate}
#: States per piece of the drawn trajectory (one SceneUpdate entity each).
TRAJECTORY_PIECE = 10
PATH_POINTS = 40  # points of a drawn planned path
PAD_RADIUS = 15.0  # m, as drawn
IDENTITY = fm.Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)  # no rotation: the view draws no attitude


@dataclass(frozen=True)
class Channel:
    """One channel: what every sink needs to declare it."""

    topic: str
    message_encoding: str
    schema_name: str
    schema_encoding: str  # "" when schemaless
    schema_data: bytes


def sequence_of(source: str | None) -> int:
    """The publisher's sequence number from a sample's ``<name>/<seq>`` attachment (0 if none), as an
    MCAP message's sequence holds it (32 bits)."""
    found = keys.split_source(source)
    return 0 if found is None else found[1] & 0xFFFFFFFF


def json_schema(title: str, sample: Any) -> dict:
    """A JSON Schema of the fields of ``sample``: their types as in it (a field null there has
    no type; other fields may come, ``additionalProperties`` is not restricted)."""
    return {**_schema_of(sample), "title": title, "$schema": "https://json-schema.org/draft/2020-12/schema"}


#: The JSON Schema type of a decoded JSON scalar.
JSON_TYPES = {bool: "boolean", int: "number", float: "number", str: "string"}


def _schema_of(value: Any) -> dict:
    if type(value) in JSON_TYPES:
        return {"type": JSON_TYPES[type(value)]}
    if isinstance(value, list):
        return {"type": "array", "items": _schema_of(value[0]) if value else {}}
    if isinstance(value, dict):
        return {"type": "object", "properties": {str(k): _schema_of(v) for k, v in value.items()}}
    return {}


def _stamp(ns: int) -> fm.Timestamp:
    return fm.Timestamp(ns // 1_000_000_000, ns % 1_000_000_000)


def _point(p) -> fm.Point3:
    return fm.Point3(x=float(p[0]), y=float(p[1]), z=float(p[2]))


def _vector3(p) -> fm.Vector3:
    return fm.Vector3(x=float(p[0]), y=float(p[1]), z=float(p[2]))




@dataclass
class _Vehicle:
    """What the view remembers of one vehicle: the last state and the trajectory piece."""

    last_r: list | None = None
    last_v: list | None = None
    piece: list = field(default_factory=list)
    pieces: int = 0


Emit = Callable[[Channel, int, int, int, bytes], None]  # channel, log ns, publish ns, sequence, data
At = tuple[int, int, int]  # a message's log ns, publish ns and sequence


class TelemetryView:
    """Samples in, channel messages out through ``emit(channel, log_ns, publish_ns, seq, data)``.

    ``emit`` is called with a :class:`Channel` the sink has not seen before as often as
    with known ones: the sink declares a channel on its first message.
    """

    def __init__(self, emit: Emit):
        self._emit = emit
        self._channels: dict[str, Channel] = {}
        self._vehicles: dict[str, _Vehicle] = {}

    def sample(self, key: str, log_ns: int, pub_ns: int, seq: int, payload: bytes, decoded: keys.Decoded) -> None:
        """One received sample (its payload as received and decoded): its messages, every channel."""
        vehicle, topic = keys.split_key(key)
        at = (log_ns, pub_ns, seq)
        if decoded.kind == "mavlink" and vehicle is not None:
            self._emit(self._channel(keys.topic_key(vehicle, FRAMES_TOPIC), "mavlink"), *at, payload)
        if decoded.text is None:
            return
        if decoded.kind == "mavlink":  # a channel's schema from its first fields as JSON has them (NaN: null)
            self._emit(self._channel(key, f"mavlink.{key.rsplit('/', 1)[-1]}", decoded.text), *at, decoded.text)
            return
        value = decoded.value
        self._emit(self._channel(key, f"mavguide.{topic.replace('/', '.')}", value), *at, keys.encode_json(value))
        if vehicle is not None and type(value) is dict:
            if topic == "state":
                self._state(vehicle, at, value)
            elif topic == "plan":
                self._plan(vehicle, at, value)

    def _channel(self, key: str, name: str, sample: Any = None) -> Channel:
        """The channel of ``key``, made on its first message: ``name`` ``mavlink`` is schemaless, a
        :data:`DERIVED` topic has its Foxglove schema, any other name a JSON schema from ``sample``
        (JSON text is decoded first)."""
        channel = self._channels.get(key)
        if channel is None:
            if name == "mavlink":
                channel = Channel(key, "mavlink", "", "", b"")
            elif name in DERIVED:
                schema = DERIVED[name].get_schema()
                channel = Channel(key, schema.encoding, schema.name, schema.encoding, bytes(schema.data))
            else:
                sample = orjson.loads(sample) if isinstance(sample, bytes) else sample
                channel = Channel(key, "json", name, "jsonschema", keys.encode_json(json_schema(name, sample)))
            self._channels[key] = channel
        return channel

    def _derived(self, vehicle: str, topic: str, at: At, message: Any) -> None:
        self._emit(self._channel(keys.topic_key(vehicle, topic), topic), *at, message.encode())

    def _state(self, vehicle: str, at: At, state: dict) -> None:
        r: Any = state.get("pos_enu")
        v: Any = state.get("vel_enu")
        if not _vector(r):
            return
        v = v if _vector(v) else None
        self._trajectory(vehicle, at, r, v)
        stamp = _stamp(at[0])
        self._derived(vehicle, "view/transform", at, fm.FrameTransform(
            timestamp=stamp, parent_frame_id="pad", child_frame_id=vehicle, translation=_vector3(r), rotation=IDENTITY))
        self._derived(vehicle, "view/pose", at, fm.PoseInFrame(
            timestamp=stamp, frame_id="pad", pose=fm.Pose(position=_vector3(r), orientation=IDENTITY)))
        lat, lon, alt = enu_to_geodetic(r, HOME)
        self._derived(vehicle, "view/fix", at, fm.LocationFix(
            timestamp=stamp, frame_id=vehicle, latitude=lat, longitude=lon, altitude=alt,
            velocity=None if v is None else _vector3(v)))

    def _trajectory(self, vehicle: str, at: At, r, v) -> None:
        """Remember the state; every TRAJECTORY_PIECE states, draw the piece (and the pad again)."""
        known = self._vehicles.setdefault(vehicle, _Vehicle())
        known.last_r, known.last_v = r, v
        known.piece.append(_point(r))
        if len(known.piece) < TRAJECTORY_PIECE:
            return
        stamp = _stamp(at[0])
        piece = _line(stamp, f"trajectory/{known.pieces}", known.piece, 3.0, fm.Color(r=0.1, g=0.6, b=1.0, a=1.0))
        self._derived(vehicle, "view/scene", at, fm.SceneUpdate(entities=[_pad(stamp), piece]))
        known.pieces += 1
        known.piece = [known.piece[-1]]  # the next piece starts where this one ends

    def _plan(self, vehicle: str, at: At, plan: dict) -> None:
        known = self._vehicles.get(vehicle)
        a0, a1, T = plan.get("a0"), plan.get("a1"), plan.get("T")
        if known is None or known.last_v is None or not (_vector(a0) and _vector(a1)) \
                or not isinstance(T, (int, float)) or not 0 < T < 1e4:
            return
        points = [_point(p) for p in planned_path(known.last_r, known.last_v, a0, a1, float(T))]
        entity = _line(_stamp(at[0]), "planned_path", points, 2.0, fm.Color(r=1.0, g=0.55, b=0.0, a=0.9))
        self._derived(vehicle, "view/scene", at, fm.SceneUpdate(entities=[entity]))


def planned_path(r, v, a0, a1, T: float, n: int = PATH_POINTS) -> list[tuple[float, float, float]]:
    """Positions along a plan: its control ``a0 + a1 t`` plus constant gravity, from ``(r, v)``.

    A sketch for the eye: drag, gusts and the change of gravity with altitude are
    left out (the guidance's own model has them).
    """
    out = []
    for k in range(n + 1):
        t = T * k / n
        acc = [a0[i] * t * t / 2 + a1[i] * t ** 3 / 6 for i in range(3)]
        acc[2] -= G0 * t * t / 2
        out.append((r[0] + v[0] * t + acc[0], r[1] + v[1] * t + acc[1], r[2] + v[2] * t + acc[2]))
    return out


def _line(stamp, entity_id: str, points: list, thickness: float, color: fm.Color) -> fm.SceneEntity:
    """A scene entity in ``pad``: one line through ``points``."""
    line = fm.LinePrimitive(thickness=thickness, scale_invariant=True, points=points, color=color)
    return fm.SceneEntity(timestamp=stamp, frame_id="pad", id=entity_id, frame_locked=True, lines=[line])


def _pad(stamp) -> fm.SceneEntity:
    disc = fm.CylinderPrimitive(pose=fm.Pose(position=_vector3((0.0, 0.0, -0.25)), orientation=IDENTITY),
                                size=_vector3((2 * PAD_RADIUS, 2 * PAD_RADIUS, 0.5)),
                                bottom_scale=1.0, top_scale=1.0, color=fm.Color(r=0.8, g=0.8, b=0.8, a=1.0))
    label = fm.TextPrimitive(pose=fm.Pose(position=_vector3((0.0, 0.0, 2.0)), orientation=IDENTITY),
                             billboard=True, font_size=14.0, scale_invariant=True,
                             color=fm.Color(r=1.0, g=1.0, b=1.0, a=1.0), text="pad")
    return fm.SceneEntity(timestamp=stamp, frame_id="pad", id="pad", frame_locked=True, cylinders=[disc],
                          texts=[label])


def _vector(value) -> bool:
    return type(value) is list and len(value) == 3 and all(type(x) in (int, float) for x in value)
