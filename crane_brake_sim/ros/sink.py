"""The ROS end of the simulation loop: the node's publishers, status messages and ``/clock``.

:class:`RosSink` is what :class:`~crane_brake_sim.runtime.loop.SimulationLoop` publishes
through. In ``sim`` and ``lockstep`` no sample may be lost, so a publish that the middleware
refuses (a reliable KEEP_ALL writer whose history is full of samples a slow reader has not
acknowledged yet) is retried until it goes: the simulation waits for the reader. In ``wall`` a
refused publish is counted (``unpublished`` on status) and the clock goes on.
"""
from __future__ import annotations

import struct
import time

from rclpy.serialization import serialize_message
from rosgraph_msgs.msg import Clock
from std_msgs.msg import String

from crane_brake_sim.ros import messages as M
from crane_brake_sim.ros.topics import (ACTIONS_QOS, CLOCK_QOS, CLOCK_TOPIC, STATUS_QOS,
                                        telemetry_qos)

RETRY_WAIT_S = 0.001
_CDR_LE = b"\x00\x01\x00\x00"


class RosSink:
    def __init__(self, node, clock_mode: str, history_depth: int = 100):
        self._lossless = clock_mode != "wall"
        self._context = node.context
        self.telemetry_qos = telemetry_qos(clock_mode, history_depth)
        self._sample_pubs = [node.create_publisher(M.TOPICS[t][0], t, self.telemetry_qos)
                             for t in M.TELEMETRY_TOPICS]
        self._status_pub = node.create_publisher(M.TOPICS[M.STATUS_TOPIC][0], M.STATUS_TOPIC,
                                                 STATUS_QOS)
        self._actions_pub = node.create_publisher(String, M.APPLIED_ACTIONS_TOPIC, ACTIONS_QOS)
        self.actions_topic_name = self._actions_pub.topic_name
        self._clock_pub = (node.create_publisher(Clock, CLOCK_TOPIC, CLOCK_QOS)
                           if self._lossless else None)
        self._sample_publish = [p.publish for p in self._sample_pubs]
        self.sample_topic_names = [p.topic_name for p in self._sample_pubs]
        self.status_topic_name = self._status_pub.topic_name
        self.stop_topic_name = ""        # set by the node with its subscription
        self.node_name = node.get_name()
        self.unpublished = 0             # wall: messages the middleware refused
        self.retries = 0                 # sim/lockstep: publishes that had to wait

    def recorded_topics(self) -> list[tuple[str, str, object]]:
        """(full name, type, offered QoS) of every published topic, for the MCAP file."""
        out = [(name, M.TOPICS[t][1], self.telemetry_qos)
               for name, t in zip(self.sample_topic_names, M.TELEMETRY_TOPICS)]
        out.append((self.status_topic_name, M.TOPICS[M.STATUS_TOPIC][1], STATUS_QOS))
        out.append((self.actions_topic_name, M.TOPICS[M.APPLIED_ACTIONS_TOPIC][1], ACTIONS_QOS))
        return out

    def publishers(self) -> list[tuple[str, object]]:
        """(full topic name, publisher) of every writer of the node (``endpoints``)."""
        pubs = [*self._sample_pubs, self._status_pub, self._actions_pub]
        if self._clock_pub is not None:
            pubs.append(self._clock_pub)
        return [(p.topic_name, p) for p in pubs]

    def publish_action(self, data: bytes) -> None:
        """An applied action (CDR of std_msgs/String, JSON)."""
        self._publish(self._actions_pub, data)

    def _publish(self, pub, data) -> None:
        while True:
            try:
                pub.publish(data)
                return
            except Exception:  # noqa: BLE001 - rclpy raises RCLError on a refused publish
                if not self._lossless:
                    self.unpublished += 1
                    return
                if not self._context.ok():
                    raise   # shutting down: no retry can succeed (the loop thread ends)
                self.retries += 1
                time.sleep(RETRY_WAIT_S)

    def publish_sample(self, datas) -> None:
        # the hot path (nine messages a sample): bound methods, the retry only when refused
        for publish, pub, data in zip(self._sample_publish, self._sample_pubs, datas):
            if data is None:  # a sensor in dropout
                continue
            try:
                publish(data)
            except Exception:  # noqa: BLE001 - refused: count it, or wait and retry
                self._publish(pub, data)

    def publish_status(self, tel, k: int, ns: int, summary, runtime) -> bytes:
        msg = M.status(tel, k, ns, summary=summary, runtime=runtime, node_name=self.node_name)
        data = serialize_message(msg)
        self._publish(self._status_pub, data)
        return data

    def publish_clock(self, ns: int) -> None:
        if self._clock_pub is not None:
            # rosgraph_msgs/Clock in CDR (little-endian encapsulation, int32 sec, uint32
            # nanosec): a fraction of building and serializing the message every tick
            self._clock_pub.publish(_CDR_LE + struct.pack("<iI", *divmod(int(ns), 10**9)))

    @staticmethod
    def serialize_samples(tel, origin_ns: int, k0: int, k1: int):
        """rclpy's serialization of the messages module's objects (the encoder's fallback)."""
        out = []
        for k in range(k0, k1):
            ns = M.sample_stamp_ns(origin_ns, float(tel.time_s[k]))
            msgs = M.sample_messages(tel, k, ns)
            out.append((ns, [serialize_message(msgs[t]) for t in M.SAMPLE_TOPICS]))
        return out
