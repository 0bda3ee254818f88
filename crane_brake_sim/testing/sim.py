"""A lockstep brake_sim_node for a controller test: start it, step it, read it, stop it.

:class:`CraneSim` starts the node in a subprocess (its own ROS domain, ``clock_mode`` lockstep,
a temporary ``record_dir``, the given parameters or scenario file) and is the test's client:

    sim.step()                         # advance by lockstep_step_s; returns the new time (s)
    sim.step_until(lambda s: s.phase == "held", max_s=5.0)
    sim.wait_final(max_s=5.0)          # step until the outcome is final; the Outcome
    sim.latest("rope_force")           # the newest message of a topic of the node
    sim.status()                       # {"mechanism": {...}, "real-time": {...}, ...}
    sim.stop()                         # the emergency stop (service; via="topic" publishes)
    sim.release_brake("4", True); sim.speed_command(0.0); sim.sensor_fault("drum_encoder",
                                                                           "dropout")
    sim.attach(my_controller_node)     # matched both ways; each step waits until it has
                                       # taken the step's samples
    sim.reset()
    sim.outcome()                      # braking time and distance, peaks, final or not

Why it is deterministic: the node answers a step only after it has published every sample up to
the new time, and its reply names the last stamp of each topic (a sensor in dropout publishes
nothing: its topic's stamp stays), the last status and how many actions it applied; :meth:`step`
waits until exactly those have arrived here and every attached node has taken them. A command
sent between two steps (by this client or an attached node's publisher) is acknowledged by the
node's reader before the next step is requested, so it is applied at the start of that step;
the step reply's receipt counts confirm it. Every wait is on a condition, with a limit scaled by
``timeout_scale`` (:mod:`.timeouts`).
"""
from __future__ import annotations

import json
import re
import signal
import time
from pathlib import Path
from typing import Any, Callable

from crane_brake_sim.ros import messages as M
from crane_brake_sim.testing.attach import AttachedNode
from crane_brake_sim.testing.harness import NS, NodeProcess, Peer, reserve_domain
from crane_brake_sim.testing.outcome import Outcome, SimState, _number  # noqa: F401
from crane_brake_sim.testing.timeouts import Timeouts

_STEP_REPLY = re.compile(r"\((\d+) ns\); last sample (-?\d+) ns; status (-?\d+) ns")
_TOPICS = re.compile(r"; topics ([-\d,]*)")
_ACTIONS = re.compile(r"; actions (\d+)")
_REFUSED = re.compile(r"; refused (\d+)")
_RECEIVED = re.compile(r"; received (\S*)$")
SENSOR_FAULT_TOPIC = "sensor_fault"


class StepReply:
    """What the node's step reply says (see :meth:`CraneSim.step`)."""

    def __init__(self, message: str):
        m = _STEP_REPLY.search(message)
        if m is None:
            raise RuntimeError(f"unexpected step reply: {message!r}")
        self.message = message
        self.time_ns, self.sample_ns, self.status_ns = (int(g) for g in m.groups())
        t = _TOPICS.search(message)
        stamps = [int(x) for x in t.group(1).split(",") if x] if t else []
        #: relative topic -> stamp of its last published message (-1: none in this run)
        self.topic_stamps = dict(zip(M.TELEMETRY_TOPICS, stamps)) if stamps else {
            topic: self.sample_ns for topic in M.TELEMETRY_TOPICS}
        a = _ACTIONS.search(message)
        self.actions = int(a.group(1)) if a else 0
        r = _REFUSED.search(message)
        self.refused = int(r.group(1)) if r else 0
        r = _RECEIVED.search(message)
        self.received: dict[str, int] = {}
        for item in (r.group(1).split(",") if r and r.group(1) else []):
            topic, _, n = item.rpartition("=")
            self.received[topic] = int(n)


