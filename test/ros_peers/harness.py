"""Test harness for brake_sim_node: the node as a subprocess, an rclpy peer in the test process.

* :class:`NodeProcess` starts ``python -m crane_brake_sim.ros.node`` with its own
  ``ROS_DOMAIN_ID`` and ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``, logs to a file and stops
  it with a signal, returning the exit code.
* :class:`Peer` is a real rclpy participant on the same domain, in the test process (a
  separate process from the node, so everything goes over DDS): raw subscriptions that keep the
  CDR bytes and receive times of every telemetry message, the decoded status history, and
  helpers for services and the parameter services. Waits are on conditions (matched
  publishers and subscriptions, status contents), never fixed sleeps.
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Callable

import pytest

REPO_ROOT = Path(__file__).resolve().parents[2]
if str(REPO_ROOT) not in sys.path:
    sys.path.insert(0, str(REPO_ROOT))

import rclpy  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402
from rclpy.serialization import deserialize_message  # noqa: E402

from crane_brake_sim.ros import messages as M  # noqa: E402

NS = "/crane"


def ros_env(domain_id: int) -> dict[str, str]:
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(domain_id)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env["PYTHONPATH"] = os.pathsep.join(
        [str(REPO_ROOT)] + [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p])
    env.setdefault("RCUTILS_LOGGING_BUFFERED_STREAM", "0")
    return env


def wait_for(pred: Callable[[], Any], timeout: float, what: str = "condition",
             interval: float = 0.01):
    end = time.monotonic() + timeout
    while True:
        value = pred()
        if value:
            return value
        if time.monotonic() > end:
            raise AssertionError(f"timed out after {timeout:g} s waiting for {what}")
        time.sleep(interval)


class NodeProcess:
    def __init__(self, workdir: Path, domain_id: int, params: dict[str, Any] | None = None):
        self.workdir = Path(workdir)
        self.workdir.mkdir(parents=True, exist_ok=True)
        self.record_dir = self.workdir / "runs"
        self.log_path = self.workdir / "node.log"
        self.domain_id = domain_id
        args = [sys.executable, "-m", "crane_brake_sim.ros.node", "--ros-args",
                "-p", f"record_dir:={self.record_dir}"]
        for key, value in (params or {}).items():
            if isinstance(value, bool):
                value = "true" if value else "false"
            args += ["-p", f"{key}:={value}"]
        self._log = open(self.log_path, "w")
        self.proc = subprocess.Popen(args, env=ros_env(domain_id), cwd=self.workdir,
                                     stdout=self._log, stderr=subprocess.STDOUT)

    @property
    def alive(self) -> bool:
        return self.proc.poll() is None

    def log(self) -> str:
        if not self._log.closed:
            self._log.flush()
        return self.log_path.read_text(errors="replace")

    def stop(self, sig: int = signal.SIGINT, timeout: float = 20.0) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self._log.close()
        return self.proc.returncode

    def mcap_files(self) -> list[Path]:
        return sorted(self.record_dir.glob("*.mcap"))


@contextmanager
def running_node(workdir: Path, domain_id: int, params: dict[str, Any] | None = None):
    """A :class:`NodeProcess` for the duration of the block, stopped with SIGINT after it
    (if it is still running). For module-scoped ``node`` fixtures."""
    proc = NodeProcess(workdir, domain_id, params)
    try:
        yield proc
    finally:
        if proc.alive:
            proc.stop(signal.SIGINT)


@contextmanager
def matched_peer(node: NodeProcess, domain_id: int, timeout: float = 60.0):
    """A :class:`Peer` that sees the node's topics flowing (else AssertionError with the
    node's log), closed after the block. For module-scoped ``peer`` fixtures."""
    p = Peer(domain_id)
    try:
        p.wait_matched(timeout)
    except AssertionError:
        p.close()
        raise AssertionError("node did not come up; its log:\n" + node.log())
    try:
        yield p
    finally:
        p.close()


