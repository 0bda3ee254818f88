"""What ``brake_sim_node`` publishes, as plain data: no ROS import.

Topic names and types, frame ids, the QoS the node offers, the stamp rule and the contents of
the ``status`` message. :mod:`crane_brake_sim.ros.messages` builds its rclpy messages from these
definitions, and :mod:`crane_brake_sim.recording.cdr` encodes the same messages to CDR
without rclpy, so ``crane-brake-sim simulate --out`` writes the node's topics to MCAP on a
machine without ROS and with the node's bytes.

The QoS values mirror :mod:`crane_brake_sim.ros.topics` (rclpy ``QoSProfile`` objects, which
need rclpy); ``test/test_recording_cdr.py`` checks that the two give the same
``offered_qos_profiles`` text.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping

from crane_brake_sim.model.telemetry import BRAKE_STATE_NAMES, PHASE_NAMES

NODE_NAME = "brake_sim_node"
#: The node's default namespace: topics are ``/crane/shaft_torques`` etc.
DEFAULT_NAMESPACE = "crane"

FRAME_DRIVETRAIN = "hoist_drivetrain"
FRAME_HOOK = "hook"
FRAME_GIRDER = "girder_section_o4"

HOOK_JOINT = "hook"

#: The high-rate telemetry topics (one message per sample), in publishing order.
SAMPLE_TOPICS = ("shaft_torques", "brake_torques", "rope_force", "joint_states", "girder_moment")
#: What the safety controller's sensors read (crane_brake_sim.sensors), one message per sample,
#: published after the sample topics.
SENSOR_TOPICS = ("sensors/motor_encoder", "sensors/drum_encoder", "sensors/load_cell",
                 "sensors/hook_position")
TELEMETRY_TOPICS = SAMPLE_TOPICS + SENSOR_TOPICS
FRAME_LOAD_CELL = "load_cell"
#: joint names of the encoder topics (the bodies they sit on) and of the hook position
MOTOR_ENCODER_JOINT, DRUM_ENCODER_JOINT = "J2", "J5"
STATUS_TOPIC = "status"
EMERGENCY_STOP_TOPIC = "emergency_stop"
EMERGENCY_STOP_TYPE = "std_msgs/msg/Bool"
#: what a controller commands besides the stop (subscriptions): one release output per brake
#: (std_msgs/Bool: false drops the brake, true lifts it) and the drive's speed set-point
#: (std_msgs/Float64, motor rpm, signed)
BRAKE_RELEASE_TOPIC = "brakes/{brake}/release"
BRAKE_RELEASE_TYPE = "std_msgs/msg/Bool"
SPEED_COMMAND_TOPIC = "motor/speed_command"
SPEED_COMMAND_TYPE = "std_msgs/msg/Float64"
#: brake-failure takeover (std_msgs/Bool, true): the drive enabled again after a stop
#: (model/actions.py DriveTakeover); false is refused (only a stop switches the drive off)
DRIVE_TAKEOVER_TOPIC = "motor/drive_takeover"
DRIVE_TAKEOVER_TYPE = "std_msgs/msg/Bool"
#: every action that acted on the run (brake release, brake or sensor fault, speed command),
#: as JSON in a std_msgs/String, stamped at the instant it acted: what ``simulate --from``
#: applies again
APPLIED_ACTIONS_TOPIC = "applied_actions"
APPLIED_ACTIONS_TYPE = "std_msgs/msg/String"

#: relative topic name -> message type name as written to MCAP
TOPIC_TYPES: dict[str, str] = {
    "shaft_torques": "sensor_msgs/msg/JointState",
    "brake_torques": "sensor_msgs/msg/JointState",
    "rope_force": "geometry_msgs/msg/WrenchStamped",
    "joint_states": "sensor_msgs/msg/JointState",
    "girder_moment": "geometry_msgs/msg/WrenchStamped",
    "sensors/motor_encoder": "sensor_msgs/msg/JointState",
    "sensors/drum_encoder": "sensor_msgs/msg/JointState",
    "sensors/load_cell": "geometry_msgs/msg/WrenchStamped",
    "sensors/hook_position": "sensor_msgs/msg/JointState",
    STATUS_TOPIC: "diagnostic_msgs/msg/DiagnosticArray",
    APPLIED_ACTIONS_TOPIC: APPLIED_ACTIONS_TYPE,
}

# DiagnosticStatus levels
LEVEL_OK, LEVEL_WARN, LEVEL_ERROR, LEVEL_STALE = 0, 1, 2, 3


# --------------------------------------------------------------------------- QoS

@dataclass(frozen=True)
class QosValues:
    """A QoS profile as plain values, with the attribute names of ``rclpy.qos.QoSProfile``
    (what :func:`crane_brake_sim.recording.mcap_ros2.offered_qos_profiles_yaml` reads).
    Durations are nanoseconds; 0 = unspecified, as in rclpy's default profile."""

    depth: int
    history: str = "keep_last"
    reliability: str = "reliable"
    durability: str = "volatile"
    deadline: int = 0
    lifespan: int = 0
    liveliness: str = "system_default"
    liveliness_lease_duration: int = 0
    avoid_ros_namespace_conventions: bool = False


#: reliable, keep the last 100 (0.1 s at 1 kHz) for slow readers
TELEMETRY_QOS = QosValues(depth=100)
STATUS_QOS = QosValues(depth=10)
#: the emergency stop must not be lost: reliable, keep 10 (the other commands alike)
STOP_QOS = QosValues(depth=10)
COMMAND_QOS = STOP_QOS
ACTIONS_QOS = QosValues(depth=100)


