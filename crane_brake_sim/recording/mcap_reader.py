"""Read a recorded run (``brake_sim_node`` or ``crane-brake-sim simulate``) back into arrays.

An independent reader: the file is read with ``mcap``'s stream reader and the messages are
decoded from the schema text stored in the file by ``mcap_ros2.decoder`` (mcap-ros2-support),
not by the classes that wrote them (no rclpy: mcap-ros2-support is a dependency of the
package). A file whose writer was
killed (no summary section, last chunk cut) is read up to where it ends.

:class:`RecordedRun` has the array attributes of
:class:`~crane_brake_sim.model.telemetry.Telemetry` that the sample topics carry
(``time_s``, ``shaft_torque_Nm``, ``brake_torque_Nm``, ``brake_angle_rad``,
``brake_speed_rad_s``, ``rope_force_N``, ``girder_moment_Nm``, ``body_angle_rad``,
``body_speed_rad_s``, ``hook_position_m``, ``hook_velocity_m_s``, the name tuples and
``stop_time_s``), so plotting and summary code can take either.
"""
from __future__ import annotations

import json
import os
import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

SAMPLE_TOPICS = ("shaft_torques", "brake_torques", "rope_force", "joint_states", "girder_moment")
STATUS_TOPIC = "status"
STOP_TOPIC = "emergency_stop"
ACTIONS_TOPIC = "applied_actions"
EXPECTED_TYPES = {
    "shaft_torques": "sensor_msgs/msg/JointState",
    "brake_torques": "sensor_msgs/msg/JointState",
    "rope_force": "geometry_msgs/msg/WrenchStamped",
    "joint_states": "sensor_msgs/msg/JointState",
    "girder_moment": "geometry_msgs/msg/WrenchStamped",
    "status": "diagnostic_msgs/msg/DiagnosticArray",
    "emergency_stop": "std_msgs/msg/Bool",
}
HOOK_JOINT = "hook"
#: the first sample of a run is at its start_time_s; this much later is still the same run
#: (samples left out at the start because they are not on every topic), more is a clock
#: origin that does not belong to the stamps
START_SLACK_S = 1.0


class RecordingError(ValueError):
    """Not a readable crane_brake_sim recording (one-line message naming the problem)."""


@dataclass
class RecordedRun:
    path: Path
    namespace: str
    channels: dict[str, str]                  # full topic -> schema name
    message_counts: dict[str, int]            # full topic -> messages
    frames: dict[str, str]                    # relative sample topic -> frame_id
    stamps_ns: np.ndarray                     # (K,) sample stamps present on every sample topic
    time_s: np.ndarray                        # (K,) model time (stamp - origin) / 1e9
    shaft_names: tuple[str, ...]
    shaft_torque_Nm: np.ndarray
    brake_names: tuple[str, ...]
    brake_torque_Nm: np.ndarray
    brake_angle_rad: np.ndarray
    brake_speed_rad_s: np.ndarray
    rope_force_N: np.ndarray
    girder_moment_Nm: np.ndarray
    body_names: tuple[str, ...]
    body_angle_rad: np.ndarray
    body_speed_rad_s: np.ndarray
    hook_position_m: np.ndarray
    hook_velocity_m_s: np.ndarray
    stop_time_s: float | None
    metadata: Any = None                      # run_metadata.RunMetadata or None
    metadata_error: str = ""
    records: dict[str, dict[str, str]] = field(default_factory=dict)  # last metadata record/name
    status: list[tuple[int, dict[str, dict[str, str]]]] = field(default_factory=list)
    stop_messages_ns: list[int] = field(default_factory=list)
    actions: list[dict] = field(default_factory=list)   # applied_actions records, in time order
    truncated: bool = False
    dropped_samples: int = 0                  # stamps missing on some sample topic
    decoder: str = "mcap_ros2"
    warnings: list[str] = field(default_factory=list)
    origin_ns: int = 0                        # clock ns of model time 0 (first stamp if unknown)
    damage: str = ""                          # a finished file damaged inside: what was lost

    def __len__(self) -> int:
        return int(self.time_s.shape[0])

    def last_status(self, entry_suffix: str = ": mechanism") -> dict[str, str]:
        """Values of the last status message's entry whose name ends with ``entry_suffix``."""
        for _, entries in reversed(self.status):
            for name, values in entries.items():
                if name.endswith(entry_suffix):
                    return values
        return {}


