"""The node parameters of the Foxglove server (declared by the node, read at start-up)."""
from __future__ import annotations

from typing import Any

from rcl_interfaces.msg import IntegerRange, ParameterDescriptor, ParameterType

ENABLED = "foxglove.enabled"
PORT = "foxglove.port"
BIND = "foxglove.bind"
QUEUE = "foxglove.queue_messages"
DEFAULT_PORT = 8765
DEFAULT_BIND = "127.0.0.1"
#: per client: about 0.8 s of every channel at 1 kHz (12 messages a sample)
DEFAULT_QUEUE = 10000

FOXGLOVE_PARAMETERS: dict[str, tuple[Any, ParameterDescriptor]] = {
    ENABLED: (False, ParameterDescriptor(
        type=ParameterType.PARAMETER_BOOL, read_only=True,
        description="serve Foxglove's WebSocket protocol (foxglove-sdk): every published "
                    "topic as a channel, emergency stop and brake releases from Foxglove; "
                    "off by default (ROS users have foxglove_bridge)")),
    PORT: (DEFAULT_PORT, ParameterDescriptor(
        type=ParameterType.PARAMETER_INTEGER, read_only=True,
        description="TCP port of the Foxglove server (0: any free port, named on status "
                    "as foxglove_url)",
        integer_range=[IntegerRange(from_value=0, to_value=65535, step=1)])),
    BIND: (DEFAULT_BIND, ParameterDescriptor(
        type=ParameterType.PARAMETER_STRING, read_only=True,
        description="address the Foxglove server listens on (0.0.0.0: every interface; "
                    "the server has no authentication and accepts stop commands)")),
    QUEUE: (DEFAULT_QUEUE, ParameterDescriptor(
        type=ParameterType.PARAMETER_INTEGER, read_only=True,
        description="messages queued per Foxglove client; a client that falls further "
                    "behind loses its oldest messages (the simulation never waits)",
        integer_range=[IntegerRange(from_value=16, to_value=1000000, step=1)])),
}