def qos_values() -> dict[str, QosValues]:
    """{relative topic: QosValues} of every topic of the node (publishers and the stop)."""
    out = {topic: TELEMETRY_QOS for topic in TELEMETRY_TOPICS}
    out[STATUS_TOPIC] = STATUS_QOS
    out[EMERGENCY_STOP_TOPIC] = STOP_QOS
    out[APPLIED_ACTIONS_TOPIC] = ACTIONS_QOS
    return out


def brake_release_topic(brake: str) -> str:
    return BRAKE_RELEASE_TOPIC.format(brake=brake)


def topic_name(relative: str, namespace: str = DEFAULT_NAMESPACE) -> str:
    """Full name of a topic of the node: ``/crane/shaft_torques``."""
    ns = namespace.strip("/")
    return f"/{ns}/{relative}" if ns else f"/{relative}"


# --------------------------------------------------------------------------- time

def sample_stamp_ns(origin_ns: int, time_s: float) -> int:
    """Node-clock nanoseconds of the simulated instant ``time_s`` of a run whose model time 0
    is the node-clock instant ``origin_ns``: the one stamp rule of node, CLI and reader."""
    return int(origin_ns) + int(round(float(time_s) * 1e9))


def split_stamp(ns: int) -> tuple[int, int]:
    """(sec, nanosec) of ``builtin_interfaces/Time`` for an integer nanosecond count."""
    return divmod(int(ns), 1_000_000_000)


# --------------------------------------------------------------------------- status

def format_value(value: Any) -> str:
    """A value as the status message (and the node's summary record) writes it: 6 digits."""
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        return f"{value:.6g}"
    if hasattr(value, "item") and not isinstance(value, (str, bytes)):  # numpy scalar
        return format_value(value.item())
    return str(value)


@dataclass(frozen=True)
class StatusEntry:
    """One ``diagnostic_msgs/DiagnosticStatus`` as plain data (values already formatted)."""

    level: int
    name: str
    message: str
    hardware_id: str
    values: tuple[tuple[str, str], ...]


def _per(summary: Mapping[str, Any], key: str, name: str) -> Any:
    table = summary.get(key)
    if isinstance(table, Mapping):
        return table.get(name)
    return None


def status_entries(tel, k: int, *, summary: Mapping[str, Any] | None = None,
                   runtime: Mapping[str, Any] | None = None, node_name: str = NODE_NAME,
                   hardware_id: str = "crane") -> list[StatusEntry]:
    """The entries of the ``status`` DiagnosticArray for sample ``k`` of Telemetry ``tel``.

    ``<node>: mechanism`` (phase, model time, braking time and distance, peaks so far: the
    :class:`~crane_brake_sim.model.summary.SummaryAccumulator` dict ``summary``), one
    ``<node>: brake <name>`` per brake (state, torque, capacity, drum speed, friction work) and,
    if ``runtime`` is given (the node's real-time figures and MCAP file, any keys), ``<node>:
    real-time``. ``runtime["level"]`` (an int 0..3), if present, sets that entry's level and
    ``runtime["message"]`` its message.
    """
    summary = summary or {}
    phase = PHASE_NAMES.get(int(tel.phase[k]), str(int(tel.phase[k])))
    stop = tel.stop_time_s
    values = [
        ("phase", phase),
        ("time_s", float(tel.time_s[k])),
        ("stop_time_s", stop),
        ("motor_speed_rpm", float(tel.motor_speed_rpm[k])),
        ("hook_position_m", float(tel.hook_position_m[k])),
        ("hook_velocity_m_s", float(tel.hook_velocity_m_s[k])),
        ("rope_length_m", float(tel.rope_length_m[k])),
        ("rope_force_N", float(tel.rope_force_N[k])),
        ("relative_rope_force", float(tel.relative_rope_force[k])),
        ("girder_moment_Nm", float(tel.girder_moment_Nm[k])),
    ]
    for j, name in enumerate(tel.shaft_names):
        values.append((f"shaft_torque_Nm.{name}", float(tel.shaft_torque_Nm[k, j])))
    for key, value in summary.items():
        if isinstance(value, Mapping):
            values.extend((f"{key}.{sub}", v) for sub, v in value.items())
        else:
            values.append((key, value))
    entries = [StatusEntry(
        LEVEL_OK, f"{node_name}: mechanism",
        phase if stop is None else f"{phase} (stop at t = {stop:.4f} s)", hardware_id,
        tuple((key, format_value(v)) for key, v in values))]

    for j, name in enumerate(tel.brake_names):
        code = int(tel.brake_state[k, j])
        state = BRAKE_STATE_NAMES.get(code, str(code))
        brake_values = (
            ("state", state),
            ("torque_Nm", float(tel.brake_torque_Nm[k, j])),
            ("capacity_Nm", float(tel.brake_capacity_Nm[k, j])),
            ("drum_speed_rad_s", float(tel.brake_speed_rad_s[k, j])),
            ("friction_power_W", float(tel.friction_power_W[k, j])),
            ("friction_work_J", float(tel.friction_work_J[k, j])),
            ("stick_slip_transitions", _per(summary, "stick_slip_transitions", name)),
        )
        entries.append(StatusEntry(
            LEVEL_WARN if state == "failed" else LEVEL_OK, f"{node_name}: brake {name}", state,
            hardware_id, tuple((key, format_value(v)) for key, v in brake_values)))

    if runtime is not None:
        runtime = dict(runtime)
        level = max(LEVEL_OK, min(int(runtime.pop("level", LEVEL_OK)), LEVEL_STALE))
        message = str(runtime.pop("message", ""))
        entries.append(StatusEntry(
            level, f"{node_name}: real-time", message, hardware_id,
            tuple((key, format_value(v)) for key, v in runtime.items())))
    return entries