def _stamp_ns(header) -> int:
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


def read_run(path: str | os.PathLike, *, with_status: bool = True) -> RecordedRun:
    """Read and decode a recording. Raises :class:`RecordingError`."""
    from mcap.exceptions import EndOfFile, InvalidMagic, McapError
    from mcap.records import Channel, Message, Metadata, Schema
    from mcap.stream_reader import StreamReader

    from crane_brake_sim.recording import run_metadata as RM

    path = Path(path)
    from mcap_ros2.decoder import DecoderFactory

    factory, decoder_name = DecoderFactory(), "mcap_ros2"
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    raw: dict[int, list[tuple[int, bytes]]] = {}
    meta_records: list[tuple[str, dict[str, str]]] = []
    truncated = False
    try:
        f = open(path, "rb")
    except OSError as exc:
        raise RecordingError(f"{path}: cannot read ({exc.strerror or exc})") from None
    with f:
        started = False
        try:
            for record in StreamReader(f).records:
                started = True
                if isinstance(record, Message):
                    raw.setdefault(record.channel_id, []).append((record.log_time, record.data))
                elif isinstance(record, Channel):
                    channels[record.id] = record
                elif isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Metadata):
                    meta_records.append((record.name, dict(record.metadata)))
        except InvalidMagic:
            raise RecordingError(f"{path}: not an MCAP file (bad magic bytes)") from None
        except (EndOfFile, McapError, EOFError, ValueError, struct.error) as exc:
            if not started:
                raise RecordingError(f"{path}: not an MCAP file (empty or cut before the "
                                     "header)") from None
            truncated = True
            _ = exc
        except Exception as exc:  # noqa: BLE001 - e.g. a corrupt compressed chunk
            if not started:
                raise RecordingError(f"{path}: not an MCAP file ({exc})") from None
            truncated = True
        salvaged = None
        if truncated:  # cut by a kill, or a finished file damaged inside: its index tells
            from .mcap_salvage import salvage

            salvaged = salvage(f)
            if salvaged is not None:
                truncated = False
                schemas, channels, raw = salvaged.schemas, salvaged.channels, salvaged.raw
                meta_records = salvaged.metadata

    by_topic = {ch.topic: ch for ch in channels.values()}
    # namespace from the shaft_torques channel
    candidates = [t for t in by_topic if t.rsplit("/", 1)[-1] == "shaft_torques"]
    if not candidates:
        topics = ", ".join(sorted(by_topic)) or "none"
        raise RecordingError(f"{path}: not a crane_brake_sim recording (no .../shaft_torques "
                             f"topic; topics: {topics})")
    shaft_topic = sorted(candidates)[0]
    namespace = shaft_topic[: -len("shaft_torques")].rstrip("/")

    def full(rel: str) -> str:
        return f"{namespace}/{rel}"

    warnings: list[str] = []
    decoders: dict[int, Any] = {}

    def decoder_of(ch: Channel):
        if ch.id in decoders:
            return decoders[ch.id]
        schema = schemas.get(ch.schema_id)
        if schema is None:
            raise RecordingError(f"{path}: channel {ch.topic} has no schema")
        try:
            dec = factory.decoder_for(ch.message_encoding, schema)
        except Exception as exc:  # noqa: BLE001
            raise RecordingError(f"{path}: cannot decode {ch.topic} ({exc})") from None
        if dec is None:
            raise RecordingError(f"{path}: {ch.topic} is not ROS 2 CDR "
                                 f"({ch.message_encoding}/{schema.encoding})")
        decoders[ch.id] = dec
        return dec

    for rel, expected in EXPECTED_TYPES.items():
        ch = by_topic.get(full(rel))
        if ch is None:
            continue
        schema = schemas.get(ch.schema_id)
        if schema is None or schema.name != expected:
            got = schema.name if schema is not None else "no schema"
            raise RecordingError(f"{path}: {ch.topic} has type {got}, expected {expected}")

    decoded: dict[str, list] = {}
    missing = []
    for rel in SAMPLE_TOPICS:
        ch = by_topic.get(full(rel))
        if ch is None:
            missing.append(full(rel))
            continue
        dec = decoder_of(ch)
        try:
            decoded[rel] = [dec(data) for _, data in raw.get(ch.id, [])]
        except Exception as exc:  # noqa: BLE001
            raise RecordingError(f"{path}: cannot decode {ch.topic} ({exc})") from None
    if missing:
        raise RecordingError(f"{path}: not a complete crane_brake_sim recording (missing "
                             f"topics: {', '.join(missing)})")

    # samples present on every sample topic, in stamp order
    stamp_lists = {rel: np.array([_stamp_ns(m.header) for m in msgs], dtype=np.int64)
                   for rel, msgs in decoded.items()}
    common = None
    for arr in stamp_lists.values():
        common = arr if common is None else np.intersect1d(common, arr)
    common = np.unique(common) if common is not None else np.empty(0, np.int64)
    longest = max((len(a) for a in stamp_lists.values()), default=0)
    dropped = longest - len(common)
    if not len(common):
        raise RecordingError(f"{path}: the recording holds no telemetry samples")

    def rows(rel: str):
        st = stamp_lists[rel]
        order = {int(s): i for i, s in enumerate(st)}
        return [decoded[rel][order[int(s)]] for s in common]

    shaft = rows("shaft_torques")
    brake = rows("brake_torques")
    rope = rows("rope_force")
    joints = rows("joint_states")
    girder = rows("girder_moment")
    frames = {rel: decoded[rel][0].header.frame_id for rel in SAMPLE_TOPICS if decoded[rel]}

    shaft_names = tuple(shaft[0].name)
    brake_names = tuple(brake[0].name)
    joint_names = list(joints[0].name)
    if HOOK_JOINT in joint_names:
        hook_i = joint_names.index(HOOK_JOINT)
        body_idx = [i for i in range(len(joint_names)) if i != hook_i]
    else:
        hook_i, body_idx = None, list(range(len(joint_names)))
    body_names = tuple(joint_names[i] for i in body_idx)

    def mat(msgs, attr, width):
        out = np.full((len(msgs), width), np.nan)
        for k, m in enumerate(msgs):
            values = list(getattr(m, attr))
            if len(values) == width:
                out[k] = values
        return out

    jpos = mat(joints, "position", len(joint_names))
    jvel = mat(joints, "velocity", len(joint_names))

    # metadata
    meta, meta_error = None, ""
    try:
        meta = RM.read_run_metadata(meta_records)
        warnings.extend(meta.warnings)
    except RM.RunMetadataError as exc:
        meta_error = str(exc)
    except Exception as exc:  # noqa: BLE001 - e.g. ConfigError text in the parameters
        meta_error = str(exc)
    if meta is not None and meta.origin_known:
        origin = int(meta.origin_ns)
    elif meta is not None:  # not recorded: the first sample is at the run's start_time_s
        origin = int(common[0]) - int(round(meta.start_time_s * 1e9))
        meta.origin_ns = origin
        warnings.append(f"no clock origin (origin_ns) recorded: model time t = "
                        f"{meta.start_time_s:g} s taken at the first sample's stamp")
    else:
        origin = int(common[0])
    time_s = (common - origin).astype(np.float64) * 1e-9
    if meta is not None and abs(time_s[0] - meta.start_time_s) > START_SLACK_S:
        warnings.append(f"the samples start at t = {time_s[0]:.9g} s of model time, not at the "
                        f"run's start t = {meta.start_time_s:g} s: the recorded clock origin "
                        f"(origin_ns = {origin}) does not match the stamps")

    status: list = []
    stop_msgs: list[int] = []
    if with_status:
        ch = by_topic.get(full(STATUS_TOPIC))
        if ch is not None:
            dec = decoder_of(ch)
            for _, data in raw.get(ch.id, []):
                try:
                    arr = dec(data)
                except Exception:  # noqa: BLE001
                    continue
                status.append((_stamp_ns(arr.header),
                               {st.name: {kv.key: kv.value for kv in st.values}
                                for st in arr.status}))
    ch = by_topic.get(full(STOP_TOPIC))
    if ch is not None:
        stop_msgs = [int(t) for t, _ in raw.get(ch.id, [])]
    actions: list[dict] = []
    ch = by_topic.get(full(ACTIONS_TOPIC))
    if ch is not None:
        dec = decoder_of(ch)
        for _, data in raw.get(ch.id, []):
            try:
                actions.append(json.loads(dec(data).data))
            except Exception as exc:  # noqa: BLE001 - a replay would differ: say so
                warnings.append(f"{ch.topic}: a message that is not an action record ({exc})")
        actions.sort(key=lambda a: float(a.get("t_s", 0.0)))

    stop_time = meta.stop_time_s if meta is not None else None
    if stop_time is None:
        for _, entries in reversed(status):
            for name, values in entries.items():
                if name.endswith(": mechanism") and values.get("stop_time_s"):
                    try:
                        stop_time = float(values["stop_time_s"])
                    except ValueError:
                        pass
                    break
            if stop_time is not None:
                break

    last_meta = {}
    for name, data in meta_records:
        last_meta[name] = data
    run = RecordedRun(
        path=path, namespace=namespace,
        channels={ch.topic: (schemas[ch.schema_id].name if ch.schema_id in schemas else "")
                  for ch in channels.values()},
        message_counts={ch.topic: len(raw.get(ch.id, [])) for ch in channels.values()},
        frames=frames, stamps_ns=common, time_s=time_s,
        shaft_names=shaft_names, shaft_torque_Nm=mat(shaft, "effort", len(shaft_names)),
        brake_names=brake_names, brake_torque_Nm=mat(brake, "effort", len(brake_names)),
        brake_angle_rad=mat(brake, "position", len(brake_names)),
        brake_speed_rad_s=mat(brake, "velocity", len(brake_names)),
        rope_force_N=np.array([m.wrench.force.z for m in rope], dtype=np.float64),
        girder_moment_Nm=np.array([m.wrench.torque.x for m in girder], dtype=np.float64),
        body_names=body_names, body_angle_rad=jpos[:, body_idx], body_speed_rad_s=jvel[:, body_idx],
        hook_position_m=jpos[:, hook_i] if hook_i is not None else np.full(len(common), np.nan),
        hook_velocity_m_s=jvel[:, hook_i] if hook_i is not None else np.full(len(common), np.nan),
        stop_time_s=stop_time, metadata=meta, metadata_error=meta_error, records=last_meta,
        status=status, stop_messages_ns=stop_msgs, actions=actions,
        truncated=truncated, dropped_samples=dropped,
        decoder=decoder_name, warnings=warnings, origin_ns=origin)
    if truncated:
        warnings.append(f"{path.name} is not finished (writer killed?): read "
                        f"{len(common)} samples up to where it ends")
    if salvaged is not None:
        lost = salvaged.lost(by_topic[shaft_topic].id)
        written = salvaged.expected.get(by_topic[shaft_topic].id, 0)
        run.damage = (f"damaged: {len(salvaged.bad_chunks)} of "
                      f"{salvaged.chunks} data chunks cannot be read (first at byte "
                      f"{salvaged.bad_chunks[0] if salvaged.bad_chunks else '?'}); "
                      f"{lost} of {written} telemetry samples are lost"
                      + (f" ({lost / written:.0%})" if written else "")
                      + f", {sum(salvaged.lost(i) for i in salvaged.expected)} messages in all")
    if dropped:
        warnings.append(f"{dropped} sample(s) not present on every telemetry topic were left out")
    return run
