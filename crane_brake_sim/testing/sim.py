"""A lockstep brake_sim_node for a controller test: start it, step it, read it, stop it.

:class:`CraneSim` starts the node in a subprocess (its own ROS domain, ``clock_mode`` lockstep,
a temporary ``record_dir``, the given parameters or scenario file) and is the test's client:

    sim.step()                         # advance by lockstep_step_s; returns the new time (s)
    sim.step_until(lambda s: s.phase == "held", max_s=5.0)
    sim.latest("rope_force")           # the newest message of a telemetry topic
    sim.status()                       # {"mechanism": {...}, "real-time": {...}, ...}
    sim.stop()                         # the emergency stop (service; via="topic" publishes)
    sim.reset()
    sim.outcome()                      # braking time and distance, peaks, held, MCAP file

Why it is deterministic: the node answers a step only after it has published every sample up to
the new time; :meth:`step` then waits until those samples (and the status of that instant, if
one was published) have arrived here, so what a test reads after a step does not depend on how
busy the machine is. A command sent between two steps (the stop service, or a topic message
whose delivery the sender has waited for, as :meth:`stop` with ``via="topic"`` does) is applied
at the start of the next step.
"""
from __future__ import annotations

import re
import signal
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from crane_brake_sim.ros import messages as M
from crane_brake_sim.testing.harness import NS, NodeProcess, Peer, reserve_domain

#: how long a single step may take before the test fails (the node may be very busy)
STEP_TIMEOUT_S = 120.0
START_TIMEOUT_S = 120.0
_STEP_REPLY = re.compile(r"\((\d+) ns\); last sample (-?\d+) ns; status (-?\d+) ns")


def _number(text: str | None) -> float | None:
    try:
        return float(text) if text not in (None, "") else None
    except ValueError:
        return None


@dataclass
class Outcome:
    """What a run came to, from the node's status (summary values to 6 significant digits)."""

    phase: str
    held: bool
    stop_time_s: float | None
    stop_source: str
    braking_time_s: float | None
    braking_distance_m: float | None
    peak_rope_force_N: float | None
    dynamic_factor: float | None
    peak_shaft_torque_Nm: dict[str, float] = field(default_factory=dict)
    final_brake_torque_Nm: dict[str, float] = field(default_factory=dict)
    mcap_path: str = ""
    summary: dict[str, str] = field(default_factory=dict)   # every summary value on status
    outcome: str = ""          # held / runaway / load_dropped / rope_slack / overload ("": none yet)

    @classmethod
    def from_status(cls, status: dict[str, dict[str, str]]) -> "Outcome":
        mech = status.get("mechanism", {})
        rt = status.get("real-time", {})

        def per(prefix: str) -> dict[str, float]:
            return {k[len(prefix):]: float(v) for k, v in mech.items()
                    if k.startswith(prefix) and _number(v) is not None}

        phase = mech.get("phase", "")
        return cls(phase=phase, held=phase == "held",
                   stop_time_s=_number(mech.get("stop_time_s")),
                   stop_source=mech.get("stop_source", ""),
                   braking_time_s=_number(mech.get("braking_time_s")),
                   braking_distance_m=_number(mech.get("braking_distance_m")),
                   peak_rope_force_N=_number(mech.get("peak_rope_force_N")),
                   dynamic_factor=_number(mech.get("dynamic_factor")),
                   peak_shaft_torque_Nm=per("peak_shaft_torque_Nm."),
                   final_brake_torque_Nm=per("final_brake_torque_Nm."),
                   mcap_path=rt.get("mcap_file", ""), summary=dict(mech),
                   outcome=rt.get("outcome", "") or mech.get("outcome", ""))


class SimState:
    """What a :meth:`CraneSim.step_until` condition sees: the time, phase and latest messages."""

    def __init__(self, sim: "CraneSim"):
        self._sim = sim
        self.time_s = sim.time_s
        self.status = sim.status()
        self.phase = self.status.get("mechanism", {}).get("phase", "")

    def latest(self, topic: str):
        return self._sim.latest(topic)


