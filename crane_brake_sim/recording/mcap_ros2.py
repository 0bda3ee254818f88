"""Write MCAP files the way rosbag2 (Jazzy, rosbag2_storage_mcap) writes them.

Two parts:

* :func:`message_definition` builds the ``ros2msg`` concatenated schema text that rosbag2's
  ``LocalMessageDefinitionSource`` produces, from the ``.msg`` files installed on this machine
  (found through the ament index when ``AMENT_PREFIX_PATH`` is set, else under
  ``<sys.prefix>/share/<pkg>/msg/``, where the PyPI ROS wheels put them).
* :class:`Ros2McapWriter`, a thin wrapper around the plain ``mcap`` package's writer that
  registers schemas and channels with the metadata rosbag2 writes (``offered_qos_profiles``,
  ``topic_type_hash``), keeps per-channel sequence numbers and pushes every completed chunk to
  the operating system at once, so that a file from a killed process is readable (by a linear
  scan) up to the last completed chunk.

This module does not import rclpy: :meth:`Ros2McapWriter.write` takes CDR bytes, as rosbag2's
storage does; a writer made with ``serialize=rclpy.serialization.serialize_message`` also
takes message objects and serializes them with it.

Departures from rosbag2, on purpose:

* A bare ``Header`` field type is taken as ``std_msgs/Header`` (the ROS 1 convention); rosbag2
  would look for ``<this package>/Header``. No ROS 2 .msg file in the common interfaces spells
  it that way, so for them the output is the same.
* ``wstring`` is treated as a primitive type; rosbag2's dependency regex does not list it and
  would fail to find a ``.msg`` for it (and then fall back to IDL).
* If a ``.msg`` file is missing this raises; rosbag2 falls back to ``ros2idl``.
"""

from __future__ import annotations

import functools
import io
import json
import os
import re
import sys
import threading
from pathlib import Path
from typing import Any, Dict, Iterable, List, Optional, Tuple, Union

from mcap.writer import CompressionType, Writer

__all__ = [
    "DefinitionNotFoundError",
    "Ros2McapWriter",
    "message_definition",
    "offered_qos_profiles_yaml",
    "type_description_hash",
]

#: The delimiter line rosbag2 puts before every nested definition.
SEPARATOR = "=" * 80

# Primitive types of the .msg format (rosidl_adapter.parser.PRIMITIVE_TYPES).
_PRIMITIVE_TYPES = frozenset({
    "bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16",
    "int32", "uint32", "int64", "uint64", "string", "wstring",
    # ROS 1 aliases that rosidl_adapter still accepts
    "duration", "time",
})

_ROS_NAME = r"[A-Za-z][A-Za-z0-9_]*"
_TYPE_NAME_RE = re.compile(rf"^{_ROS_NAME}(?:/{_ROS_NAME}){{0,2}}$")
_MAX_RECURSION_DEPTH = 50


class DefinitionNotFoundError(LookupError):
    """No .msg file could be found for a message type."""


# --------------------------------------------------------------------------- definitions


def _split_type(msg_type: str) -> Tuple[str, str, str]:
    """``pkg/Type`` or ``pkg/msg/Type`` -> (pkg, namespace, Type)."""
    parts = msg_type.split("/")
    if not _TYPE_NAME_RE.match(msg_type) or len(parts) not in (2, 3):
        raise ValueError(f"not a ROS message type name: {msg_type!r}")
    if len(parts) == 2:
        return parts[0], "msg", parts[1]
    return parts[0], parts[1], parts[2]


def _share_dirs(package: str) -> List[Path]:
    dirs: List[Path] = []
    if os.environ.get("AMENT_PREFIX_PATH"):
        try:
            from ament_index_python.packages import get_package_share_directory

            dirs.append(Path(get_package_share_directory(package)))
        except Exception:  # PackageNotFoundError, ImportError, bad index: use the fallback
            pass
    dirs.append(Path(sys.prefix) / "share" / package)
    return dirs


