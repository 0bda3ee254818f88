"""``brake_sim_node``: the braking model as a ROS 2 node, with emergency stop, telemetry and MCAP.

The node is the bridge only: it declares the parameters, publishers, subscription and services,
and its callbacks build commands for the simulation loop
(:class:`~crane_brake_sim.runtime.loop.SimulationLoop`, one thread that owns the run, the model
and the publishing). Where each part lives:

* time: :mod:`crane_brake_sim.runtime.clock` (``clock_mode`` wall / sim / lockstep);
* commands and their queue: :mod:`crane_brake_sim.runtime.commands`;
* the run, its MCAP file and its figures: :mod:`crane_brake_sim.runtime.run`;
* publishing samples and status: :mod:`crane_brake_sim.runtime.publishing` and
  :mod:`crane_brake_sim.ros.sink`; messages: :mod:`crane_brake_sim.ros.messages`.

Threads: the executor (main thread) serves the ``emergency_stop`` subscription, the services
and the parameter services; its callbacks only enqueue (a service waits for the loop's answer).
The GIL is the one resource the threads share; the node lowers Python's switch interval to
0.5 ms so that the executor delays the simulation thread by about that at most.
"""
from __future__ import annotations

import gc
import os
import signal
import sys
import threading
from datetime import datetime
from typing import Any

from crane_brake_sim.process import EXIT_WITH_PARENT, prepare_process, watched_parent

# this module is the node's program (brake_sim_node, python -m): its process settings are made
# before the imports below load numpy (crane_brake_sim/process.py)
prepare_process()

import rclpy
import rclpy.exceptions
import rclpy.logging
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                ParameterType, SetParametersResult)
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.serialization import serialize_message
from std_msgs.msg import Bool, Float64, String
from std_srvs.srv import SetBool, Trigger

from crane_brake_sim.fieldbus.node_hook import FIELDBUS_PARAMETERS, start_gateways
from crane_brake_sim.model.actions import (BRAKE_FAULT_SETTINGS, BrakeFault, BrakeRelease,
                                           DriveTakeover, SpeedCommand)
from crane_brake_sim.foxglove.parameters import ENABLED as FOXGLOVE_ENABLED
from crane_brake_sim.foxglove.parameters import FOXGLOVE_PARAMETERS
from crane_brake_sim.model.parameters import (Config, ConfigError, brake_setting,
                                              default_config_file, field_for, load_config)
from crane_brake_sim.recording import run_metadata
from crane_brake_sim.recording.cdr import SampleEncoder
from crane_brake_sim.ros import messages as M
from crane_brake_sim.ros.encoder_check import encoder_mismatch
from crane_brake_sim.ros.twins import TwinWatch
from crane_brake_sim.ros.param_bridge import (NEXT_RESET_NOTE, NODE_FLOAT_PARAMETERS,
                                              declare_config_parameters,
                                              integer_overrides_as_floats, integers_as_floats,
                                              is_live, ros_value)
from crane_brake_sim.ros.sink import RosSink
from crane_brake_sim.ros.topics import COMMAND_QOS, DEFAULT_NAMESPACE, SERVICE_QOS, STOP_QOS
from crane_brake_sim.runtime.clock import (CLOCK_MODES, LOCKSTEP, SIM, WALL, LockstepClock,
                                           SimClock, WallClock)
from crane_brake_sim.runtime.commands import (ApplyAction, CommandQueue, EmergencyStop, Reset,
                                              Step, StopReleased)
from crane_brake_sim.sensors.faults import sensor_fault_of_json
from crane_brake_sim.runtime.finality import DEFAULT_SETTLE_S
from crane_brake_sim.runtime.loop import SimulationLoop
from crane_brake_sim.runtime.realtime import MAX_PRIORITY
from crane_brake_sim.runtime.run import (RecordingSpec, RunRecording, file_prefix, prepare_run,
                                         realtime_status)

SWITCH_INTERVAL_S = 0.0005
#: live sensor faults (std_msgs/String, JSON: sensor, mode, value)
SENSOR_FAULT_TOPIC = "sensor_fault"
STOP_REPLY_TIMEOUT_S = 5.0
RESET_REPLY_TIMEOUT_S = 30.0
STEP_REPLY_TIMEOUT_S = 120.0
SPIN_WAKE_S = 0.25  # the executor looks at the context at least this often (spin)