class CraneSim:
    """brake_sim_node in lockstep in a subprocess, and the client that drives it."""

    def __init__(self, workdir: str | Path, params: dict[str, Any] | None = None, *,
                 scenario: str | Path | None = None, step_s: float | None = None,
                 namespace: str = NS, keep_messages: bool = True,
                 timeout_scale: float | None = None):
        self.workdir = Path(workdir)
        self.timeouts = Timeouts.resolve(timeout_scale)
        params = dict(params or {})
        params["clock_mode"] = "lockstep"
        # the node waits as long for its simulation thread as this client for a step
        params.setdefault("reply_timeout_s", self.timeouts.step)
        if scenario is not None:
            params["config_file"] = str(Path(scenario).resolve())
        if step_s is not None:
            params["lockstep_step_s"] = float(step_s)
        if namespace.strip("/") != NS.strip("/"):
            params["__ns"] = namespace
        self.namespace = "/" + namespace.strip("/")
        self._domain = reserve_domain()
        self.domain_id = self._domain.domain_id
        self.node = NodeProcess(self.workdir, self.domain_id, params)
        self.peer: Peer | None = None
        #: simulated time of the last step, integer nanoseconds (``time_s`` in seconds)
        self.time_ns = 0
        self.last_reply: StepReply | None = None
        self._stop_pub = None
        self._command_pubs: dict = {}
        self._sent: dict[str, int] = {}          # full topic -> messages this client sent
        self._attached: dict[int, AttachedNode] = {}
        self._actions: list[tuple[int, bytes]] = []   # applied_actions, as received
        self._actions_base = 0                   # index of this run's first action
        self._closed = False
        try:
            self.peer = Peer(self.domain_id, "crane_sim_client", namespace=namespace,
                             keep=keep_messages)
            self.peer.call_timeout_s = self.timeouts.service
            self._subscribe_actions()
            self._wait_ready()
        except BaseException:
            self.close()
            raise

    # ------------------------------------------------------------------ start / stop
    def _subscribe_actions(self) -> None:
        from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
        from std_msgs.msg import String

        peer = self.peer

        def on_action(data):
            with peer.cond:
                self._actions.append((time.time_ns(), bytes(data)))
                peer.cond.notify_all()

        self._actions_sub = peer.node.create_subscription(
            String, f"{peer.ns}/{M.APPLIED_ACTIONS_TOPIC}", on_action,
            QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE),
            raw=True)

    def _fail(self, what: str) -> RuntimeError:
        return RuntimeError(f"{what} {self.timeouts.note()}; the node's log:\n"
                            + self.node.log())

    def _wait_ready(self) -> None:
        from std_srvs.srv import Trigger

        peer = self.peer
        limit = self.timeouts.start
        end = time.monotonic() + limit
        step = peer.client(Trigger, f"{peer.ns}/step")
        while not step.service_is_ready():
            if not self.node.alive:
                raise RuntimeError("brake_sim_node exited during start-up; its log:\n"
                                   + self.node.log())
            if time.monotonic() > end:
                raise self._fail(f"brake_sim_node not up within {limit:g} s")
            time.sleep(0.05)
        # A sample published before the node's writer matched this client's reader is not
        # delivered, and the node publishes only when stepped: wait until both sides of every
        # reader of this client are matched (this side, then the node's endpoints service).
        readers = [*peer.status_and_sample_subs(), self._actions_sub]
        while not all(sub.get_publisher_count() >= 1 for sub in readers):
            if time.monotonic() > end:
                raise self._fail("the node's telemetry publishers were not discovered within "
                                 f"{limit:g} s")
            time.sleep(0.02)
        self._wait_node_side({sub.topic_name: 1 for sub in readers}, {}, end, "this client")

    def close(self) -> int | None:
        """Stop the node (SIGINT: it finishes its MCAP file) and the client; the exit code.
        Attached nodes on the client's :attr:`context` are destroyed with it (a node left
        alive keeps its DDS readers, which a later node on the same domain would match)."""
        if self._closed:
            return None
        self._closed = True
        rc = None
        try:
            for att in list(self._attached.values()):
                att.detach()
                if self.peer is not None and att.node.context is self.peer.ctx:
                    try:
                        self.peer.executor.remove_node(att.node)
                    except Exception:  # noqa: BLE001 - not in this executor
                        pass
                    att.node.destroy_node()
            self._attached.clear()
            if self.peer is not None:
                self.peer.close()
        finally:
            if self.node is not None:
                rc = self.node.stop(signal.SIGINT)
            self._domain.release()
        return rc

    def __enter__(self) -> "CraneSim":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    @property
    def context(self):
        """The client's rclpy context: create your node with ``context=sim.context`` and
        :meth:`attach` it (the client's executor then spins it)."""
        return self.peer.ctx

    # ------------------------------------------------------------------ the node's side
    def endpoints(self) -> dict[str, dict[str, int]]:
        """The node's matched counts: ``{"publishers": {topic: readers}, "subscriptions":
        {topic: writers}}`` (service ``endpoints``)."""
        res = self.peer.trigger("endpoints")
        if not res.success:
            raise RuntimeError(f"endpoints failed: {res.message}")
        return json.loads(res.message)

    def _wait_node_side(self, readers: dict[str, int], writers: dict[str, int], end: float,
                        who: str) -> None:
        """Until the node's writers have at least ``readers[topic]`` matched readers and its
        readers ``writers[topic]`` matched writers."""
        while True:
            ep = self.endpoints()
            short = [f"the node's writer of {t} has {ep['publishers'].get(t, 0)} of {n} readers"
                     for t, n in readers.items() if ep["publishers"].get(t, 0) < n]
            short += [f"the node's reader of {t} has {ep['subscriptions'].get(t, 0)} of {n} "
                      "writers" for t, n in writers.items()
                      if ep["subscriptions"].get(t, 0) < n]
            if not short:
                return
            if time.monotonic() > end:
                raise self._fail(f"{who} not matched with the node: " + "; ".join(short))
            time.sleep(0.02)

    # ------------------------------------------------------------------ attached nodes
    def attach(self, node, *, spin: bool | None = None) -> AttachedNode:
        """Take ``node`` (your controller, an rclpy Node) into the lockstep: returns once its
        subscriptions to the node's topics and its publishers on the topics the node subscribes
        to (its other endpoints are left alone) are matched with the node's, on both sides. From then on every :meth:`step` waits
        until ``node`` has taken the step's samples (its callbacks returned) and, before the
        next step, until the node's reader has acknowledged what ``node`` published.

        ``spin``: add ``node`` to this client's executor (default: if it has no executor yet
        and shares :attr:`context`). Create the node's endpoints before attaching it."""
        att = self._attached.get(id(node))
        if att is None:
            ep = self.endpoints()   # the crane node's topics: only endpoints on them count
            att = AttachedNode(node, self.peer.ns, self.peer.cond,
                               node_publishes=set(ep["publishers"]),
                               node_subscribes=set(ep["subscriptions"]))
            self._attached[id(node)] = att
            if spin is None:
                spin = node.executor is None and node.context is self.peer.ctx
            if spin:
                self.peer.executor.add_node(node)
        end = time.monotonic() + self.timeouts.match
        while att.unmatched_here():
            if time.monotonic() > end:
                raise self._fail(f"{node.get_name()} not matched: "
                                 + "; ".join(att.unmatched_here()))
            time.sleep(0.02)
        self._wait_node_side(*self._expected_counts(), end, node.get_name())
        return att

    def detach(self, node) -> None:
        """Undo :meth:`attach` (the node keeps spinning where it is)."""
        att = self._attached.pop(id(node), None)
        if att is not None:
            att.detach()

    def _expected_counts(self) -> tuple[dict[str, int], dict[str, int]]:
        """Readers and writers this process has on each of the node's topics."""
        readers: dict[str, int] = {sub.topic_name: 1 for sub in
                                   [*self.peer.status_and_sample_subs(), self._actions_sub]}
        writers: dict[str, int] = {pub.topic_name: 1 for pub in self._own_publishers()}
        for att in self._attached.values():
            for topic in att.subscriptions:
                readers[topic] = readers.get(topic, 0) + 1
            for topic in att.publishers:
                writers[topic] = writers.get(topic, 0) + 1
        return readers, writers

    def _own_publishers(self) -> list:
        return [p for p in [self._stop_pub, *self._command_pubs.values()] if p is not None]

    def wait_seen(self, node, upto_ns: int | None = None) -> None:
        """Wait until ``node`` (attached) has taken, on each of its subscriptions to the
        node's telemetry and status, the last message the node published up to ``upto_ns``
        (default: the last step). :meth:`step` does this for every attached node."""
        att = self._attached.get(id(node))
        if att is None:
            raise ValueError(f"{node.get_name()} is not attached (CraneSim.attach)")
        self._wait_taken([att], upto_ns)

    def _wait_taken(self, atts: list[AttachedNode], upto_ns: int | None) -> None:
        reply = self.last_reply
        if reply is None:
            return
        want: list[tuple[AttachedNode, str, int]] = []
        for att in atts:
            for topic in att.subscriptions:
                rel = att.relative(topic)
                if rel in reply.topic_stamps:
                    stamp = reply.topic_stamps[rel]
                elif rel == M.STATUS_TOPIC:
                    stamp = reply.status_ns
                else:
                    continue   # (applied_actions, commands: no stamp to wait for)
                if upto_ns is not None and stamp > upto_ns:
                    stamp = upto_ns   # (the last published up to upto_ns is at or before it)
                if stamp >= 0:
                    want.append((att, topic, stamp))
        if want:
            self.peer.wait_until(
                lambda: all(att.seen[t] >= s for att, t, s in want), self.timeouts.seen,
                "the attached nodes to take the step's messages ("
                + ", ".join(f"{a.node.get_name()}: {t} stamped {s} ns" for a, t, s in want)
                + f") {self.timeouts.note()}")

    # ------------------------------------------------------------------ time
    @property
    def time_s(self) -> float:
        return self.time_ns * 1e-9

    def step(self, n: int = 1) -> float:
        """Advance simulated time by ``n`` steps; returns the new time in seconds once every
        message the node published up to it (each topic's last sample, the status of the last
        instant with one, the applied actions) has arrived here and every attached node has
        taken them. Commands sent before are acknowledged first (applied at the step's start)."""
        for _ in range(int(n)):
            sent = self._flush_commands()
            res = self.peer.trigger("step", timeout=self.timeouts.step * 1.25)
            if not res.success:
                raise RuntimeError(f"step failed: {res.message}")
            reply = StepReply(res.message)
            self._check_received(reply, sent)
            self.time_ns = reply.time_ns
            self.last_reply = reply
            self._wait_delivered(reply)
            if self._attached:
                self._wait_taken(list(self._attached.values()), None)
        return self.time_s

    def _flush_commands(self) -> dict[str, int]:
        """Every command published since the last step acknowledged by the node's reader;
        the messages sent per topic from this process up to now."""
        pubs = []
        with self.peer.cond:
            sent = dict(self._sent)
            for att in self._attached.values():
                pubs.extend(att.unacked)
                att.unacked.clear()
                for topic, n in att.sent.items():
                    sent[topic] = sent.get(topic, 0) + n
        for pub in pubs:
            wait_acked(pub, self.timeouts.command, self.timeouts.note())
        return sent

    def _check_received(self, reply: StepReply, sent: dict[str, int]) -> None:
        """The node's receipt counts against what was sent from this process before the step:
        a command that did not arrive before it fails the test here instead of going missing
        (or acting a step late)."""
        lost = [f"{t}: sent {n}, the node had {reply.received.get(self._rel(t), 0)}"
                for t, n in sent.items()
                if self._rel(t) in reply.received and reply.received[self._rel(t)] < n]
        if lost:
            raise RuntimeError("commands lost before the step: " + "; ".join(lost))

    def _rel(self, topic: str) -> str:
        return topic[len(self.peer.ns) + 1:] if topic.startswith(self.peer.ns + "/") else topic

    def _wait_delivered(self, reply: StepReply) -> None:
        peer = self.peer
        want = [(t, s) for t, s in reply.topic_stamps.items() if s >= 0]
        status_ns = reply.status_ns
        actions = self._actions_base + reply.actions

        def arrived() -> bool:
            return (all(peer.last_stamp[t] >= s for t, s in want)
                    and (status_ns < 0 or (peer.status_stamps
                                           and peer.status_stamps[-1] >= status_ns))
                    and len(self._actions) >= actions)
        peer.wait_until(arrived, self.timeouts.step,
                        "the step's messages ("
                        + ", ".join(f"{t} stamped {s} ns" for t, s in want)
                        + f", the status stamped {status_ns} ns, {reply.actions} actions) "
                        + self.timeouts.note())

    def step_until(self, condition: Callable[[SimState], bool], *, max_s: float,
                   steps_per_check: int = 1) -> bool:
        """Step until ``condition(state)`` holds or ``max_s`` simulated seconds have passed
        (from now); returns whether it held."""
        end_ns = self.time_ns + int(round(max_s * 1e9))
        while True:
            if condition(SimState(self)):
                return True
            if self.time_ns >= end_ns:
                return False
            self.step(steps_per_check)

    def wait_final(self, max_s: float = 10.0) -> Outcome:
        """Step until the outcome is final (:attr:`Outcome.final`) or ``max_s`` simulated
        seconds have passed; the outcome then (check ``.final``: False if it was not)."""
        self.step_until(lambda s: s.outcome.final, max_s=max_s)
        return self.outcome()

    def run_for(self, seconds: float) -> float:
        """Step for ``seconds`` of simulated time (rounded up to whole steps)."""
        end_ns = self.time_ns + int(round(seconds * 1e9))
        while self.time_ns < end_ns:
            self.step()
        return self.time_s

    # ------------------------------------------------------------------ reading
    def latest(self, topic: str):
        """The newest received message of a topic of the node (telemetry, sensors,
        ``status``, ``applied_actions``), decoded; None if none has arrived yet."""
        from rclpy.serialization import deserialize_message

        if topic == M.APPLIED_ACTIONS_TOPIC:
            with self.peer.lock:
                data = self._actions[-1][1] if len(self._actions) > self._actions_base else None
            return None if data is None else deserialize_message(data, M.TOPICS[topic][0])
        if topic == M.STATUS_TOPIC:
            raise ValueError("status: use status() (decoded) or peer.statuses")
        if topic not in self.peer.raw:
            raise KeyError(f"{topic!r} is not a topic of the node; topics: "
                           + ", ".join((*M.TELEMETRY_TOPICS, M.APPLIED_ACTIONS_TOPIC)))
        with self.peer.lock:
            store = self.peer.raw[topic]
            data = store[-1][1] if store else None
        return None if data is None else deserialize_message(data, M.TOPICS[topic][0])

    def actions(self) -> list[dict[str, Any]]:
        """The actions applied in this run (``applied_actions``: type, t_s, source, ...)."""
        from rclpy.serialization import deserialize_message
        from std_msgs.msg import String

        with self.peer.lock:
            datas = [d for _, d in self._actions[self._actions_base:]]
        return [json.loads(deserialize_message(d, String).data) for d in datas]

    def status(self) -> dict[str, dict[str, str]]:
        """The last status: ``{"mechanism": {...}, "real-time": {...}, "brake <name>": ...}``."""
        return self.peer.last_status()

    def outcome(self) -> Outcome:
        return Outcome.from_status(self.status())

    @property
    def mcap_files(self) -> list[Path]:
        return self.node.mcap_files()

    # ------------------------------------------------------------------ commands
    def stop(self, via: str = "service") -> str:
        """The emergency stop, applied at the start of the next step; the node's answer (for
        ``via="topic"``: once the node's reader has the message)."""
        if via == "service":
            res = self.peer.trigger("trigger_emergency_stop")
            if not res.success:
                raise RuntimeError(f"emergency stop refused: {res.message}")
            return res.message
        if via != "topic":
            raise ValueError(f"via = {via!r}: must be 'service' or 'topic'")
        self._publish(self._stop_publisher(), True)
        return "published"

    def _stop_publisher(self):
        if self._stop_pub is None:
            from std_msgs.msg import Bool

            from crane_brake_sim.ros.topics import STOP_QOS

            self._stop_pub = self._matched_publisher(Bool, M.EMERGENCY_STOP_TOPIC, STOP_QOS)
        return self._stop_pub

    def release_brake(self, brake: str, released: bool) -> None:
        """``brakes/<brake>/release``: False drops the brake, True lifts it; acts at the
        start of the next step (published and acknowledged by the node's reader)."""
        from std_msgs.msg import Bool

        self._publish(self._command_publisher(M.brake_release_topic(brake), Bool),
                      Bool(data=bool(released)))

    def speed_command(self, rpm: float) -> None:
        """``motor/speed_command`` (motor rpm, signed); acts at the start of the next step."""
        from std_msgs.msg import Float64

        self._publish(self._command_publisher(M.SPEED_COMMAND_TOPIC, Float64),
                      Float64(data=float(rpm)))

    def drive_takeover(self) -> None:
        """``motor/drive_takeover`` (brake-failure takeover): after a stop the drive is enabled
        again, holds the load at zero speed (outcome ``drive_holding``) and takes speed
        commands up to ``drive.creep_speed_rpm`` (outcome ``drive_creeping``); acts at the start
        of the next step. Refused before the stop, while the drive still has power, and as a
        repeat."""
        from std_msgs.msg import Bool

        self._publish(self._command_publisher(M.DRIVE_TAKEOVER_TOPIC, Bool), Bool(data=True))

    def sensor_fault(self, sensor: str, mode: str, value: float = 0.0) -> None:
        """A live sensor fault (``sensor_fault``): ``mode`` stuck, dropout, bias (``value``
        in the sensor's unit) or none (recovered), from the next step's first sample on."""
        from std_msgs.msg import String

        self._publish(self._command_publisher(SENSOR_FAULT_TOPIC, String), String(
            data=json.dumps({"sensor": sensor, "mode": mode, "value": float(value)})))

    def applied_actions(self) -> int:
        """How many actions (commands, faults) the node has applied in this run, as of the
        last step (its reply; before the first step: the last status)."""
        if self.last_reply is not None:
            return self.last_reply.actions
        return int(self.status().get("real-time", {}).get("applied_actions", "0") or 0)

    def refused_actions(self) -> int:
        """How many commands the node refused in this run, as of the last step (the reasons:
        ``last_refused`` on status, ``refused`` in the run record)."""
        if self.last_reply is not None:
            return self.last_reply.refused
        return int(self.status().get("real-time", {}).get("refused_actions", "0") or 0)

    def _publish(self, pub, msg) -> None:
        from std_msgs.msg import Bool

        pub.publish(Bool(data=msg) if isinstance(msg, bool) else msg)
        self._sent[pub.topic_name] = self._sent.get(pub.topic_name, 0) + 1
        wait_acked(pub, self.timeouts.command, self.timeouts.note())

    def _command_publisher(self, topic: str, msg_type):
        pub = self._command_pubs.get(topic)
        if pub is None:
            from crane_brake_sim.ros.topics import COMMAND_QOS

            pub = self._matched_publisher(msg_type, topic, COMMAND_QOS)
            self._command_pubs[topic] = pub
        return pub

    def _matched_publisher(self, msg_type, topic: str, qos):
        """A publisher of this client, matched on both sides with the node's reader."""
        pub = self.peer.node.create_publisher(msg_type, f"{self.peer.ns}/{topic}", qos)
        end = time.monotonic() + self.timeouts.match
        self.peer.wait_until(lambda: pub.get_subscription_count() >= 1, self.timeouts.match,
                             f"the node's {topic} subscription {self.timeouts.note()}")
        others = sum(topic_ in att.publishers for att in self._attached.values()
                     for topic_ in [pub.topic_name])
        self._wait_node_side({}, {pub.topic_name: 1 + others}, end,
                             f"this client's {topic} publisher")
        return pub

    def reset(self) -> str:
        """A new run from steady motion (simulated time 0 again)."""
        res = self.peer.trigger("reset")
        if not res.success:
            raise RuntimeError(f"reset failed: {res.message}")
        self.reset_client_view()
        return res.message

    def reset_client_view(self) -> None:
        """After a reset (by :meth:`reset` or a direct service call): time counts from 0."""
        self.time_ns = 0
        self.last_reply = None
        # every sample of the old run has arrived (each step waited for its samples), so
        # from here on stamps count from 0 again
        with self.peer.cond:
            for topic in self.peer.last_stamp:
                self.peer.last_stamp[topic] = -1
            self.peer.status_stamps.append(-1)
            self._actions_base = len(self._actions)
            for att in self._attached.values():
                att.reset_seen()

    def set_parameters(self, values: dict[str, Any]):
        return self.peer.set_parameters(values)


