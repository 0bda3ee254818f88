"""Another node serving this node's namespace (two brake_sim_node in one namespace on one
ROS domain): found, logged and shown on ``status``.

Two nodes in one namespace share every topic and service: ``watch`` showed one merged node and
one ``stop`` stopped both, with nothing saying so. :class:`TwinWatch` counts the publishers of
the node's ``status`` topic on a timer (discovery takes a few seconds, so a twin started at the
same time or later is found too), logs a warning when another appears and puts the count on
the status (``nodes_in_namespace``; the real-time entry becomes a warning while it is > 1).
The CLI's watch/stop/reset read the same count.
"""
from __future__ import annotations

from typing import Any

CHECK_PERIOD_S = 1.0


class TwinWatch:
    def __init__(self, node, status_topic: str, log, period_s: float = CHECK_PERIOD_S):
        self._node = node
        self.topic = status_topic
        self._log = log
        self.count = 1
        self._timer = node.create_timer(period_s, self.check)

    def message(self) -> str:
        return (f"{self.count} nodes publish {self.topic}: another brake_sim_node serves this "
                "namespace on this ROS domain; commands, stops and resets reach all of them "
                "(give each node its own namespace or ROS_DOMAIN_ID)")

    def check(self) -> None:
        try:
            n = max(1, int(self._node.count_publishers(self.topic)))
        except Exception:  # noqa: BLE001 - the context is going down
            return
        if n == self.count:
            return
        old, self.count = self.count, n
        if n > 1:
            self._log.warning(self.message())
        elif old > 1:
            self._log.info(f"this node is again the only one publishing {self.topic}")

    def annotate(self, realtime: dict[str, Any]) -> dict[str, Any]:
        """The node's real-time status with the count (and the warning while > 1)."""
        realtime["nodes_in_namespace"] = self.count
        if self.count > 1:  # first in the message: what else it says may follow from it
            other = str(realtime.get("message", "") or "")
            realtime["level"] = max(1, int(realtime.get("level", 0)))
            realtime["message"] = self.message() + (f"; {other}" if other else "")
        return realtime
