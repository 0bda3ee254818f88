"""Where ``brake_sim_node``'s topics live and how they are offered: namespace and QoS profiles.

One definition for the node (its publishers and the emergency-stop subscription) and for
``crane-brake-sim simulate --out`` (:mod:`crane_brake_sim.cli.export`, which writes the same
topics with the same ``offered_qos_profiles`` channel metadata to MCAP). The topic names and
types are in :mod:`crane_brake_sim.ros.messages`.

This module imports ``rclpy.qos``; the CLI imports it only when it writes MCAP.
"""
from __future__ import annotations

from pathlib import Path

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from crane_brake_sim.ros import messages as M

#: The node's default namespace: topics are ``/crane/shaft_torques`` etc.
DEFAULT_NAMESPACE = "crane"



def _reliable(depth: int | None) -> QoSProfile:
    """Reliable, volatile; KEEP_LAST ``depth``, or KEEP_ALL for None."""
    if depth is None:
        return QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.VOLATILE)
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)


#: QoS of the telemetry topics: reliable, keep the last 100 (0.1 s at 1 kHz) for slow readers.
TELEMETRY_QOS = _reliable(100)
STATUS_QOS = _reliable(10)
#: sim and lockstep: no sample may be lost, so the writer keeps every sample until each reliable
#: reader has acknowledged it (a slow reader delays the simulation instead of losing samples).
LOSSLESS_TELEMETRY_QOS = _reliable(None)
#: ``/clock`` (global name, rosgraph_msgs/msg/Clock) in sim and lockstep: the latest only;
#: reliable, so that reliable and best-effort readers (rclpy's time source) both match.
CLOCK_TOPIC = "/clock"
CLOCK_QOS = _reliable(1)
#: Services: room for many concurrent callers (the default queue of 10 dropped requests).
SERVICE_QOS = _reliable(1000)
#: The emergency stop must not be lost: reliable, keep 10 (brake and drive commands alike).
STOP_QOS = _reliable(10)
COMMAND_QOS = STOP_QOS
#: ``applied_actions``: reliable, keep 100.
ACTIONS_QOS = _reliable(100)


def telemetry_qos(clock_mode: str, history_depth: int = 100) -> QoSProfile:
    """The telemetry QoS: lossless (KEEP_ALL) in sim and lockstep; on the wall clock KEEP_LAST
    ``history_depth`` (0: KEEP_ALL)."""
    if clock_mode != "wall" or history_depth == 0:
        return LOSSLESS_TELEMETRY_QOS
    return TELEMETRY_QOS if history_depth == TELEMETRY_QOS.depth else _reliable(history_depth)


def topic_name(relative: str, namespace: str = DEFAULT_NAMESPACE) -> str:
    """Full name of a topic of the node: ``/crane/shaft_torques``."""
    ns = namespace.strip("/")
    return f"/{ns}/{relative}" if ns else f"/{relative}"


def qos_profiles() -> dict[str, QoSProfile]:
    """{relative topic: QoSProfile} of every topic of the node (publishers and the stop)."""
    out = {topic: TELEMETRY_QOS for topic in M.TELEMETRY_TOPICS}
    out[M.STATUS_TOPIC] = STATUS_QOS
    out[M.EMERGENCY_STOP_TOPIC] = STOP_QOS
    out[M.APPLIED_ACTIONS_TOPIC] = ACTIONS_QOS
    return out


#: Fast DDS profile with short heartbeats (see the file): an acknowledged command costs
#: milliseconds instead of the default heartbeat period of 3 s.
FAST_ACK_PROFILE = Path(__file__).with_name("fastdds_fast_ack.xml")
#: the variables Fast DDS 2.x (Jazzy) and 3.x read the default profiles file from
PROFILE_ENV_VARS = ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE")


def use_fast_ack_profile(environ=None) -> str:
    """Point this process (and the processes it starts with ``environ``) at
    :data:`FAST_ACK_PROFILE`, unless a profiles file is set already; the file in use.

    Fast DDS reads the file when the process creates its first participant: call this before
    ``rclpy.init``."""
    import os

    env = os.environ if environ is None else environ
    current = next((env[v] for v in PROFILE_ENV_VARS if env.get(v)), "")
    if current:
        return current
    for var in PROFILE_ENV_VARS:
        env[var] = str(FAST_ACK_PROFILE)
    return str(FAST_ACK_PROFILE)
