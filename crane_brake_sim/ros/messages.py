"""Telemetry sample -> ROS messages of the node's topics.

Pure functions, independent of the node: sample ``k`` of a
:class:`~crane_brake_sim.model.telemetry.Telemetry` block plus a stamp (nanoseconds of the
node clock at the simulated instant) give the message of each topic. The node publishes them;
the CLI uses the same functions to write the same topics to MCAP.

Topics (names relative to the node's namespace, ``/crane`` by default):

=================  ===================================  =========================================
topic              type                                 content
=================  ===================================  =========================================
``shaft_torques``  sensor_msgs/msg/JointState           ts2..ts5, effort = shaft torque, N m
                                                        (high-speed side)
``brake_torques``  sensor_msgs/msg/JointState           one entry per brake: position = drum
                                                        angle rad, velocity = drum speed rad/s,
                                                        effort = braking torque N m (high-speed)
``rope_force``     geometry_msgs/msg/WrenchStamped      force.z = total rope tension T, N
``joint_states``   sensor_msgs/msg/JointState           J2..J6 (angle rad, speed rad/s, each on
                                                        its own shaft) and ``hook`` (position m,
                                                        speed m/s, + up)
``girder_moment``  geometry_msgs/msg/WrenchStamped      torque.x = bending moment of one girder
                                                        at the section under wheel O4, N m
``status``         diagnostic_msgs/msg/DiagnosticArray  phase, brakes, summary, real-time, MCAP
=================  ===================================  =========================================

Frame ids: the drivetrain topics use ``hoist_drivetrain``; the rope force is the tension
acting on the hook block, in frame ``hook`` (z up); the girder moment is in
``girder_section_o4`` (x along the girder's bending axis).
"""
from __future__ import annotations

from typing import Any, Iterable, Mapping

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import WrenchStamped
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from crane_brake_sim.model.telemetry import Telemetry
# The names, frames, stamp rule and status contents are plain data shared with the ROS-free
# CDR encoder of the CLI (crane_brake_sim.recording.cdr); re-exported here for the node.
from crane_brake_sim.recording.node_interface import (  # noqa: F401
    APPLIED_ACTIONS_TOPIC, BRAKE_RELEASE_TYPE, SPEED_COMMAND_TOPIC, SPEED_COMMAND_TYPE,
    DRIVE_TAKEOVER_TOPIC, DRIVE_TAKEOVER_TYPE,
    brake_release_topic, EMERGENCY_STOP_TOPIC, EMERGENCY_STOP_TYPE, FRAME_DRIVETRAIN, FRAME_GIRDER, FRAME_HOOK,
    FRAME_LOAD_CELL, HOOK_JOINT, NODE_NAME, SAMPLE_TOPICS, SENSOR_TOPICS, STATUS_TOPIC,
    TELEMETRY_TOPICS, TOPIC_TYPES, format_value as _fmt, sample_stamp_ns, split_stamp,
    status_entries)

# relative topic name -> (message class, type name as written to MCAP)
TOPICS: dict[str, tuple[type, str]] = {
    "shaft_torques": (JointState, TOPIC_TYPES["shaft_torques"]),
    "brake_torques": (JointState, TOPIC_TYPES["brake_torques"]),
    "rope_force": (WrenchStamped, TOPIC_TYPES["rope_force"]),
    "joint_states": (JointState, TOPIC_TYPES["joint_states"]),
    "girder_moment": (WrenchStamped, TOPIC_TYPES["girder_moment"]),
    **{topic: (WrenchStamped if TOPIC_TYPES[topic].endswith("WrenchStamped") else JointState,
               TOPIC_TYPES[topic]) for topic in SENSOR_TOPICS},
    "status": (DiagnosticArray, TOPIC_TYPES["status"]),
    APPLIED_ACTIONS_TOPIC: (String, TOPIC_TYPES[APPLIED_ACTIONS_TOPIC]),
}


# --------------------------------------------------------------------------- time

def stamp(ns: int) -> Time:
    """builtin_interfaces/Time of an integer nanosecond count."""
    sec, nanosec = split_stamp(ns)
    return Time(sec=sec, nanosec=nanosec)


def stamp_ns(t: Time) -> int:
    return int(t.sec) * 1_000_000_000 + int(t.nanosec)


def _stamp_of(value: int | Time) -> Time:
    return value if isinstance(value, Time) else stamp(value)


# --------------------------------------------------------------------------- sample topics

def _stamped(cls, stamp_: int | Time, frame_id: str):
    """An empty message of a stamped type with its header filled in."""
    msg = cls()
    msg.header.stamp = _stamp_of(stamp_)
    msg.header.frame_id = frame_id
    return msg


def shaft_torques(tel: Telemetry, k: int, stamp_: int | Time) -> JointState:
    msg = _stamped(JointState, stamp_, FRAME_DRIVETRAIN)
    msg.name = list(tel.shaft_names)
    msg.effort = tel.shaft_torque_Nm[k].tolist()
    return msg