#: the node's own parameters (not configuration keys): name -> (default, descriptor, live)
NODE_PARAMETERS: dict[str, tuple[Any, ParameterDescriptor]] = {
    "config_file": ("", ParameterDescriptor(
        type=ParameterType.PARAMETER_STRING, read_only=True,
        description="YAML configuration file (empty: the shipped crane_32t.yaml); read at "
                    "start-up")),
    "timing_log": ("", ParameterDescriptor(
        type=ParameterType.PARAMETER_STRING, read_only=True,
        description="if set, write per-tick timing to this .npz file at shutdown (bench/)")),
    "clock_mode": (WALL, ParameterDescriptor(
        type=ParameterType.PARAMETER_STRING, read_only=True,
        description="wall: real time on the system clock; sim: simulated time published on "
                    "/clock at real_time_factor; lockstep: simulated time advances only by "
                    "the step service",
        additional_constraints="one of " + ", ".join(CLOCK_MODES))),
    "telemetry_history_depth": (100, ParameterDescriptor(
        type=ParameterType.PARAMETER_INTEGER, read_only=True,
        description="wall mode: samples each telemetry writer keeps for slow reliable readers "
                    "(KEEP_LAST depth; 0 = KEEP_ALL: no loss, but a stuck reader then delays "
                    "publishing). sim and lockstep always keep all",
        integer_range=[IntegerRange(from_value=0, to_value=100000, step=1)])),
    "real_time_factor": (1.0, ParameterDescriptor(
        type=ParameterType.PARAMETER_DOUBLE,
        description="sim mode: simulated seconds per wall second (0: as fast as the machine "
                    "allows); applies at once",
        floating_point_range=[FloatingPointRange(from_value=0.0, to_value=1000.0, step=0.0)])),
    "reply_timeout_s": (0.0, ParameterDescriptor(
        type=ParameterType.PARAMETER_DOUBLE, read_only=True,
        description="longest wait of a service for the simulation thread's answer (step, "
                    "reset, stop); 0: the built-in limits (120 s, 30 s, 5 s). A test bench on "
                    "a loaded machine sets its own (a step after the stop may compute for long)",
        floating_point_range=[FloatingPointRange(from_value=0.0, to_value=86400.0,
                                                 step=0.0)])),
    "outcome_settle_s": (DEFAULT_SETTLE_S, ParameterDescriptor(
        type=ParameterType.PARAMETER_DOUBLE,
        description="simulated seconds the mechanism must stay settled (held, every working "
                    "brake stuck at its full capacity) before a held outcome is final "
                    "(status outcome_final); applies at once",
        floating_point_range=[FloatingPointRange(from_value=0.0, to_value=3600.0,
                                                 step=0.0)])),
    "realtime_priority": (0, ParameterDescriptor(
        type=ParameterType.PARAMETER_INTEGER, read_only=True,
        description="Linux SCHED_FIFO priority of the simulation thread (and, one lower, of "
                    "the fieldbus servers' process): a woken tick runs at once on a shared "
                    "machine. 0: the normal scheduler. Needs root, CAP_SYS_NICE or an rtprio "
                    "limit (ulimit -r); refused, the node warns and runs as with 0 (status "
                    "realtime_priority)",
        integer_range=[IntegerRange(from_value=0, to_value=MAX_PRIORITY, step=1)])),
    "lockstep_step_s": (0.001, ParameterDescriptor(
        type=ParameterType.PARAMETER_DOUBLE,
        description="lockstep mode: simulated seconds per call of the step service; applies "
                    "at the next step",
        floating_point_range=[FloatingPointRange(from_value=1e-6, to_value=3600.0,
                                                 step=0.0)])),
    **FOXGLOVE_PARAMETERS,   # the Foxglove WebSocket server (crane_brake_sim.foxglove)
}
NODE_PARAMETERS.update(FIELDBUS_PARAMETERS)   # modbus.*, opcua.*, fieldbus.* (docs/fieldbus.md)
READ_ONLY = {name for name, (_, d) in NODE_PARAMETERS.items() if d.read_only}
NODE_FLOAT_PARAMETERS.update(name for name, (_, d) in NODE_PARAMETERS.items()
                             if d.type == ParameterType.PARAMETER_DOUBLE)