def node_and_peer_fixtures(name: str, domain_id: int, params: dict[str, Any] | None = None):
    """Module-scoped ``node`` and ``peer`` fixtures: one node process (working directory
    ``name`` under pytest's temporary root) and one peer matched to it. In a test module:
    ``node, peer = node_and_peer_fixtures("node_stop", DOMAIN_ID, {...})``."""

    @pytest.fixture(scope="module")
    def node(tmp_path_factory):
        with running_node(tmp_path_factory.mktemp(name), domain_id, params) as proc:
            yield proc

    @pytest.fixture(scope="module")
    def peer(node):
        with matched_peer(node, domain_id) as p:
            yield p

    return node, peer


class Peer:
    """An rclpy participant in the test process, spinning on its own thread."""

    SAMPLE_TYPES = {topic: M.TOPICS[topic][0] for topic in M.SAMPLE_TOPICS}

    def __init__(self, domain_id: int, name: str = "test_peer"):
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=domain_id)
        self.node = Node(name, context=self.ctx)
        self.lock = threading.Lock()
        self.raw: dict[str, list[tuple[int, bytes]]] = {t: [] for t in M.SAMPLE_TOPICS}
        self.statuses: list[dict[str, dict[str, str]]] = []
        self.status_stamps: list[int] = []    # header stamp of each status, in receive order
        self.status_messages: list[str] = []  # mechanism status messages
        qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        self._subs = []
        for topic, cls in self.SAMPLE_TYPES.items():
            self._subs.append(self.node.create_subscription(
                cls, f"{NS}/{topic}", self._raw_cb(topic), qos, raw=True))
        from diagnostic_msgs.msg import DiagnosticArray

        self._subs.append(self.node.create_subscription(
            DiagnosticArray, f"{NS}/status", self._on_status, QoSProfile(depth=100)))
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self._running = True
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    # ------------------------------------------------------------ spinning and callbacks
    def _spin(self):
        while self._running and self.ctx.ok():
            try:
                self.executor.spin_once(timeout_sec=0.05)
            except Exception:  # noqa: BLE001 - shutting down
                if not self._running:
                    return
                raise

    def _raw_cb(self, topic):
        store = self.raw[topic]

        def cb(data):
            store.append((time.time_ns(), bytes(data)))
        return cb

    def _on_status(self, msg):
        entry = {}
        for st in msg.status:
            entry[st.name.split(": ", 1)[-1]] = {kv.key: kv.value for kv in st.values}
            if st.name.endswith(": real-time"):
                entry["real-time"]["_message"] = st.message
                entry["real-time"]["_level"] = str(st.level[0] if isinstance(st.level, bytes)
                                                   else st.level)
            if st.name.endswith(": mechanism"):
                entry["mechanism"]["_message"] = st.message
        with self.lock:
            self.statuses.append(entry)
            self.status_stamps.append(M.stamp_ns(msg.header.stamp))

    # ------------------------------------------------------------ queries
    def last_status(self) -> dict[str, dict[str, str]]:
        with self.lock:
            return self.statuses[-1] if self.statuses else {}

    def status_value(self, group: str, key: str) -> str | None:
        return self.last_status().get(group, {}).get(key)

    def phases(self, run: int | None = None) -> list[str]:
        """Distinct consecutive phases seen on status (of one run)."""
        out: list[str] = []
        with self.lock:
            for st in self.statuses:
                if run is not None and st.get("real-time", {}).get("run") != str(run):
                    continue
                ph = st.get("mechanism", {}).get("phase")
                if ph and (not out or out[-1] != ph):
                    out.append(ph)
        return out

    def wait_status(self, pred: Callable[[dict], bool], timeout: float, what: str) -> dict:
        return wait_for(lambda: (lambda st: st if st and pred(st) else None)(self.last_status()),
                        timeout, what)

    def count(self, topic: str) -> int:
        return len(self.raw[topic])

    def decoded(self, topic: str, since: int = 0) -> list[tuple[int, Any]]:
        cls = self.SAMPLE_TYPES[topic]
        return [(t, deserialize_message(b, cls)) for t, b in self.raw[topic][since:]]

    def latest(self, topic: str, since_ns: int, timeout: float = 10.0):
        """The newest decoded message of ``topic`` stamped at or after ``since_ns`` (waits)."""
        cls = self.SAMPLE_TYPES[topic]

        def find():
            for _, data in reversed(self.raw[topic][-50:]):
                msg = deserialize_message(data, cls)
                if M.stamp_ns(msg.header.stamp) >= since_ns:
                    return msg
            return None
        return wait_for(find, timeout, f"{topic} stamped after {since_ns}")

    def wait_matched(self, timeout: float = 30.0) -> None:
        """Every telemetry topic has the node as publisher and has delivered a message."""
        def ready():
            for topic in M.SAMPLE_TOPICS + (M.STATUS_TOPIC,):
                if self.node.count_publishers(f"{NS}/{topic}") < 1:
                    return False
            return all(self.raw[t] for t in M.SAMPLE_TOPICS) and bool(self.statuses)
        wait_for(ready, timeout, "the node's topics to be discovered and flowing")

    # ------------------------------------------------------------ services, parameters
    def call(self, srv_type, name: str, request=None, timeout: float = 15.0):
        cli = self.node.create_client(srv_type, name)
        try:
            wait_for(cli.service_is_ready, timeout, f"service {name}")
            fut = cli.call_async(request if request is not None else srv_type.Request())
            wait_for(fut.done, timeout, f"response of {name}")
            return fut.result()
        finally:
            self.node.destroy_client(cli)

    def trigger(self, name: str, timeout: float = 15.0):
        from std_srvs.srv import Trigger

        return self.call(Trigger, f"{NS}/{name}", timeout=timeout)

    def set_parameters(self, values: dict[str, Any], node: str = f"{NS}/brake_sim_node"):
        from rcl_interfaces.srv import SetParametersAtomically
        from rclpy.parameter import Parameter

        req = SetParametersAtomically.Request()
        req.parameters = [Parameter(k, value=v).to_parameter_msg() for k, v in values.items()]
        return self.call(SetParametersAtomically, f"{node}/set_parameters_atomically", req).result

    def set_parameter(self, key: str, value: Any, node: str = f"{NS}/brake_sim_node"):
        from rcl_interfaces.srv import SetParameters
        from rclpy.parameter import Parameter

        req = SetParameters.Request()
        req.parameters = [Parameter(key, value=value).to_parameter_msg()]
        return self.call(SetParameters, f"{node}/set_parameters", req).results[0]

    def describe_parameters(self, names: list[str], node: str = f"{NS}/brake_sim_node"):
        from rcl_interfaces.srv import DescribeParameters

        req = DescribeParameters.Request()
        req.names = names
        return {d.name: d for d in
                self.call(DescribeParameters, f"{node}/describe_parameters", req).descriptors}

    def get_parameters(self, names: list[str], node: str = f"{NS}/brake_sim_node"):
        from rcl_interfaces.srv import GetParameters
        from rclpy.parameter import parameter_value_to_python

        req = GetParameters.Request()
        req.names = names
        res = self.call(GetParameters, f"{node}/get_parameters", req)
        return {n: parameter_value_to_python(v) for n, v in zip(names, res.values)}

    def close(self):
        if not self._running:
            return
        self._running = False
        self._thread.join(5.0)
        try:
            self.executor.shutdown()
            self.node.destroy_node()
        finally:
            rclpy.try_shutdown(context=self.ctx)


def run_peer_script(name: str, domain_id: int, *args: str, timeout: float = 60.0):
    """Run test/ros_peers/<name> in its own process; returns CompletedProcess (text)."""
    script = Path(__file__).resolve().parent / name
    return subprocess.run([sys.executable, str(script), *args], env=ros_env(domain_id),
                          capture_output=True, text=True, timeout=timeout)