def brake_torques(tel: Telemetry, k: int, stamp_: int | Time) -> JointState:
    msg = _stamped(JointState, stamp_, FRAME_DRIVETRAIN)
    msg.name = list(tel.brake_names)
    msg.position = tel.brake_angle_rad[k].tolist()
    msg.velocity = tel.brake_speed_rad_s[k].tolist()
    msg.effort = tel.brake_torque_Nm[k].tolist()
    return msg


def rope_force(tel: Telemetry, k: int, stamp_: int | Time) -> WrenchStamped:
    msg = _stamped(WrenchStamped, stamp_, FRAME_HOOK)
    msg.wrench.force.z = float(tel.rope_force_N[k])
    return msg


def joint_states(tel: Telemetry, k: int, stamp_: int | Time) -> JointState:
    msg = _stamped(JointState, stamp_, FRAME_DRIVETRAIN)
    msg.name = [*tel.body_names, HOOK_JOINT]
    msg.position = [*tel.body_angle_rad[k].tolist(), float(tel.hook_position_m[k])]
    msg.velocity = [*tel.body_speed_rad_s[k].tolist(), float(tel.hook_velocity_m_s[k])]
    return msg


def girder_moment(tel: Telemetry, k: int, stamp_: int | Time) -> WrenchStamped:
    msg = _stamped(WrenchStamped, stamp_, FRAME_GIRDER)
    msg.wrench.torque.x = float(tel.girder_moment_Nm[k])
    return msg


_BUILDERS = {
    "shaft_torques": shaft_torques,
    "brake_torques": brake_torques,
    "rope_force": rope_force,
    "joint_states": joint_states,
    "girder_moment": girder_moment,
}


def sample_messages(tel: Telemetry, k: int, stamp_: int | Time) -> dict[str, Any]:
    """All high-rate topics of sample ``k``: {relative topic name: message}."""
    st = _stamp_of(stamp_)
    return {topic: _BUILDERS[topic](tel, k, st) for topic in SAMPLE_TOPICS}


# --------------------------------------------------------------------------- status

def status(tel: Telemetry, k: int, stamp_: int | Time, *,
           summary: Mapping[str, Any] | None = None,
           runtime: Mapping[str, Any] | None = None,
           node_name: str = NODE_NAME,
           hardware_id: str = "crane") -> DiagnosticArray:
    """DiagnosticArray for sample ``k``: the entries of
    :func:`crane_brake_sim.recording.node_interface.status_entries` (same arguments)."""
    arr = DiagnosticArray()
    arr.header.stamp = _stamp_of(stamp_)
    for entry in status_entries(tel, k, summary=summary, runtime=runtime, node_name=node_name,
                                hardware_id=hardware_id):
        st = DiagnosticStatus(level=bytes([entry.level]), name=entry.name,
                              message=entry.message, hardware_id=entry.hardware_id)
        st.values = [KeyValue(key=key, value=value) for key, value in entry.values]
        arr.status.append(st)
    return arr


def status_values(arr: DiagnosticArray) -> dict[str, dict[str, str]]:
    """{status name: {key: value}} of a DiagnosticArray (for readers and tests)."""
    return {st.name: {kv.key: kv.value for kv in st.values} for st in arr.status}


def iter_sample_messages(tel: Telemetry, origin_ns: int,
                         indices: Iterable[int] | None = None):
    """Yield ``(k, stamp_ns, {topic: message})`` for the samples of a block (CLI helper)."""
    for k in (range(len(tel)) if indices is None else indices):
        ns = sample_stamp_ns(origin_ns, float(tel.time_s[k]))
        yield k, ns, sample_messages(tel, k, ns)


def sensor_messages(m, k: int, stamp_: int | Time) -> dict[str, Any]:
    """The sensor topics of sample ``k`` of a :class:`~crane_brake_sim.sensors.Measurements`
    block (what :class:`~crane_brake_sim.recording.cdr.SensorEncoder` encodes)."""
    from crane_brake_sim.recording.node_interface import DRUM_ENCODER_JOINT, MOTOR_ENCODER_JOINT

    st = _stamp_of(stamp_)
    motor = _stamped(JointState, st, FRAME_DRIVETRAIN)
    motor.name, motor.position = [MOTOR_ENCODER_JOINT], [float(m.motor_angle_rad[k])]
    motor.velocity = [float(m.motor_speed_rad_s[k])]
    drum = _stamped(JointState, st, FRAME_DRIVETRAIN)
    drum.name, drum.position = [DRUM_ENCODER_JOINT], [float(m.drum_angle_rad[k])]
    drum.velocity = [float(m.drum_speed_rad_s[k])]
    load = _stamped(WrenchStamped, st, FRAME_LOAD_CELL)
    load.wrench.force.z = float(m.load_cell_N[k])
    hook = _stamped(JointState, st, FRAME_HOOK)
    hook.name, hook.position = [HOOK_JOINT], [float(m.hook_position_m[k])]
    return dict(zip(SENSOR_TOPICS, (motor, drum, load, hook)))
