"""``brake_sim_node --help``: what the node takes and offers, printed without starting it."""
from __future__ import annotations

from typing import Any, Mapping

from crane_brake_sim.model.parameters import SCHEMA, default_config_file

TOPICS = """\
Topics (relative to the namespace, /crane by default):
  published  shaft_torques, brake_torques, joint_states  sensor_msgs/msg/JointState
             rope_force, girder_moment                   geometry_msgs/msg/WrenchStamped
             sensors/motor_encoder, sensors/drum_encoder,
             sensors/hook_position                       sensor_msgs/msg/JointState
             sensors/load_cell                           geometry_msgs/msg/WrenchStamped
             status                                      diagnostic_msgs/msg/DiagnosticArray
             applied_actions (JSON of every command and
             fault that acted on the run)                std_msgs/msg/String
             /clock (sim, lockstep only; global)         rosgraph_msgs/msg/Clock
  subscribed emergency_stop                              std_msgs/msg/Bool (data: true stops)
             brakes/<brake>/release                      std_msgs/msg/Bool (false drops the
                                                         brake, true lifts it)
             motor/speed_command                         std_msgs/msg/Float64 (motor rpm, signed)
Services:
  trigger_emergency_stop, reset                          std_srvs/srv/Trigger
  step (lockstep: advance by lockstep_step_s)            std_srvs/srv/Trigger
  pause (sim: true pauses, false resumes)                std_srvs/srv/SetBool
Foxglove (foxglove.enabled:=true): a Foxglove WebSocket server on ws://127.0.0.1:8765 with
  every published topic, the stop and the brake releases from Foxglove (docs/foxglove.md)
"""


def usage_text(node_parameters: Mapping[str, tuple[Any, Any]]) -> str:
    """The text of ``brake_sim_node --help``; ``node_parameters``: {name: (default,
    ParameterDescriptor)} of the node's own parameters (ros/node.py NODE_PARAMETERS)."""
    lines = ["usage: brake_sim_node [--help] [--ros-args -p NAME:=VALUE ... "
             "-r __ns:=/NAMESPACE]",
             "",
             "Real-time emergency-braking simulation of an overhead crane hoist "
             "(Niu & Ouyang 2020).",
             "",
             TOPICS,
             "Node parameters:"]
    for name, (default, d) in node_parameters.items():
        ro = " (read-only)" if d.read_only else ""
        lines.append(f"  {name} = {default!r}{ro}: {d.description}")
    lines.append("")
    lines.append(f"Configuration parameters (every key of {default_config_file().name}; "
                 "units and ranges: docs/configuration.md):")
    for key, f in SCHEMA.items():
        lines.append(f"  {key}: {f.description} ({'live' if f.live else 'at next reset'})")
    lines += ["", "Runs are recorded to record_dir (default crane_brake_sim_runs/ in the "
              "working directory), one MCAP file per run:",
              "  <record_dir>/brake_sim_node_<date>-<time>_<pid>_runNNN.mcap"]
    return "\n".join(lines)