def wait_acked(pub, timeout_s: float, note: str = "") -> None:
    """Wait until every matched reader of ``pub`` has acknowledged what it published."""
    from rclpy.duration import Duration

    end = time.monotonic() + timeout_s
    while not pub.wait_for_all_acked(Duration(seconds=1)):
        if time.monotonic() > end:
            raise RuntimeError(f"{pub.topic_name}: not acknowledged within {timeout_s:g} s "
                               + note)


def publish_and_wait_acked(pub, data, timeout_s: float = 60.0) -> None:
    """Publish ``data`` (a message, or a bool for ``std_msgs/Bool``) and wait until every
    matched reader has acknowledged it (then the node takes it before any later request of
    the sender). Wait for a matched reader first: with none, there is nothing to wait for."""
    from std_msgs.msg import Bool

    pub.publish(Bool(data=data) if isinstance(data, bool) else data)
    wait_acked(pub, timeout_s)


def module_fixtures(name: str, params: dict[str, Any] | None = None, *, first_step: bool = False):
    """Module-scoped ``sim``, ``node`` and ``peer`` fixtures: one lockstep node (working
    directory ``name`` under pytest's temporary root) for a whole test module. With
    ``first_step`` the fixture steps once, so that each later step publishes one sample.
    In a test module: ``sim, node, peer = module_fixtures("node_stop", {...})``."""
    import pytest

    @pytest.fixture(scope="module")
    def sim(tmp_path_factory):
        with CraneSim(tmp_path_factory.mktemp(name), params) as s:
            if first_step:
                s.step()
            yield s

    @pytest.fixture(scope="module")
    def node(sim):
        return sim.node

    @pytest.fixture(scope="module")
    def peer(sim):
        return sim.peer

    return sim, node, peer
