"""Channel and service schemas for Foxglove, as the node's MCAP files carry them.

A channel's schema is the ``ros2msg`` full definition that
:func:`~crane_brake_sim.recording.mcap_ros2.message_definition` writes to MCAP (rosbag2's
concatenated text), named ``pkg/msg/Type``; its messages are CDR. A service's request and
response schemas are the two halves of the installed ``.srv`` file, named
``pkg/srv/Type_Request`` and ``pkg/srv/Type_Response`` (as foxglove_bridge names them).
No ROS and no foxglove import here.
"""
from __future__ import annotations

import functools
from dataclasses import dataclass

from crane_brake_sim.recording import mcap_ros2

SCHEMA_ENCODING = "ros2msg"
MESSAGE_ENCODING = "cdr"


@dataclass(frozen=True)
class ChannelSpec:
    topic: str          # full ROS topic name, e.g. /crane/shaft_torques
    schema_name: str    # pkg/msg/Type
    definition: str     # ros2msg full definition


def channel_specs(topics) -> list[ChannelSpec]:
    """One spec per (full topic name, type name, ...) of the node's recorded topics."""
    out = []
    for topic, type_name, *_ in topics:
        package, namespace, name = mcap_ros2._split_type(type_name)
        full_type = f"{package}/{namespace}/{name}"
        out.append(ChannelSpec(topic, full_type, mcap_ros2.message_definition(full_type)))
    return out


@functools.lru_cache(maxsize=None)
def service_definitions(srv_type: str) -> tuple[str, str]:
    """(request, response) ``ros2msg`` definitions of ``pkg/srv/Type`` from its ``.srv`` file.

    The services the node offers (std_srvs Trigger and SetBool) have primitive fields only, so
    each half is complete as it stands."""
    package, namespace, name = mcap_ros2._split_type(srv_type)
    path = mcap_ros2._interface_file(package, namespace, name, ".srv")
    if path is None:
        raise mcap_ros2.DefinitionNotFoundError(f"no .srv for {srv_type!r}")
    request, response = [], []
    part = request
    for line in path.read_text(encoding="utf-8").splitlines():
        if line.strip() == "---":
            part = response
            continue
        part.append(line)
    return "\n".join(request).strip() + "\n", "\n".join(response).strip() + "\n"
