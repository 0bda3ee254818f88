"""A short-lived rclpy participant for the commands that talk to a running node (watch, stop,
reset). Imported only by those commands: the rest of the CLI needs no ROS.

:class:`RosSession` owns its own rclpy context (so it never disturbs another one in the same
process), a node named ``crane_brake_sim_cli_<pid>`` and an executor spinning on a background
thread; leaving the ``with`` block shuts all three down. Every wait is on a condition with a
deadline (a service becoming available, a first message), never a fixed sleep.
"""
from __future__ import annotations

import os
import threading
import time
from typing import Any, Callable

# the node's interface (relative names; see the topic table in docs/node.md)
TRIGGER_EMERGENCY_STOP_SERVICE = "trigger_emergency_stop"
RESET_SERVICE = "reset"
EMERGENCY_STOP_TOPIC = "emergency_stop"
STATUS_TOPIC = "status"


class NoNodeError(RuntimeError):
    """Nothing answered in the namespace within the timeout."""


def full_name(namespace: str, relative: str) -> str:
    ns = "/" + namespace.strip("/") if namespace.strip("/") else ""
    return f"{ns}/{relative}"


class RosSession:
    def __init__(self, name_prefix: str = "crane_brake_sim_cli"):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        self._rclpy = rclpy
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node(f"{name_prefix}_{os.getpid()}", context=self.context)
        self._executor = SingleThreadedExecutor(context=self.context)
        self._executor.add_node(self.node)
        self._running = True
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        while self._running and self.context.ok():
            try:
                self._executor.spin_once(timeout_sec=0.05)
            except Exception:  # noqa: BLE001 - the context is going down
                if not self._running:
                    return
                raise

    def close(self) -> None:
        self._running = False
        self._thread.join(timeout=5)
        self._executor.shutdown()
        self.node.destroy_node()
        self._rclpy.try_shutdown(context=self.context)

    def __enter__(self) -> "RosSession":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # ------------------------------------------------------------ services
    def call_trigger(self, service: str, timeout: float) -> tuple[bool, str]:
        """Call a std_srvs/Trigger service: (success, message). NoNodeError if the service
        does not appear within ``timeout`` or gives no answer within it."""
        from std_srvs.srv import Trigger

        client = self.node.create_client(Trigger, service)
        try:
            deadline = time.monotonic() + timeout
            if not client.wait_for_service(timeout_sec=timeout):
                raise NoNodeError(f"no service {service}")
            future = client.call_async(Trigger.Request())
            done = threading.Event()
            future.add_done_callback(lambda _: done.set())
            if not done.wait(max(0.0, deadline - time.monotonic()) + 5.0):
                raise NoNodeError(f"{service} did not answer")
            reply = future.result()
            return bool(reply.success), str(reply.message)
        finally:
            self.node.destroy_client(client)

    # ------------------------------------------------------------ topics
    def subscribe(self, msg_type, topic: str, callback: Callable[[Any], None], depth: int = 10):
        from rclpy.qos import QoSProfile, ReliabilityPolicy

        qos = QoSProfile(depth=depth, reliability=ReliabilityPolicy.RELIABLE)
        return self.node.create_subscription(msg_type, topic, callback, qos)

    def publisher_count(self, topic: str) -> int:
        return self.node.count_publishers(topic)
