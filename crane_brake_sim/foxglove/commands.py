"""What a Foxglove client may publish to the node, and the command each message becomes.

A client advertises a channel (Foxglove's Publish panel, a script) on one of the topics the
node subscribes to (full names: ``/crane/emergency_stop``, ``/crane/brakes/<brake>/release``,
``/crane/motor/speed_command``, ``/crane/motor/drive_takeover``) with the same type, and sends messages in ``cdr`` (what
Foxglove sends to a ROS 2 server) or ``json`` (``{"data": true}``). Each message becomes the
node's command for that topic, as a ROS message on it would, with source ``foxglove``: the
stop is applied and recorded (``emergency_stop`` in the MCAP file, ``stop.source`` on status),
a brake release, speed command or drive takeover (``true``; ``false`` is refused: only a stop
switches the drive off) goes through ``applied_actions``. Anything else is refused
with a reason (the server tells the client). No ROS and no foxglove import here.
"""
from __future__ import annotations

import json
import math
import struct
from dataclasses import dataclass
from typing import Any, Callable

from crane_brake_sim.model.actions import BrakeRelease, DriveTakeover, SpeedCommand
from crane_brake_sim.runtime.commands import ApplyAction, EmergencyStop, StopReleased

SOURCE = "foxglove"
ENCODINGS = ("cdr", "json")
BOOL = "std_msgs/msg/Bool"
FLOAT64 = "std_msgs/msg/Float64"
_CDR_LE = b"\x00\x01\x00\x00"


class Refused(ValueError):
    """A client channel or message the node does not take (the text says why)."""


def _type_name(schema_name: str) -> str:
    """``std_msgs/Bool`` and ``std_msgs/msg/Bool`` alike -> ``std_msgs/msg/Bool``."""
    parts = schema_name.split("/")
    return f"{parts[0]}/msg/{parts[1]}" if len(parts) == 2 else schema_name


def decode_bool(encoding: str, data: bytes) -> bool:
    if encoding == "json":
        return bool(_json_field(data, bool))
    if len(data) < 5 or data[0] != 0 or data[1] not in (0, 1):
        raise Refused(f"not a CDR std_msgs/msg/Bool ({len(data)} bytes)")
    if data[4] not in (0, 1):
        raise Refused(f"CDR std_msgs/msg/Bool with data byte {data[4]}")
    return data[4] == 1


def decode_float64(encoding: str, data: bytes) -> float:
    if encoding == "json":
        value = float(_json_field(data, (int, float)))
    else:
        if len(data) < 12 or data[0] != 0 or data[1] not in (0, 1):
            raise Refused(f"not a CDR std_msgs/msg/Float64 ({len(data)} bytes)")
        value = struct.unpack("<d" if data[1] == 1 else ">d", bytes(data[4:12]))[0]
    if not math.isfinite(value):
        raise Refused(f"speed command {value!r}: must be finite")
    return value


def _json_field(data: bytes, kind) -> Any:
    try:
        obj = json.loads(bytes(data).decode("utf-8"))
    except (UnicodeDecodeError, ValueError) as exc:
        raise Refused(f"not JSON: {exc}") from None
    if not isinstance(obj, dict) or "data" not in obj or not isinstance(obj["data"], kind) \
            or (kind is not bool and isinstance(obj["data"], bool)):
        raise Refused(f"JSON message must be {{\"data\": ...}} of the topic's type, got {obj!r}")
    return obj["data"]


def bool_cdr(value: bool) -> bytes:
    """std_msgs/msg/Bool in CDR, as rclpy serializes it (what the MCAP file records)."""
    return _CDR_LE + (b"\x01" if value else b"\x00")


@dataclass(frozen=True)
class Target:
    """A topic a client may publish on: its type and how a message becomes a command."""

    topic: str
    type_name: str
    command: Callable[[str, bytes], Any]   # (encoding, data) -> Command


def _stop(encoding: str, data: bytes):
    value = decode_bool(encoding, data)
    cdr = bool_cdr(value)
    if value:
        return EmergencyStop(source=SOURCE, info={}, data=cdr)
    return StopReleased(info={}, data=cdr)


def _takeover(encoding: str, data: bytes):
    if not decode_bool(encoding, data):
        raise Refused("drive_takeover false: only a stop switches the drive off")
    return ApplyAction(action=DriveTakeover(), source=SOURCE)


def targets(stop_topic: str, brake_topics: dict[str, str], speed_topic: str,
            takeover_topic: str | None = None) -> dict[str, Target]:
    """{full topic: Target} for the stop, each brake's release ({brake: full topic}), the
    motor speed command and (where given) the drive takeover."""
    out = {stop_topic: Target(stop_topic, BOOL, _stop)}
    for brake, topic in brake_topics.items():
        out[topic] = Target(topic, BOOL, lambda enc, data, b=brake: ApplyAction(
            action=BrakeRelease(b, decode_bool(enc, data)), source=SOURCE))
    out[speed_topic] = Target(speed_topic, FLOAT64, lambda enc, data: ApplyAction(
        action=SpeedCommand(decode_float64(enc, data)), source=SOURCE))
    if takeover_topic is not None:
        out[takeover_topic] = Target(takeover_topic, BOOL, _takeover)
    return out


def check_advertised(table: dict[str, Target], topic: str, encoding: str,
                     schema_name: str) -> Target:
    """The target of a client channel, or :class:`Refused` naming what is allowed."""
    target = table.get(topic)
    if target is None:
        raise Refused(f"the node takes no messages on {topic!r}; it takes "
                      + ", ".join(f"{t} ({x.type_name})" for t, x in sorted(table.items())))
    if encoding not in ENCODINGS:
        raise Refused(f"{topic}: encoding {encoding!r}: must be one of {', '.join(ENCODINGS)}")
    if schema_name and _type_name(schema_name) != target.type_name:
        raise Refused(f"{topic}: schema {schema_name!r}: must be {target.type_name}")
    return target