class BrakeSimNode(Node):
    """The real-time braking simulation node (see the module docstring)."""

    def __init__(self, node_name: str = M.NODE_NAME, *, namespace: str = DEFAULT_NAMESPACE,
                 **kwargs):
        super().__init__(node_name, namespace=namespace, **kwargs)
        self._log = self.get_logger()
        self._state_lock = threading.Lock()   # guards _next_config / _pending
        self._fatal: str | None = None
        self._run_counter = 0
        self._encoders: dict = {}
        self._last_set_reason = ""
        self.fieldbus = None                    # the fieldbus gateways (docs/fieldbus.md)
        self._reply_timeout_s = 0.0

        integer_overrides_as_floats(self, NODE_FLOAT_PARAMETERS)   # -p real_time_factor:=0
        for name, (default, descriptor) in NODE_PARAMETERS.items():
            self.declare_parameter(name, default, descriptor)
        self.clock_mode = self.get_parameter("clock_mode").value
        self._reply_timeout_s = float(self.get_parameter("reply_timeout_s").value)
        if self.clock_mode not in CLOCK_MODES:
            raise ConfigError(f"clock_mode = {self.clock_mode!r}: must be one of "
                              + ", ".join(CLOCK_MODES))
        config_file = self.get_parameter("config_file").value or ""
        self._config_file = str(config_file or default_config_file())
        base = load_config(config_file) if config_file else load_config()
        keys = sorted(base.values)
        declare_config_parameters(self, base.values)
        overrides = {key: self.get_parameter(key).value for key in keys
                     if self.get_parameter(key).value != ros_value(key, base.values[key])}
        config = base.with_overrides(overrides) if overrides else base
        self._next_config: Config = config      # what the next reset starts from
        self._pending: dict[str, Any] = {}      # accepted, not yet applied (non-live)
        self.add_pre_set_parameters_callback(integers_as_floats)
        self.add_on_set_parameters_callback(self._on_set_parameters)

        self.clock = self._make_clock(config)
        self.queue = CommandQueue(self.clock)
        self.sink = RosSink(self, self.clock_mode,
                            self.get_parameter("telemetry_history_depth").value)
        self.twins = TwinWatch(self, self.sink.status_topic_name, self._log)
        self._stop_sub = self.create_subscription(Bool, M.EMERGENCY_STOP_TOPIC, self._on_stop_msg,
                                                  STOP_QOS)
        self.sink.stop_topic_name = self._stop_sub.topic_name
        # a release output per configured brake, and the drive's speed set-point
        #: commands received per topic (relative name), for the step reply: a lockstep client
        #: checks that what it sent arrived before the step (else it was lost, not applied)
        self.received: dict[str, int] = {M.EMERGENCY_STOP_TOPIC: 0}
        self._command_subs = [
            self.create_subscription(
                Bool, M.brake_release_topic(brake.name),
                lambda msg, name=brake.name: self._on_action(
                    BrakeRelease(name, bool(msg.data)), topic=M.brake_release_topic(name)),
                COMMAND_QOS)
            for brake in config.brakes]
        self._command_subs.append(self.create_subscription(
            Float64, M.SPEED_COMMAND_TOPIC,
            lambda msg: self._on_action(SpeedCommand(float(msg.data)),
                                        topic=M.SPEED_COMMAND_TOPIC), COMMAND_QOS))
        self._command_subs.append(self.create_subscription(
            Bool, M.DRIVE_TAKEOVER_TOPIC, self._on_drive_takeover_msg, COMMAND_QOS))
        self._command_subs.append(self.create_subscription(
            String, SENSOR_FAULT_TOPIC, self._on_sensor_fault_msg, COMMAND_QOS))
        for topic in [M.brake_release_topic(b.name) for b in config.brakes] + [
                M.SPEED_COMMAND_TOPIC, M.DRIVE_TAKEOVER_TOPIC, SENSOR_FAULT_TOPIC]:
            self.received[topic] = 0
        self._service_handles = [
            self.create_service(Trigger, "trigger_emergency_stop", self._on_trigger_service,
                                qos_profile=SERVICE_QOS),
            self.create_service(Trigger, "reset", self._on_reset_service,
                                qos_profile=SERVICE_QOS),
            self.create_service(Trigger, "step", self._on_step_service, qos_profile=SERVICE_QOS),
            self.create_service(SetBool, "pause", self._on_pause_service,
                                qos_profile=SERVICE_QOS),
            self.create_service(Trigger, "endpoints", self._on_endpoints_service,
                                qos_profile=SERVICE_QOS),
        ]
        self._recording_spec = RecordingSpec(
            topics=self.sink.recorded_topics() + [
                (self._stop_sub.topic_name, M.EMERGENCY_STOP_TYPE, STOP_QOS)],
            producer=M.NODE_NAME, node=self.get_fully_qualified_name(),
            config_file=self._config_file, package_version=run_metadata.package_version(),
            file_prefix=file_prefix(self.get_name(), datetime.now().strftime("%Y%m%d-%H%M%S")),
            clock=self.clock_metadata())
        if self.get_parameter("use_sim_time").value and self.clock_mode == WALL:
            self._log.warning("use_sim_time is true, but clock_mode is wall: telemetry is "
                              "stamped with the system clock (clock_mode sim or lockstep makes "
                              "this node the /clock source)")

        self.foxglove = self._start_foxglove(config)
        self.loop = SimulationLoop(
            clock=self.clock, queue=self.queue, sink=self.sink, log=self._log,
            start_recording=lambda run: RunRecording.open(run, self._recording_spec, self._log),
            runtime_status=self._realtime_status, on_fatal=self._on_fatal,
            timing_log=self.get_parameter("timing_log").value or "",
            realtime_priority=int(self.get_parameter("realtime_priority").value))
        self.loop.status_period_ns = int(1e9 / config.status_rate_hz)
        self.loop.publisher.mirror = self.foxglove
        self.loop.settle_s = float(self.get_parameter("outcome_settle_s").value)
        # Everything built so far (rclpy, numpy, scipy, the model) lives as long as the
        # process: keep it out of the garbage collector's full passes, which would otherwise
        # stall the simulation thread for tens of milliseconds each.
        gc.collect()
        gc.freeze()
        run = self._prepare_run(config)
        if run.start_warning:
            self._log.warning(run.start_warning)
        self.loop.start(run)
        try:
            self.fieldbus = start_gateways(self, config)   # None: no gateway enabled
        except (ValueError, OSError) as exc:
            self.loop.shutdown("fieldbus failed")
            raise ConfigError(f"fieldbus: {exc}") from None
        recording = ("to " + run.path if run.path else
                     "FAILED (see status)" if run.record_error else "off")
        self._log.info(
            f"brake_sim_node up: config {self._config_file}, clock {self.clock_mode}, "
            f"motor_speed_rpm = {config.motor_speed_rpm:g}, publish "
            f"{config.publish_rate_hz:g} Hz, recording {recording}")

    def _start_foxglove(self, config: Config):
        """The Foxglove server, if ``foxglove.enabled`` (foxglove-sdk imported only then); the
        loop mirrors everything it publishes onto it."""
        if not self.get_parameter(FOXGLOVE_ENABLED).value:
            return None
        params = {name: self.get_parameter(name).value for name in FOXGLOVE_PARAMETERS}
        try:
            from crane_brake_sim.foxglove import server
        except ImportError as exc:
            raise ConfigError(f"{FOXGLOVE_ENABLED} = true needs the foxglove-sdk package "
                              f"(tools/install.sh installs it): {exc}") from None
        try:
            live = server.start(self, [b.name for b in config.brakes], params)
        except Exception as exc:  # noqa: BLE001 - e.g. the port is taken: say which
            raise ConfigError(f"foxglove.port = {params['foxglove.port']}, foxglove.bind = "
                              f"{params['foxglove.bind']!r}: the Foxglove server did not "
                              f"start: {exc}") from None
        self._log.info(f"Foxglove WebSocket server on {live.url}")
        return live

    def _make_clock(self, config: Config):
        if self.clock_mode == SIM:
            return SimClock(config.publish_rate_hz,
                            self.get_parameter("real_time_factor").value)
        if self.clock_mode == LOCKSTEP:
            return LockstepClock(int(round(self.get_parameter("lockstep_step_s").value * 1e9)))
        return WallClock(int(round(1e9 / config.publish_rate_hz)))

    def clock_metadata(self) -> dict[str, Any]:
        """The clock settings a recording carries (``simulate --from`` needs none of them: the
        stop instant and the sample grid are in the run record)."""
        data: dict[str, Any] = {"clock_mode": self.clock_mode}
        if self.clock_mode == SIM:
            data["real_time_factor"] = self.get_parameter("real_time_factor").value
        if self.clock_mode == LOCKSTEP:
            data["lockstep_step_s"] = self.get_parameter("lockstep_step_s").value
        return data

    # ================================================================= runs
    def _prepare_run(self, config: Config):
        self._run_counter += 1
        return prepare_run(config, self._run_counter, self._encoder_for)

    def _encoder_for(self, config: Config, sim_cls):
        """The fast CDR encoder, if it reproduces rclpy's messages for this configuration."""
        probe = sim_cls(config, sample_rate_hz=config.publish_rate_hz, start_time_s=0.0)
        tel = probe.advance_to(5.5 / config.publish_rate_hz)
        key = (tel.shaft_names, tel.brake_names, tel.body_names)
        enc = self._encoders.get(key)
        if enc is None:
            enc = SampleEncoder(*key)
            why = encoder_mismatch(enc, tel)
            if why:
                self._log.warning(f"fast CDR encoder not used ({why}); serializing with rclpy")
                enc = False
            self._encoders[key] = enc
        return enc or None

    def _realtime_status(self, run) -> dict[str, Any]:
        worker = self.loop.worker
        lookahead = ("process" if run.ahead else
                     "inline" if (run.stopped or worker is None) else "not needed yet")
        with self._state_lock:
            pending = ", ".join(sorted(self._pending))
        clock = self.clock.status()
        if self.sink.unpublished:
            clock["unpublished_messages"] = self.sink.unpublished
        if self.sink.retries:
            clock["publish_retries"] = self.sink.retries
        if self.foxglove is not None:
            clock.update(self.foxglove.status())
        if self.loop.realtime_priority:
            clock["realtime_priority"] = self.loop.realtime
        status = realtime_status(run, clock, lookahead, pending)
        if self.fieldbus is not None:
            status.update(self.fieldbus.status())
        return self.twins.annotate(status)

    def _on_fatal(self, message: str) -> None:
        if not self.context.ok():
            # a signal shut the context down while the simulation thread was publishing (its
            # publishers are invalid from then on): that is the shutdown, not a failure
            return
        self._fatal = message
        self._log.fatal(message)
        self.context.try_shutdown()   # ends the executor's spin; main() finishes the run

    # ================================================================= parameters
    def _on_set_parameters(self, params) -> SetParametersResult:
        changes: dict[str, Any] = {}
        node_changes: dict[str, Any] = {}
        for p in params:
            if p.name == "use_sim_time":
                continue
            if p.name in READ_ONLY:
                return SetParametersResult(successful=False,
                                           reason=f"{p.name} is read-only (set it at start-up)")
            if p.name in NODE_PARAMETERS:
                node_changes[p.name] = p.value
                continue
            try:
                field_for(p.name)
            except ConfigError as exc:
                return SetParametersResult(successful=False, reason=str(exc))
            changes[p.name] = p.value
        parts = []
        if changes:
            with self._state_lock:
                try:
                    new_config = self._next_config.with_overrides(changes)
                except ConfigError as exc:
                    self._log.warning(f"parameter change rejected: {exc}")
                    return SetParametersResult(successful=False, reason=str(exc))
                self._next_config = new_config
                live = [k for k in changes if is_live(k)]
                held = {k: v for k, v in changes.items() if not is_live(k)}
                self._pending.update(held)
            faults = self._brake_faults(changes)
            for fault in faults:   # the current run gets the fault now, from this instant
                self._on_action(fault, source="parameter")
            if faults:
                parts.append("acting on the current run now: " + ", ".join(
                    k for k in changes if self._fault_setting(k)))
            if "status_rate_hz" in live:
                self.loop.status_period_ns = int(1e9 / new_config.status_rate_hz)
            if live:
                parts.append("applied now: " + ", ".join(live))
            if held:
                parts.append(f"accepted, {NEXT_RESET_NOTE} (service reset): " + ", ".join(held))
        if "real_time_factor" in node_changes and isinstance(self.clock, SimClock):
            self.clock.set_real_time_factor(node_changes["real_time_factor"], self.queue)
        if "lockstep_step_s" in node_changes and isinstance(self.clock, LockstepClock):
            self.clock.set_step_ns(int(round(node_changes["lockstep_step_s"] * 1e9)), self.queue)
        if "outcome_settle_s" in node_changes:
            self.loop.settle_s = float(node_changes["outcome_settle_s"])
            run = self.loop.run
            if run is not None and run.finality is not None:
                run.finality.settle_s = self.loop.settle_s
        if node_changes:
            parts.append("applied now: " + ", ".join(node_changes))
        reason = "; ".join(parts)
        if reason:
            self._log.info(f"parameters {reason}")
        self._last_set_reason = reason
        return SetParametersResult(successful=True, reason=reason)

    @staticmethod
    def _fault_setting(key: str) -> tuple[str, str] | None:
        """(brake, setting) of a brake setting that also acts on the current run at once (a
        fault during the run: BRAKE_FAULT_SETTINGS), else None."""
        hit = brake_setting(key)
        return hit if hit is not None and hit[1] in BRAKE_FAULT_SETTINGS else None

    def _brake_faults(self, changes: dict[str, Any]) -> list[BrakeFault]:
        """One BrakeFault per brake whose failed / capacity_factor / delay_s changed."""
        per_brake: dict[str, dict[str, Any]] = {}
        for key, value in changes.items():
            hit = self._fault_setting(key)
            if hit is not None:
                per_brake.setdefault(hit[0], {})[hit[1]] = value
        return [BrakeFault(brake, **{k: (bool(v) if k == "failed" else float(v))
                                     for k, v in settings.items()})
                for brake, settings in sorted(per_brake.items())]

    def set_parameters_atomically(self, parameter_list):
        # rclpy replaces a successful callback result by a bare SetParametersResult(True),
        # dropping its reason; the parameter services (set_parameters and
        # set_parameters_atomically both come through here) should tell the caller when a
        # change applies, so put it back.
        self._last_set_reason = ""
        result = super().set_parameters_atomically(parameter_list)
        if result.successful and not result.reason and self._last_set_reason:
            result.reason = self._last_set_reason
        self._last_set_reason = ""
        return result

    # ================================================================= executor callbacks
    def _on_stop_msg(self, msg: Bool, info) -> None:
        self.received[M.EMERGENCY_STOP_TOPIC] += 1
        data = serialize_message(msg)
        if msg.data:
            self.queue.put(EmergencyStop(source="topic", info=dict(info), data=data))
        else:
            self.queue.put(StopReleased(info=dict(info), data=data))

    def _on_action(self, action, source: str = "topic", topic: str = "") -> None:
        """A brake release, speed command or brake fault: applied at its receipt instant by
        the simulation thread (a refused one is logged there)."""
        if topic:
            self.received[topic] = self.received.get(topic, 0) + 1
        self.queue.put(ApplyAction(action=action, source=source))

    def _on_drive_takeover_msg(self, msg: Bool) -> None:
        """``motor/drive_takeover``: true enables the drive after a stop (DriveTakeover); false
        is refused (only a stop switches the drive off)."""
        if msg.data:
            self._on_action(DriveTakeover(), topic=M.DRIVE_TAKEOVER_TOPIC)
            return
        self.received[M.DRIVE_TAKEOVER_TOPIC] += 1
        reason = "drive_takeover false refused: only a stop switches the drive off"
        self._log.warning(reason)
        self.loop.note_refused(reason)

    def _on_sensor_fault_msg(self, msg: String) -> None:
        """``sensor_fault``: JSON ``{"sensor": ..., "mode": ..., "value": ...}`` (a live
        sensor fault, as a ``faults:`` entry of the scenario); bad JSON is logged, refused."""
        self.received[SENSOR_FAULT_TOPIC] += 1
        try:
            action = sensor_fault_of_json(msg.data)
        except ValueError as exc:
            self._log.warning(f"sensor_fault refused: {exc}")
            self.loop.note_refused(f"sensor_fault refused: {exc}")
            return
        self.queue.put(ApplyAction(action=action, source="topic"))

    def _on_endpoints_service(self, request, response):
        """What this node's writers and readers are matched with (JSON): a test bench
        attaching a controller waits until the node's side is matched too."""
        import json

        pubs = {name: pub.get_subscription_count() for name, pub in self.sink.publishers()}
        subs = {sub.topic_name: sub.get_publisher_count()
                for sub in [self._stop_sub, *self._command_subs]}
        response.success = True
        response.message = json.dumps({"publishers": pubs, "subscriptions": subs},
                                      sort_keys=True)
        return response

    def _answer(self, cmd, response, timeout: float, what: str):
        timeout = max(timeout, self._reply_timeout_s)
        if not cmd.done.wait(timeout):
            response.success = False
            response.message = f"the simulation thread did not take the {what} within {timeout:g} s"
        else:
            response.success = cmd.ok
            response.message = cmd.message
        return response

    def _on_trigger_service(self, request, response):
        cmd = self.queue.put(EmergencyStop(source="service"))
        return self._answer(cmd, response, STOP_REPLY_TIMEOUT_S, "stop")

    def _on_step_service(self, request, response):
        if self.clock_mode != LOCKSTEP:
            response.success = False
            response.message = (f"step is served in clock_mode lockstep only (this node runs "
                                f"in {self.clock_mode})")
            return response
        if not self.loop.alive:
            response.success = False
            response.message = "the simulation thread is not running"
            return response
        # taken now: every command the executor handed to the queue before this step
        received = ",".join(f"{topic}={n}" for topic, n in self.received.items())
        self._answer(self.queue.put(Step()), response, STEP_REPLY_TIMEOUT_S, "step")
        response.message += f"; received {received}"
        return response

    def _on_pause_service(self, request, response):
        if not isinstance(self.clock, SimClock):
            response.success = False
            response.message = (f"pause is served in clock_mode sim only (this node runs in "
                                f"{self.clock_mode}"
                                + ("; time advances only by the step service)"
                                   if self.clock_mode == LOCKSTEP else ")"))
            return response
        t_ns = self.clock.set_paused(bool(request.data), self.queue)
        response.success = True
        response.message = (f"{'paused' if request.data else 'running'} at simulated "
                            f"t = {t_ns * 1e-9:.9f} s ({t_ns} ns)")
        self._log.info(response.message)
        return response

    def _on_reset_service(self, request, response):
        with self._state_lock:
            config = self._next_config
            pending = dict(self._pending)
        try:
            run = self._prepare_run(config)
        except Exception as exc:  # noqa: BLE001 - reported to the caller
            response.success = False
            response.message = f"reset failed: {exc}"
            self._log.error(response.message)
            return response
        if run.start_warning:
            self._log.warning(run.start_warning)
        cmd = self.queue.put(Reset(run=run, applied=pending))
        self._answer(cmd, response, RESET_REPLY_TIMEOUT_S, "reset")
        if self.loop.run is run:   # started (a failed recording is an error, not a no-reset)
            with self._state_lock:  # the held changes are in the new run's configuration now
                for key, value in pending.items():
                    if self._pending.get(key) == value:
                        del self._pending[key]
            if pending:
                response.message += "; applied: " + ", ".join(
                    f"{k} = {v!r}" for k, v in pending.items())
        return response

    # ================================================================= shutdown
    def shutdown_simulation(self, reason: str = "shutdown") -> None:
        """Stop the simulation thread and finish the current run's MCAP file (idempotent)."""
        loop = getattr(self, "loop", None)
        if loop is None:
            return
        if getattr(self, "fieldbus", None) is not None:
            self.fieldbus.close()
        if not self.context.ok():
            # after Ctrl-C the context is gone and the node's logger can no longer reach
            # /rosout; log the closing lines to the console only
            self._log = rclpy.logging.get_logger(self._log.name + "_shutdown")
            loop.log = loop.publisher.log = self._log
            if loop.run is not None and loop.run.recording is not None:
                loop.run.recording.log = self._log
        line = loop.shutdown(reason)
        if line:
            self._log.info(line)
        if getattr(self, "foxglove", None) is not None:
            loop.publisher.mirror = None
            self.foxglove.close()
            self.foxglove = None

    def destroy_node(self):
        self.shutdown_simulation("shutdown")
        return super().destroy_node()

    @property
    def fatal_error(self) -> str | None:
        return self._fatal

    @property
    def current_run(self):
        return self.loop.run