class CraneSim:
    """brake_sim_node in lockstep in a subprocess, and the client that drives it."""

    def __init__(self, workdir: str | Path, params: dict[str, Any] | None = None, *,
                 scenario: str | Path | None = None, step_s: float | None = None,
                 namespace: str = NS, keep_messages: bool = True):
        self.workdir = Path(workdir)
        params = dict(params or {})
        params["clock_mode"] = "lockstep"
        if scenario is not None:
            params["config_file"] = str(Path(scenario).resolve())
        if step_s is not None:
            params["lockstep_step_s"] = float(step_s)
        if namespace.strip("/") != NS.strip("/"):
            params["__ns"] = namespace
        self._domain = reserve_domain()
        self.domain_id = self._domain.domain_id
        self.node = NodeProcess(self.workdir, self.domain_id, params)
        self.peer: Peer | None = None
        self.time_ns = 0
        self._stop_pub = None
        self._command_pubs: dict = {}
        self._closed = False
        try:
            self.peer = Peer(self.domain_id, "crane_sim_client", namespace=namespace,
                             keep=keep_messages)
            self._wait_ready()
        except BaseException:
            self.close()
            raise

    # ------------------------------------------------------------------ start / stop
    def _wait_ready(self) -> None:
        from std_srvs.srv import Trigger

        peer = self.peer
        end = time.monotonic() + START_TIMEOUT_S
        step = peer.client(Trigger, f"{peer.ns}/step")
        while not step.service_is_ready():
            if not self.node.alive:
                raise RuntimeError("brake_sim_node exited during start-up; its log:\n"
                                   + self.node.log())
            if time.monotonic() > end:
                raise RuntimeError(f"brake_sim_node not up within {START_TIMEOUT_S:g} s; its "
                                   "log:\n" + self.node.log())
            time.sleep(0.05)
        # A sample published before the node's writer matched this client's reader is not
        # delivered, and the node publishes only when stepped: wait until this side's readers
        # see the writers, then make a service round trip to the node (its discovery of this
        # participant's endpoints, announced together, is done by then).
        end = time.monotonic() + START_TIMEOUT_S
        while not all(sub.get_publisher_count() >= 1 for sub in peer.status_and_sample_subs()):
            if time.monotonic() > end:
                raise RuntimeError("the node's telemetry publishers were not discovered")
            time.sleep(0.02)
        peer.get_parameters(["publish_rate_hz"])

    def close(self) -> int | None:
        """Stop the node (SIGINT: it finishes its MCAP file) and the client; the exit code."""
        if self._closed:
            return None
        self._closed = True
        rc = None
        try:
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

    # ------------------------------------------------------------------ time
    @property
    def time_s(self) -> float:
        return self.time_ns * 1e-9

    def step(self, n: int = 1) -> float:
        """Advance simulated time by ``n`` steps; returns the new time in seconds once every
        sample up to it (and the status of the last instant with one) has arrived here."""
        for _ in range(int(n)):
            res = self.peer.trigger("step", timeout=STEP_TIMEOUT_S)
            if not res.success:
                raise RuntimeError(f"step failed: {res.message}")
            m = _STEP_REPLY.search(res.message)
            if m is None:
                raise RuntimeError(f"unexpected step reply: {res.message!r}")
            self.time_ns = int(m.group(1))
            self._wait_delivered(int(m.group(2)), int(m.group(3)))
        return self.time_s

    def _wait_delivered(self, sample_ns: int, status_ns: int) -> None:
        peer = self.peer

        def arrived() -> bool:
            return (all(peer.last_stamp[t] >= sample_ns for t in M.TELEMETRY_TOPICS)
                    and (status_ns < 0 or (peer.status_stamps
                                           and peer.status_stamps[-1] >= status_ns)))
        peer.wait_until(arrived, STEP_TIMEOUT_S,
                        f"the sample stamped {sample_ns} ns and the status {status_ns} ns")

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

    def run_for(self, seconds: float) -> float:
        """Step for ``seconds`` of simulated time (rounded up to whole steps)."""
        end_ns = self.time_ns + int(round(seconds * 1e9))
        while self.time_ns < end_ns:
            self.step()
        return self.time_s

    # ------------------------------------------------------------------ reading
    def latest(self, topic: str):
        """The newest received message of a telemetry topic, decoded."""
        from rclpy.serialization import deserialize_message

        with self.peer.lock:
            store = self.peer.raw[topic]
            data = store[-1][1] if store else None
        return None if data is None else deserialize_message(data, M.TOPICS[topic][0])

    def status(self) -> dict[str, dict[str, str]]:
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
            res = self.peer.trigger("trigger_emergency_stop", timeout=STEP_TIMEOUT_S)
            if not res.success:
                raise RuntimeError(f"emergency stop refused: {res.message}")
            return res.message
        if via != "topic":
            raise ValueError(f"via = {via!r}: must be 'service' or 'topic'")
        publish_and_wait_acked(self._stop_publisher(), True)
        return "published"

    def _stop_publisher(self):
        if self._stop_pub is None:
            from std_msgs.msg import Bool

            from crane_brake_sim.ros.topics import STOP_QOS

            self._stop_pub = self.peer.node.create_publisher(
                Bool, f"{self.peer.ns}/{M.EMERGENCY_STOP_TOPIC}", STOP_QOS)
            self.peer.wait_until(lambda: self._stop_pub.get_subscription_count() >= 1,
                                 START_TIMEOUT_S, "the node's emergency_stop subscription")
        return self._stop_pub

    def release_brake(self, brake: str, released: bool) -> None:
        """``brakes/<brake>/release``: False drops the brake, True lifts it; acts at the
        start of the next step (published and acknowledged by the node's reader)."""
        from std_msgs.msg import Bool

        publish_and_wait_acked(self._command_publisher(M.brake_release_topic(brake), Bool),
                               Bool(data=bool(released)))

    def speed_command(self, rpm: float) -> None:
        """``motor/speed_command`` (motor rpm, signed); acts at the start of the next step."""
        from std_msgs.msg import Float64

        publish_and_wait_acked(self._command_publisher(M.SPEED_COMMAND_TOPIC, Float64),
                               Float64(data=float(rpm)))

    def applied_actions(self) -> int:
        """How many actions (commands, faults) the node has applied in this run."""
        return int(self.status().get("real-time", {}).get("applied_actions", "0") or 0)

    def _command_publisher(self, topic: str, msg_type):
        pub = self._command_pubs.get(topic)
        if pub is None:
            from crane_brake_sim.ros.topics import COMMAND_QOS

            pub = self.peer.node.create_publisher(msg_type, f"{self.peer.ns}/{topic}",
                                                  COMMAND_QOS)
            self.peer.wait_until(lambda: pub.get_subscription_count() >= 1, START_TIMEOUT_S,
                                 f"the node's {topic} subscription")
            self._command_pubs[topic] = pub
        return pub

    def reset(self) -> str:
        """A new run from steady motion (simulated time 0 again)."""
        res = self.peer.trigger("reset", timeout=STEP_TIMEOUT_S)
        if not res.success:
            raise RuntimeError(f"reset failed: {res.message}")
        self.reset_client_view()
        return res.message

    def reset_client_view(self) -> None:
        """After a reset (by :meth:`reset` or a direct service call): time counts from 0."""
        self.time_ns = 0
        # every sample of the old run has arrived (each step waited for its samples), so
        # from here on stamps count from 0 again
        with self.peer.cond:
            for topic in self.peer.last_stamp:
                self.peer.last_stamp[topic] = -1
            self.peer.status_stamps.append(-1)

    def set_parameters(self, values: dict[str, Any]):
        return self.peer.set_parameters(values)


def publish_and_wait_acked(pub, data, timeout_s: float = 30.0) -> None:
    """Publish ``data`` (a message, or a bool for ``std_msgs/Bool``) and wait until every
    matched reader has acknowledged it (then the node takes it before any later request of
    the sender)."""
    from rclpy.duration import Duration
    from std_msgs.msg import Bool

    pub.publish(Bool(data=data) if isinstance(data, bool) else data)
    end = time.monotonic() + timeout_s
    while not pub.wait_for_all_acked(Duration(seconds=1)):
        if time.monotonic() > end:
            raise RuntimeError(f"{pub.topic_name}: the message was not acknowledged within "
                               f"{timeout_s:g} s")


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
