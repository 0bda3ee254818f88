"""Test harness for brake_sim_node: the node as a subprocess, an rclpy peer in the test process.

* :func:`reserve_domain` gives a test its own ``ROS_DOMAIN_ID``, free among all processes of
  this machine that use it (a lock file per domain), so that test runs side by side do not see
  each other's nodes.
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

import fcntl
import os
import shutil
import signal
import struct
import tempfile
import subprocess
import sys
import threading
import time
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Callable

import pytest

import rclpy
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message

from crane_brake_sim.process import EXIT_WITH_PARENT
from crane_brake_sim.ros import messages as M
from crane_brake_sim.testing.timeouts import wait_on_condition
from crane_brake_sim.ros.topics import use_fast_ack_profile

# Short heartbeats for this process's participants and the nodes it starts (they inherit the
# environment): an acknowledged command costs milliseconds, not the default 3 s heartbeat
# period. Before any participant exists: Fast DDS reads the file once, at the first.
use_fast_ack_profile()

NS = "/crane"
#: the package's parent directory: the node subprocess imports this very package
PACKAGE_PARENT = Path(__file__).resolve().parents[2]
#: ROS_DOMAIN_IDs handed out to tests (0..101 is the range safe on every platform)
DOMAIN_RANGE = range(1, 102)
_LOCK_DIR = Path(tempfile.gettempdir()) / "crane_brake_sim_ros_domains"


class DomainReservation:
    """A ROS domain held by this process (a locked file) until :meth:`release`."""

    def __init__(self, domain_id: int, fd: int):
        self.domain_id = domain_id
        self._fd = fd

    def release(self) -> None:
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1


_reservations = 0   # reservations made by this process so far


def reserve_domain(start: int | None = None) -> DomainReservation:
    """A ROS domain that no other process on this machine has reserved.

    Each reservation of a process starts the search one domain further on: a domain released
    by a test is not the next test's, so a participant the earlier test left behind (a node
    never destroyed keeps its readers, and a reliable KEEP_ALL writer of the next node would
    wait for them for ever) does not meet the next test's node."""
    global _reservations
    _LOCK_DIR.mkdir(parents=True, exist_ok=True)
    ids = list(DOMAIN_RANGE)
    if start is None:
        start = os.getpid() + _reservations
        _reservations += 1
    first = start % len(ids)
    for domain_id in ids[first:] + ids[:first]:
        fd = os.open(_LOCK_DIR / f"{domain_id}.lock", os.O_CREAT | os.O_RDWR, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            continue
        return DomainReservation(domain_id, fd)
    raise RuntimeError(f"no free ROS domain in {DOMAIN_RANGE} (lock files in {_LOCK_DIR})")


def ros_env(domain_id: int) -> dict[str, str]:
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(domain_id)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    use_fast_ack_profile(env)
    env["PYTHONPATH"] = os.pathsep.join(
        [str(PACKAGE_PARENT)] + [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p])
    env.setdefault("RCUTILS_LOGGING_BUFFERED_STREAM", "0")
    # a node started with this ends when this process does, cleanup or not (ros/node.py)
    env[EXIT_WITH_PARENT] = str(os.getpid())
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


def stop_process(proc: subprocess.Popen, log, sig: int = signal.SIGINT,
                 timeout: float = 60.0) -> int:
    """Send ``sig`` to a node process and wait up to ``timeout`` s for it to end; one that does
    not end has its stacks dumped into ``log`` (dump_stacks) and is killed. Closes ``log``;
    returns the exit status."""
    if proc.poll() is None:
        proc.send_signal(sig)
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            dump_stacks(proc, log)
            proc.kill()
            proc.wait()
    log.close()
    return proc.returncode


def dump_stacks(proc: subprocess.Popen, log) -> None:
    """A node that does not end when signalled: its threads' Python and native stacks
    into its open log file (py-spy, where installed), so that the failure says where it
    hangs. Call before killing it."""
    beside = Path(sys.executable).with_name("py-spy")  # (the venv's, not on PATH)
    spy = str(beside) if beside.exists() else shutil.which("py-spy")
    if spy is None:
        return
    try:
        out = subprocess.run([spy, "dump", "--native", "--pid", str(proc.pid)],
                             capture_output=True, text=True, timeout=60)
        log.write("\n--- the node did not end: py-spy dump ---\n" + out.stdout + out.stderr)
        log.flush()
    except (OSError, subprocess.SubprocessError):
        pass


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

    def stop(self, sig: int = signal.SIGINT, timeout: float = 60.0) -> int:
        return stop_process(self.proc, self._log, sig, timeout)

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
def matched_peer(node: NodeProcess, timeout: float = 60.0, *, namespace: str = NS):
    """A :class:`Peer` that sees the node's topics flowing (else AssertionError with the
    node's log), closed after the block. For module-scoped ``peer`` fixtures."""
    p = Peer(node.domain_id, namespace=namespace)
    try:
        p.wait_matched(timeout)
    except AssertionError:
        p.close()
        raise AssertionError("node did not come up; its log:\n" + node.log())
    try:
        yield p
    finally:
        p.close()


def node_and_peer_fixtures(name: str, params: dict[str, Any] | None = None):
    """Module-scoped ``node`` and ``peer`` fixtures: one node process on a ROS domain of its own
    (working directory ``name`` under pytest's temporary root) and one peer matched to it. In a
    test module: ``node, peer = node_and_peer_fixtures("node_stop", {...})``; the domain is
    ``node.domain_id``."""

    @pytest.fixture(scope="module")
    def node(tmp_path_factory):
        domain = reserve_domain()
        try:
            with running_node(tmp_path_factory.mktemp(name), domain.domain_id, params) as proc:
                yield proc
        finally:
            domain.release()

    @pytest.fixture(scope="module")
    def peer(node):
        with matched_peer(node) as p:
            yield p

    return node, peer


def header_stamp_ns(data: bytes) -> int:
    """Header stamp of a CDR-encoded stamped message (the header is its first field: after the
    4-byte encapsulation, int32 sec and uint32 nanosec), without deserializing it."""
    sec, nanosec = struct.unpack_from("<iI", data, 4)
    return sec * 1_000_000_000 + nanosec


class Peer:
    """An rclpy participant in the test process, spinning on its own thread."""

    SAMPLE_TYPES = {topic: M.TOPICS[topic][0] for topic in M.TELEMETRY_TOPICS}

    def __init__(self, domain_id: int, name: str = "test_peer", *, namespace: str = NS,
                 keep: bool = True, telemetry: bool = True):
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=domain_id)
        self.node = Node(name, context=self.ctx)
        self.ns = namespace.rstrip("/")
        self.lock = threading.Lock()
        self.cond = threading.Condition(self.lock)   # notified on every message
        self.keep = keep                             # keep every raw message (else the last)
        self.raw: dict[str, list[tuple[int, bytes]]] = {t: [] for t in M.TELEMETRY_TOPICS}
        self.received: dict[str, int] = {t: 0 for t in M.TELEMETRY_TOPICS}
        self.last_stamp: dict[str, int] = {t: -1 for t in M.TELEMETRY_TOPICS}
        self.statuses: list[dict[str, dict[str, str]]] = []
        self.status_stamps: list[int] = []    # header stamp of each status, in receive order
        self.clock_ns = -1                    # the latest /clock
        self._clients: dict[str, Any] = {}
        #: limit of a service call that names none (CraneSim scales it: timeout_scale)
        self.call_timeout_s = 15.0
        # lossless: reliable, every sample kept until the callback took it
        qos = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE)
        self._subs = []
        for topic, cls in self.SAMPLE_TYPES.items():
            if telemetry:   # (False: status and /clock only)
                self._subs.append(self.node.create_subscription(
                    cls, f"{self.ns}/{topic}", self._raw_cb(topic), qos, raw=True))
        from diagnostic_msgs.msg import DiagnosticArray
        from rosgraph_msgs.msg import Clock

        self._subs.append(self.node.create_subscription(
            DiagnosticArray, f"{self.ns}/status", self._on_status, qos))
        self._subs.append(self.node.create_subscription(
            Clock, "/clock", self._on_clock, QoSProfile(depth=10)))
        from rclpy.experimental import EventsExecutor
        self.executor = EventsExecutor(context=self.ctx)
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

    def status_and_sample_subs(self) -> list:
        return self._subs[:len(M.TELEMETRY_TOPICS) + 1]

    def _raw_cb(self, topic):
        store = self.raw[topic]

        def cb(data):
            data = bytes(data)
            with self.cond:
                if self.keep:
                    store.append((time.time_ns(), data))
                else:
                    store[:] = [(time.time_ns(), data)]
                self.received[topic] += 1
                self.last_stamp[topic] = header_stamp_ns(data)
                self.cond.notify_all()
        return cb

    def _on_clock(self, msg):
        with self.cond:
            self.clock_ns = M.stamp_ns(msg.clock)
            self.cond.notify_all()

    def wait_until(self, pred: Callable[[], Any], timeout: float, what: str):
        """Wait, woken by every message, until ``pred()`` (called under the lock) is true."""
        return wait_on_condition(self.cond, pred, timeout, what)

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
        with self.cond:
            self.statuses.append(entry)
            self.status_stamps.append(M.stamp_ns(msg.header.stamp))
            self.cond.notify_all()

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
        return self.received[topic]

    def decoded(self, topic: str, since: int = 0) -> list[tuple[int, Any]]:
        cls = self.SAMPLE_TYPES[topic]
        return [(t, deserialize_message(b, cls)) for t, b in self.raw[topic][since:]]

    def wait_matched(self, timeout: float = 30.0) -> None:
        """Every telemetry topic has the node as publisher and has delivered a message."""
        def ready():
            for topic in M.TELEMETRY_TOPICS + (M.STATUS_TOPIC,):
                if self.node.count_publishers(f"{self.ns}/{topic}") < 1:
                    return False
            return all(self.raw[t] for t in M.TELEMETRY_TOPICS) and bool(self.statuses)
        wait_for(ready, timeout, "the node's topics to be discovered and flowing")

    # ------------------------------------------------------------ services, parameters
    def client(self, srv_type, name: str):
        """A service client, created once per service and kept (discovery is paid once)."""
        cli = self._clients.get(name)
        if cli is None:
            cli = self._clients[name] = self.node.create_client(srv_type, name)
        return cli

    def call(self, srv_type, name: str, request=None, timeout: float | None = None):
        timeout = self.call_timeout_s if timeout is None else timeout
        cli = self.client(srv_type, name)
        if not cli.service_is_ready():
            wait_for(cli.service_is_ready, timeout, f"service {name}")
        done = threading.Event()
        fut = cli.call_async(request if request is not None else srv_type.Request())
        fut.add_done_callback(lambda _: done.set())
        if not done.wait(timeout):
            raise AssertionError(f"timed out after {timeout:g} s waiting for the response "
                                 f"of {name}")
        return fut.result()

    def trigger(self, name: str, timeout: float | None = None):
        from std_srvs.srv import Trigger

        return self.call(Trigger, f"{self.ns}/{name}", timeout=timeout)

    def set_parameters(self, values: dict[str, Any], node: str | None = None):
        from rcl_interfaces.srv import SetParametersAtomically
        from rclpy.parameter import Parameter

        node = node or f"{self.ns}/{M.NODE_NAME}"
        req = SetParametersAtomically.Request()
        req.parameters = [Parameter(k, value=v).to_parameter_msg() for k, v in values.items()]
        return self.call(SetParametersAtomically, f"{node}/set_parameters_atomically", req).result

    def set_parameter(self, key: str, value: Any, node: str | None = None):
        from rcl_interfaces.srv import SetParameters
        from rclpy.parameter import Parameter

        node = node or f"{self.ns}/{M.NODE_NAME}"
        req = SetParameters.Request()
        req.parameters = [Parameter(key, value=value).to_parameter_msg()]
        return self.call(SetParameters, f"{node}/set_parameters", req).results[0]

    def describe_parameters(self, names: list[str], node: str | None = None):
        from rcl_interfaces.srv import DescribeParameters

        node = node or f"{self.ns}/{M.NODE_NAME}"
        req = DescribeParameters.Request()
        req.names = names
        return {d.name: d for d in
                self.call(DescribeParameters, f"{node}/describe_parameters", req).descriptors}

    def get_parameters(self, names: list[str], node: str | None = None):
        from rcl_interfaces.srv import GetParameters
        from rclpy.parameter import parameter_value_to_python

        node = node or f"{self.ns}/{M.NODE_NAME}"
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


def run_peer_script(script: str | Path, domain_id: int, *args: str, timeout: float = 60.0):
    """Run a peer script in its own process on the domain; returns CompletedProcess (text)."""
    return subprocess.run([sys.executable, str(script), *args], env=ros_env(domain_id),
                          capture_output=True, text=True, timeout=timeout)
