"""The Foxglove WebSocket server of the node (``foxglove-sdk``), fed from the publishing path.

:class:`FoxgloveServer` opens one channel per topic the node publishes (the MCAP file's
topics: telemetry, sensors, ``status``, ``applied_actions``), named by the full ROS topic name,
with the ``ros2msg`` definition and ``cdr`` messages. The simulation thread hands it every
message it publishes (and every ``emergency_stop`` message it takes, as the file has them), the same bytes with the same stamp as log time (what the MCAP file
records), through :meth:`write_sample` / :meth:`write` (the loop's ``mirror``). In ``sim`` and
``lockstep`` the server advertises the Time capability and broadcasts the simulated time, so
that Foxglove's playback bar follows it; a new run (simulated time back at 0) starts a new
session, so Foxglove drops the old run's data.

Never stalling the simulation: ``Channel.log`` only puts the message into each subscribed
client's queue (``foxglove.queue_messages`` long, in the SDK); a client that falls behind
loses its own oldest messages, the others and the simulation go on. The SDK gives no count of
those losses; what the node knows (per client: channels, messages offered; per connection:
the SDK's loss reports) :mod:`.clients` keeps, on status as ``foxglove_client.<id>.*`` and
``foxglove_connection.<n>.*``.

Commands: the client-publish capability takes the stop, the brake releases and the speed
command (:mod:`.commands`); the services capability offers ``trigger_emergency_stop``,
``reset``, ``step`` (lockstep) and ``pause`` (sim) under their ROS names, answered by the
node's own service code. Both run on the SDK's threads and only enqueue, as the executor does.
"""
from __future__ import annotations

import threading
import time
from typing import Any

import foxglove
from foxglove.websocket import Capability, ServerListener
from rclpy.serialization import deserialize_message, serialize_message
from std_srvs.srv import SetBool, Trigger

from crane_brake_sim.foxglove import clients as K
from crane_brake_sim.foxglove import commands as C
from crane_brake_sim.foxglove.schemas import (MESSAGE_ENCODING, SCHEMA_ENCODING, channel_specs,
                                              service_definitions)
from crane_brake_sim.recording.node_interface import (DRIVE_TAKEOVER_TOPIC, SPEED_COMMAND_TOPIC,
                                                      brake_release_topic)
from crane_brake_sim.runtime.commands import EmergencyStop

TIME_PERIOD_NS = 20_000_000   # sim: broadcast the server time at most this often (wall)
STOP_REPLY_TIMEOUT_S = 5.0


class _Listener(ServerListener):
    """The SDK's callbacks (its threads): subscriptions counted, client channels checked,
    client messages turned into commands."""

    def __init__(self, owner: "FoxgloveServer"):
        self.owner = owner

    def on_subscribe(self, client, channel) -> None:
        self.owner.clients.subscribed(client.id, channel.id, +1)

    def on_unsubscribe(self, client, channel) -> None:
        self.owner.clients.subscribed(client.id, channel.id, -1)

    def on_client_advertise(self, client, channel) -> None:
        self.owner._advertised(client.id, channel)

    def on_client_unadvertise(self, client, client_channel_id: int) -> None:
        with self.owner._lock:
            self.owner._client_channels.pop((client.id, client_channel_id), None)

    def on_message_data(self, client, client_channel_id: int, data: bytes) -> None:
        self.owner._client_message(client.id, client_channel_id, data)