def install_signal_handlers() -> None:
    """SIGTERM ends the node as SIGINT does: by KeyboardInterrupt in the main thread.

    Call before ``rclpy.init``. rclpy's own SIGTERM handler (installed by ``rclpy.init``)
    wakes the executor by its signal guard condition and only then, from another thread, shuts
    the contexts down; the executor checks the context once when it wakes, so if it wakes
    first (a busy machine) it finds the context still up, waits again with no timeout, and no
    one wakes it: the node never exits. rclpy's handler calls the one it replaced, as it does
    for SIGINT (Python's KeyboardInterrupt); with this one installed first, the executor, woken
    by the guard condition, raises KeyboardInterrupt whatever the order inside rclpy."""
    signal.signal(signal.SIGTERM, signal.default_int_handler)


def spin(executor, parent: int = 0) -> None:
    """``executor.spin()``, but waking at least every SPIN_WAKE_S to look at the context.

    The node has no timers, so its executor waits for a service call, a message or a guard
    condition. A signal reaches it by rclpy's signal guard condition, and the contexts are
    shut down after that, from rclpy's handler thread; where the KeyboardInterrupt or
    the shutdown was not seen when the executor woke, it waited again with nothing left to
    wake it (seen on a loaded machine: SIGINT-ed nodes, their context shut down, that did
    not end within 30-60 s). Waking now and then, it raises the pending KeyboardInterrupt or
    sees the context gone (ExternalShutdownException) within SPIN_WAKE_S whatever the order.
    ``parent``: a process id (:func:`watched_parent`); when it has ended, so does this."""
    while executor.context.ok():
        executor.spin_once(timeout_sec=SPIN_WAKE_S)
        if parent and os.getppid() != parent:
            print("brake_sim_node: the process that started it has ended "
                  f"({EXIT_WITH_PARENT}): shutting down", file=sys.stderr)
            return