@functools.lru_cache(maxsize=None)
def _interface_file(package: str, namespace: str, name: str, suffix: str) -> Optional[Path]:
    for share in _share_dirs(package):
        candidate = share / namespace / f"{name}{suffix}"
        if candidate.is_file():
            return candidate
    return None


def _field_dependencies(text: str, package: str) -> List[str]:
    """Non-primitive field types of a .msg text, as rosbag2 names them, sorted, unique.

    rosbag2 collects them in a ``std::set<std::string>``, so the order is lexicographic, not
    the order of the fields.
    """
    deps = set()
    for lineno, raw in enumerate(text.splitlines(), 1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        token = line.split(None, 1)[0]
        # "pkg/Type[]", "T[3]", "T[<=5]", "string<=10", "string<=10[<=3]"
        base = token.split("[", 1)[0].split("<=", 1)[0].split("#", 1)[0]
        if base in _PRIMITIVE_TYPES:
            continue
        if not _TYPE_NAME_RE.match(base):
            raise ValueError(f"cannot parse field type {token!r} in line {lineno}: {raw!r}")
        if "/" not in base:
            base = "std_msgs/Header" if base == "Header" else f"{package}/{base}"
        deps.add(base)
    return sorted(deps)


@functools.lru_cache(maxsize=None)
def _load_spec(msg_type: str) -> Tuple[str, Tuple[str, ...]]:
    package, namespace, name = _split_type(msg_type)
    path = _interface_file(package, namespace, name, ".msg")
    if path is None:
        searched = ", ".join(str(d / namespace) for d in _share_dirs(package))
        raise DefinitionNotFoundError(f"no .msg for {msg_type!r} (searched {searched})")
    # newline="" keeps the file's bytes as they are, as rosbag2's ifstream read does
    with open(path, encoding="utf-8", newline="") as f:
        text = f.read()
    return text, tuple(_field_dependencies(text, package))


@functools.lru_cache(maxsize=None)
def message_definition(msg_type: str) -> str:
    """The ``ros2msg`` full definition of ``msg_type`` (e.g. ``"sensor_msgs/msg/JointState"``).

    The type's own .msg text, then for each nested type, depth first, each type once: a newline,
    a line of 80 ``=``, a line ``MSG: pkg/Type``, and that type's text. Nested types at one level
    come in lexicographic order of their names (rosbag2 keeps them in a ``std::set``). Names are
    spelled as the field spells them, with the package added to bare names.
    """
    seen = set()

    def append(type_name: str, depth: int) -> str:
        if depth <= 0:
            raise RecursionError(f"max recursion depth resolving definition of {msg_type}")
        text, deps = _load_spec(type_name)
        parts = [text]
        for dep in deps:
            if dep not in seen:
                seen.add(dep)
                parts.append(f"\n{SEPARATOR}\nMSG: {dep}\n")
                parts.append(append(dep, depth - 1))
        return "".join(parts)

    return append(msg_type, _MAX_RECURSION_DEPTH)


@functools.lru_cache(maxsize=None)
def type_description_hash(msg_type: str) -> str:
    """The ``RIHS01_...`` type hash from the installed ``<Type>.json``, or ``""`` if unknown."""
    try:
        package, namespace, name = _split_type(msg_type)
    except ValueError:
        return ""
    path = _interface_file(package, namespace, name, ".json")
    if path is None:
        return ""
    try:
        with open(path, encoding="utf-8") as f:
            hashes = json.load(f).get("type_hashes", [])
    except (OSError, ValueError):
        return ""
    full_name = f"{package}/{namespace}/{name}"
    for entry in hashes:
        if entry.get("type_name") == full_name:
            return str(entry.get("hash_string", ""))
    return ""


# --------------------------------------------------------------------------- QoS


# Values of rclpy's default publisher profile (QoSProfile(depth=10)): keep_last 10, reliable,
# volatile, unspecified durations, system-default liveliness.
_DEFAULT_QOS = {
    "history": "keep_last", "depth": 10, "reliability": "reliable", "durability": "volatile",
    "deadline": 0, "lifespan": 0, "liveliness": "system_default",
    "liveliness_lease_duration": 0, "avoid_ros_namespace_conventions": False,
}


def _policy_str(policy: Any) -> str:
    # rclpy enums are named like rmw's strings (rmw_qos_*_policy_to_str): KEEP_LAST ->
    # keep_last, BEST_EFFORT -> best_effort, TRANSIENT_LOCAL -> transient_local, UNKNOWN ->
    # unknown (rosbag2 writes "unknown" for it too).
    if isinstance(policy, str):
        return policy.lower()
    return str(policy.name).lower()


def _duration_ns(value: Any) -> int:
    if isinstance(value, int):
        return value
    return int(value.nanoseconds)


def _qos_fields(qos: Any) -> Dict[str, Any]:
    if qos is None:
        return dict(_DEFAULT_QOS)
    return {
        "history": _policy_str(qos.history),
        "depth": int(qos.depth),
        "reliability": _policy_str(qos.reliability),
        "durability": _policy_str(qos.durability),
        "deadline": _duration_ns(qos.deadline),
        "lifespan": _duration_ns(qos.lifespan),
        "liveliness": _policy_str(qos.liveliness),
        "liveliness_lease_duration": _duration_ns(qos.liveliness_lease_duration),
        "avoid_ros_namespace_conventions": bool(qos.avoid_ros_namespace_conventions),
    }


def offered_qos_profiles_yaml(qos: Any = None) -> str:
    """The ``offered_qos_profiles`` string rosbag2 Jazzy writes (metadata version 9).

    ``qos`` is an ``rclpy.qos.QoSProfile``, a sequence of them (one per publisher), or None for
    rclpy's default publisher profile. The text is laid out as yaml-cpp's ``YAML::Dump`` lays
    out rosbag2's node: policies as strings, durations as ``{sec, nsec}`` maps, no newline at
    the end. Durations are written as the profile has them; an unspecified duration is
    ``sec: 0, nsec: 0`` (a recording made by rosbag2 holds what the RMW reports instead, which
    for Fast DDS is the infinite duration ``9223372036 s 854775807 ns``).
    """
    if qos is None or not isinstance(qos, (list, tuple)):
        profiles: Iterable[Any] = [qos]
    else:
        profiles = qos
    out: List[str] = []
    for profile in profiles:
        f = _qos_fields(profile)
        lines = [
            f"- history: {f['history']}",
            f"  depth: {f['depth']}",
            f"  reliability: {f['reliability']}",
            f"  durability: {f['durability']}",
        ]
        for key in ("deadline", "lifespan"):
            sec, nsec = divmod(f[key], 1_000_000_000)
            lines += [f"  {key}:", f"    sec: {sec}", f"    nsec: {nsec}"]
        lines.append(f"  liveliness: {f['liveliness']}")
        sec, nsec = divmod(f["liveliness_lease_duration"], 1_000_000_000)
        lines += ["  liveliness_lease_duration:", f"    sec: {sec}", f"    nsec: {nsec}"]
        avoid = "true" if f["avoid_ros_namespace_conventions"] else "false"
        lines.append(f"  avoid_ros_namespace_conventions: {avoid}")
        out.extend(lines)
    return "\n".join(out) if out else "[]"


# --------------------------------------------------------------------------- writer


class _OsStream:
    """A write-only file whose every write goes straight to the OS (no Python buffer).

    The mcap Writer writes whole records (or a whole chunk plus its message indexes) per call,
    buffering messages in memory until a chunk is complete, so writing unbuffered costs a few
    system calls per chunk, and each completed chunk is in the kernel's hands as soon as the
    writer has produced it: a SIGKILL afterwards does not lose it. It is deliberately not an
    ``io.RawIOBase``, which the mcap Writer would wrap in a ``BufferedWriter``.
    """

    def __init__(self, path: Union[str, os.PathLike]):
        self._raw = io.FileIO(os.fspath(path), "wb")
        self._pos = 0

    def write(self, data: bytes) -> int:
        view = memoryview(data)
        while view:
            n = self._raw.write(view)
            if n is None:  # pragma: no cover - only for non-blocking files
                continue
            view = view[n:]
            self._pos += n
        return len(data)

    def tell(self) -> int:
        return self._pos

    def flush(self) -> None:  # nothing is buffered here
        pass

    def fsync(self) -> None:
        os.fsync(self._raw.fileno())

    def close(self) -> None:
        self._raw.close()

    @property
    def closed(self) -> bool:
        return self._raw.closed


def _library_string() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        own = version("crane_brake_sim")
    except PackageNotFoundError:
        own = None
    try:
        mcap_version = version("mcap")
    except PackageNotFoundError:
        mcap_version = "unknown"
    name = f"crane_brake_sim/{own}" if own else "crane_brake_sim"
    return f"{name} (mcap-python/{mcap_version})"


_COMPRESSION = {
    "zstd": CompressionType.ZSTD,
    "lz4": CompressionType.LZ4,
    "none": CompressionType.NONE,
    "": CompressionType.NONE,
}


@functools.lru_cache(maxsize=None)
def _ros_type_of_class(cls: type) -> Optional[str]:
    # Generated rclpy message classes live in modules like "sensor_msgs.msg._joint_state".
    parts = cls.__module__.split(".")
    if len(parts) >= 2 and parts[1] in ("msg", "srv", "action"):
        return f"{parts[0]}/{parts[1]}/{cls.__name__}"
    return None


class Ros2McapWriter:
    """Write a ROS 2 MCAP file that ``ros2 bag info/play`` and Foxglove accept.

    ``compression`` is ``"zstd"`` (default), ``"lz4"`` or ``"none"``. Messages are collected in
    chunks of about ``chunk_size`` bytes (uncompressed); a chunk is written and handed to the OS
    when it is full and whenever :meth:`flush` is called. ``fsync=True`` makes :meth:`flush`
    also ``fsync`` the file (survives power loss, costs a disk sync per call).

    ``serialize``: a function from a message object to its CDR bytes (for example
    ``rclpy.serialization.serialize_message``), for :meth:`write` of message objects; without
    it :meth:`write` takes bytes only.

    The methods take a lock, so messages may be written from one thread while another calls
    :meth:`flush`.
    """

    def __init__(
        self,
        path: Union[str, os.PathLike],
        chunk_size: int = 256 * 1024,
        compression: Optional[str] = "zstd",
        *,
        fsync: bool = False,
        serialize: Optional[Any] = None,
    ):
        key = (compression or "none").lower()
        if key not in _COMPRESSION:
            raise ValueError(f"compression must be 'zstd', 'lz4' or 'none', not {compression!r}")
        if chunk_size <= 0:
            raise ValueError("chunk_size must be positive")
        self.path = Path(path)
        self._lock = threading.RLock()
        self._fsync = fsync
        self._serialize = serialize
        self._stream = _OsStream(path)
        try:
            self._writer = Writer(
                self._stream, chunk_size=chunk_size, compression=_COMPRESSION[key])
            self._writer.start(profile="ros2", library=_library_string())
        except BaseException:
            self._stream.close()
            raise
        self._schemas: Dict[str, int] = {}
        self._channels: Dict[str, Tuple[int, str]] = {}  # topic -> (channel id, msg type)
        self._sequence: Dict[int, int] = {}
        self._message_count = 0
        self._closed = False

    # ------------------------------------------------------------------ registration
    def add_topic(self, topic: str, msg_type: str, qos: Any = None) -> int:
        """Register ``topic`` of ``msg_type`` (``pkg/msg/Type``); returns the channel id.

        ``qos`` is the publisher's ``rclpy.qos.QoSProfile`` (or a list of them), written as
        ``offered_qos_profiles`` channel metadata; None means rclpy's default profile.
        Registering a topic again with the same type returns the existing channel.
        """
        package, namespace, name = _split_type(msg_type)
        msg_type = f"{package}/{namespace}/{name}"
        with self._lock:
            self._check_open()
            if topic in self._channels:
                channel_id, known_type = self._channels[topic]
                if known_type != msg_type:
                    raise ValueError(
                        f"topic {topic!r} already registered with type {known_type}")
                return channel_id
            schema_id = self._schemas.get(msg_type)
            if schema_id is None:
                data = message_definition(msg_type).encode("utf-8")
                schema_id = self._writer.register_schema(
                    name=msg_type, encoding="ros2msg", data=data)
                self._schemas[msg_type] = schema_id
            metadata = {
                "offered_qos_profiles": offered_qos_profiles_yaml(qos),
                "topic_type_hash": type_description_hash(msg_type),
            }
            channel_id = self._writer.register_channel(
                topic=topic, message_encoding="cdr", schema_id=schema_id, metadata=metadata)
            self._channels[topic] = (channel_id, msg_type)
            self._sequence[channel_id] = 0
            return channel_id

    # ------------------------------------------------------------------ data
    def write(self, topic: str, msg: Any, log_time_ns: int, publish_time_ns: int) -> None:
        """Add one message: CDR bytes already serialized, or (with ``serialize``) a message
        object.

        ``log_time_ns`` is the receive time, ``publish_time_ns`` the send time (nanoseconds).
        """
        if isinstance(msg, (bytes, bytearray, memoryview)):
            data = bytes(msg)
            msg_class = None
        else:
            msg_class = type(msg)
            if self._serialize is None:
                raise TypeError(f"topic {topic!r}: {msg_class.__name__} is not CDR bytes; "
                                "give the writer serialize= (e.g. rclpy.serialization."
                                "serialize_message) to write message objects")
            data = self._serialize(msg)
        with self._lock:
            self._check_open()
            try:
                channel_id, msg_type = self._channels[topic]
            except KeyError:
                raise KeyError(f"topic {topic!r} was not added with add_topic()") from None
            if msg_class is not None:
                actual = _ros_type_of_class(msg_class)
                if actual is not None and actual != msg_type:
                    raise TypeError(f"topic {topic!r} carries {msg_type}, got {actual}")
            self._sequence[channel_id] += 1
            self._writer.add_message(
                channel_id=channel_id,
                log_time=int(log_time_ns),
                data=data,
                publish_time=int(publish_time_ns),
                sequence=self._sequence[channel_id],
            )
            self._message_count += 1

    def add_metadata(self, name: str, data: Dict[str, str]) -> None:
        """Write an MCAP Metadata record (string keys and values)."""
        clean = {str(k): str(v) for k, v in data.items()}
        with self._lock:
            self._check_open()
            self._writer.add_metadata(name=name, data=clean)

    def flush(self) -> None:
        """Write the chunk in progress (if it holds messages) and hand everything to the OS."""
        with self._lock:
            if self._closed:
                return
            writer_flush = getattr(self._writer, "flush", None)
            if writer_flush is not None:
                writer_flush()
            else:  # pragma: no cover - mcap releases without Writer.flush()
                self._writer._Writer__finalize_chunk()  # type: ignore[attr-defined]
            if self._fsync:
                self._stream.fsync()

    def size_estimate(self) -> int:
        """Bytes in the file so far plus those buffered for it (the chunk in progress,
        uncompressed: an upper bound of what it adds)."""
        pending = 0
        for name in ("_Writer__chunk_builder", "_Writer__record_builder"):
            builder = getattr(self._writer, name, None)
            pending += int(getattr(builder, "count", 0) or 0)
        return self._stream.tell() + pending

    # ------------------------------------------------------------------ lifetime
    @property
    def message_count(self) -> int:
        return self._message_count

    @property
    def closed(self) -> bool:
        return self._closed

    def close(self) -> None:
        """Finish the file (last chunk, summary with Statistics, indexes, footer). Idempotent."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            try:
                self._writer.finish()
                if self._fsync:
                    self._stream.fsync()
            finally:
                self._stream.close()

    def _check_open(self) -> None:
        if self._closed:
            raise ValueError(f"MCAP writer for {self.path} is closed")

    def __enter__(self) -> "Ros2McapWriter":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close()

    def __repr__(self) -> str:
        state = "closed" if self._closed else "open"
        return f"<Ros2McapWriter {str(self.path)!r} {state}, {self._message_count} messages>"