class FoxgloveServer:
    """The node's Foxglove server (see the module docstring)."""

    def __init__(self, node, brakes, *, host: str, port: int, queue_messages: int):
        self.node = node
        self.lossless_time = node.clock_mode != "wall"
        self._lock = threading.Lock()
        self._client_channels: dict[tuple[int, int], Any] = {}   # -> Target
        self.messages = 0          # handed to the server (every channel, every client)
        self.errors = 0            # log calls that raised (the message is lost for all)
        self.commands = 0          # client messages applied as commands
        self.refused = 0           # client messages or channels refused
        self.last_refusal = ""
        self._last_time_ns: int | None = None
        self._next_time_wall = 0
        self._context = foxglove.Context()
        self._logs: dict[str, Any] = {}
        self._index: dict[str, int] = {}     # topic -> its counter in self._counts
        channel_index: dict[int, int] = {}   # SDK channel id -> the same counter
        # the MCAP file's topics: what the node publishes, and the stop messages it received
        topics = node.sink.recorded_topics() + [(node.sink.stop_topic_name, C.BOOL)]
        for spec in channel_specs(topics):
            channel = foxglove.Channel(
                spec.topic, message_encoding=MESSAGE_ENCODING, context=self._context,
                schema=foxglove.Schema(name=spec.schema_name, encoding=SCHEMA_ENCODING,
                                       data=spec.definition.encode("utf-8")))
            self._logs[spec.topic] = channel.base.log
            channel_index[channel.id()] = self._index[spec.topic] = len(self._index)
        self._counts = [0] * len(self._index)   # messages handed to the SDK, per channel
        self._sample_logs = [(self._logs[t], self._index[t]) for t in node.sink.sample_topic_names]
        self.clients = K.ClientBook(channel_index, self._counts, self._warn)
        self._log_handler = K.attach(self.clients)
        self._targets = C.targets(
            node.sink.stop_topic_name,
            {name: node.resolve_topic_name(brake_release_topic(name)) for name in brakes},
            node.resolve_topic_name(SPEED_COMMAND_TOPIC),
            node.resolve_topic_name(DRIVE_TAKEOVER_TOPIC))
        capabilities = [Capability.ClientPublish, Capability.Services]
        if self.lossless_time:
            capabilities.append(Capability.Time)
        try:
            self.server = foxglove.start_server(
                name=node.get_fully_qualified_name(), host=host, port=port,
                capabilities=capabilities, server_listener=_Listener(self),
                supported_encodings=list(C.ENCODINGS), services=self._services(),
                context=self._context, message_backlog_size=queue_messages)
        except BaseException:
            K.detach(self._log_handler)
            raise
        self.host = host
        self.port = self.server.port
        self.queue_messages = queue_messages

    @property
    def url(self) -> str:
        return f"ws://{self.host}:{self.port}"

    # ------------------------------------------------------------------ the simulation thread
    def write_sample(self, datas, stamp_ns: int) -> None:
        """Every topic of one sample instant (the sink's order; None: a sensor in dropout)."""
        n = 0
        counts = self._counts
        try:
            for (log, i), data in zip(self._sample_logs, datas):
                if data is not None:
                    log(data, stamp_ns)
                    counts[i] += 1
                    n += 1
        except Exception:  # noqa: BLE001 - the live view never stops the simulation
            self.errors += 1
        self.messages += n

    def write(self, topic: str, data: bytes, stamp_ns: int) -> None:
        log = self._logs.get(topic)
        if log is None:
            return
        try:
            log(data, stamp_ns)
            self._counts[self._index[topic]] += 1
            self.messages += 1
        except Exception:  # noqa: BLE001
            self.errors += 1

    def clock(self, now_ns: int) -> None:
        """sim / lockstep: the simulated time as the server's time (Foxglove's playback bar);
        a run starting again from 0 starts a new session (clients drop the old run)."""
        if not self.lossless_time:
            return
        try:
            last = self._last_time_ns
            if last is not None and now_ns < last:
                self.server.clear_session()
                self._next_time_wall = 0
            self._last_time_ns = now_ns
            wall = time.monotonic_ns()
            # lockstep: every step (the client drives time); sim: at most every 20 ms
            if self.node.clock_mode == "lockstep" or wall >= self._next_time_wall:
                self._next_time_wall = wall + TIME_PERIOD_NS
                self.server.broadcast_time(now_ns)
        except Exception:  # noqa: BLE001
            self.errors += 1

    # ------------------------------------------------------------------ status and end
    def status(self) -> dict[str, Any]:
        with self._lock:
            publishers = len(self._client_channels)
        out: dict[str, Any] = {
            "foxglove_url": self.url,
            "foxglove_subscribed_clients": self.clients.subscribed_clients(),
            "foxglove_client_channels": publishers,
            "foxglove_messages": self.messages,
            "foxglove_queue_per_client": self.queue_messages,
            "foxglove_commands": self.commands,
        }
        if self.errors:
            out["foxglove_errors"] = self.errors
        if self.refused:
            out["foxglove_refused"] = self.refused
            out["foxglove_last_refusal"] = self.last_refusal
        out.update(self.clients.status())
        return out

    def close(self) -> None:
        try:
            self.server.stop()
        except Exception:  # noqa: BLE001 - shutting down anyway
            pass
        K.detach(self._log_handler)

    # ------------------------------------------------------------------ the SDK's threads
    def _warn(self, message: str) -> None:
        self.node.get_logger().warning(message, throttle_duration_sec=1.0)

    def _refuse(self, why: str) -> None:
        with self._lock:
            self.refused += 1
            self.last_refusal = why
        self.node.get_logger().warning(f"foxglove: {why}", throttle_duration_sec=1.0)
        try:
            self.server.publish_status(why, foxglove.StatusLevel.Warning, "refused")
        except Exception:  # noqa: BLE001
            pass

    def _advertised(self, client_id: int, channel) -> None:
        try:
            target = C.check_advertised(self._targets, channel.topic, channel.encoding,
                                        channel.schema_name or "")
        except C.Refused as exc:
            self._refuse(f"client {client_id}: {exc}")
            return
        with self._lock:
            self._client_channels[(client_id, channel.id)] = (target, channel.encoding)

    def _client_message(self, client_id: int, channel_id: int, data: bytes) -> None:
        with self._lock:
            entry = self._client_channels.get((client_id, channel_id))
        if entry is None:
            return   # a refused channel (said so when it was advertised)
        target, encoding = entry
        try:
            cmd = target.command(encoding, bytes(data))
        except (C.Refused, ValueError, TypeError) as exc:
            self._refuse(f"client {client_id} on {target.topic}: {exc}")
            return
        self.node.queue.put(cmd)
        with self._lock:
            self.commands += 1

    # ------------------------------------------------------------------ services
    def _services(self) -> list:
        node = self.node
        names = {"trigger_emergency_stop": ("std_srvs/srv/Trigger", self._stop_service),
                 "reset": ("std_srvs/srv/Trigger", self._trigger(node._on_reset_service))}
        if node.clock_mode == "lockstep":
            names["step"] = ("std_srvs/srv/Trigger", self._trigger(node._on_step_service))
        if node.clock_mode == "sim":
            names["pause"] = ("std_srvs/srv/SetBool", self._pause_service)
        out = []
        for name, (srv_type, handler) in names.items():
            request, response = service_definitions(srv_type)
            out.append(foxglove.Service(
                name=node.resolve_service_name(name),
                schema=foxglove.ServiceSchema(
                    name=srv_type,
                    request=_message_schema(srv_type + "_Request", request),
                    response=_message_schema(srv_type + "_Response", response)),
                handler=handler))
        return out

    def _stop_service(self, request) -> bytes:
        cmd = self.node.queue.put(EmergencyStop(source=C.SOURCE))
        response = self.node._answer(cmd, Trigger.Response(), STOP_REPLY_TIMEOUT_S, "stop")
        return serialize_message(response)

    @staticmethod
    def _trigger(node_handler):
        def handler(request) -> bytes:
            return serialize_message(node_handler(Trigger.Request(), Trigger.Response()))
        return handler

    def _pause_service(self, request) -> bytes:
        msg = deserialize_message(bytes(request.payload), SetBool.Request)
        return serialize_message(self.node._on_pause_service(msg, SetBool.Response()))


def _message_schema(name: str, definition: str):
    return foxglove.MessageSchema(
        encoding=MESSAGE_ENCODING,
        schema=foxglove.Schema(name=name, encoding=SCHEMA_ENCODING,
                               data=definition.encode("utf-8")))


def start(node, brakes, params: dict[str, Any]) -> FoxgloveServer:
    """Start the node's server from its ``foxglove.*`` parameter values (``brakes``: the
    names of the configured brakes, each with its release topic)."""
    from crane_brake_sim.foxglove.parameters import BIND, PORT, QUEUE

    return FoxgloveServer(node, brakes, host=params[BIND], port=int(params[PORT]),
                          queue_messages=int(params[QUEUE]))