def main(args=None) -> int:
    """Console-script entry point ``brake_sim_node``."""
    argv = sys.argv[1:] if args is None else list(args)[1:]
    user_args = argv[:argv.index("--ros-args")] if "--ros-args" in argv else argv
    if "-h" in user_args or "--help" in user_args:
        from crane_brake_sim.ros.usage import usage_text

        print(usage_text(NODE_PARAMETERS))
        return 0
    parent = watched_parent()         # (first: its end during the start-up counts too)
    sys.setswitchinterval(SWITCH_INTERVAL_S)
    install_signal_handlers()
    rclpy.init(args=args)
    executor = SingleThreadedExecutor()
    node = None
    rc = 0
    try:
        node = BrakeSimNode()
        executor.add_node(node)
        spin(executor, parent)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (ConfigError, rclpy.exceptions.InvalidParameterValueException,
            rclpy.exceptions.InvalidParameterTypeException) as exc:
        print(f"brake_sim_node: invalid configuration: {exc}", file=sys.stderr)
        rc = 2
    except Exception:  # noqa: BLE001
        if rclpy.ok():
            raise
        # a signal shut the context down while the node was still starting up
    finally:
        if node is not None:
            if node.fatal_error:
                rc = 1
            node.destroy_node()
        executor.shutdown()
        try:
            rclpy.try_shutdown()
        except Exception:  # noqa: BLE001 - RCLError
            # after a signal, rclpy's handler thread shuts the context down too: between
            # try_shutdown's check and its own shutdown, that is "already shut down"
            if rclpy.ok():
                raise
    return rc


if __name__ == "__main__":
    sys.exit(main())
