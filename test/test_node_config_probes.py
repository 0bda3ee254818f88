"""brake_sim_node started with integer, bad and edge-case configurations (issue 10: 1, 10, 11).

Each probe starts the real node as a subprocess (``python -m crane_brake_sim.ros.node``, a ROS
domain of its own, localhost discovery, no recording) and waits, with a deadline, for the line that
says it is up or for its exit. A node that is up is stopped with SIGINT and must exit 0. One
probe also sets a parameter through the node's parameter service, as ``ros2 param set`` does.
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient

from crane_brake_sim.model.parameters import config_dir
from crane_brake_sim.testing.harness import reserve_domain, stop_process

REPO = Path(__file__).resolve().parents[1]
_DOMAIN = reserve_domain()      # held while this test process runs
DOMAIN_ID = _DOMAIN.domain_id
UP_LINE = "brake_sim_node up:"
START_TIMEOUT_S = 60     # imports, first run and the look-ahead process on a loaded machine
EXIT_TIMEOUT_S = 30
NODE = "/crane/brake_sim_node"


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env.update(ROS_DOMAIN_ID=str(DOMAIN_ID), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               RCUTILS_LOGGING_BUFFERED_STREAM="0")
    env["PYTHONPATH"] = os.pathsep.join([str(REPO)] + [
        p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p])
    return env


class StartedNode:
    """The node as a subprocess; its stdout and stderr go to one log file."""

    def __init__(self, workdir: Path, *ros_args: str):
        self.log_path = workdir / "node.log"
        self._log = open(self.log_path, "w")
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "crane_brake_sim.ros.node", "--ros-args",
             "-p", "record:=false", *ros_args],
            env=_env(), cwd=workdir, stdout=self._log, stderr=subprocess.STDOUT)

    def log(self) -> str:
        return self.log_path.read_text()

    def wait_up_or_exit(self) -> int | None:
        """None once the node is up, else its exit status (it refused to start)."""
        deadline = time.monotonic() + START_TIMEOUT_S
        while time.monotonic() < deadline:
            if UP_LINE in self.log():
                return None
            rc = self.proc.poll()
            if rc is not None:
                return rc
            time.sleep(0.1)
        self.stop()
        raise AssertionError(f"node neither up nor exited after {START_TIMEOUT_S} s:\n"
                             + self.log())

    def stop(self) -> int:
        return stop_process(self.proc, self._log, signal.SIGINT, EXIT_TIMEOUT_S)


@pytest.fixture
def start_node(tmp_path):
    started = []

    def start(*ros_args: str) -> StartedNode:
        node = StartedNode(tmp_path, *ros_args)
        started.append(node)
        return node

    yield start
    for node in started:
        node.stop()


def test_integer_for_a_float_parameter_at_start_up_and_live(start_node):
    node = start_node("-p", "motor_speed_rpm:=-712", "-p", "payload_mass_kg:=24612")
    assert node.wait_up_or_exit() is None, node.log()
    assert "motor_speed_rpm = -712," in node.log()
    # live, through the parameter services (what `ros2 param set ... 20000` sends: an INTEGER)
    ctx = Context()
    rclpy.init(context=ctx, domain_id=DOMAIN_ID)
    try:
        peer = Node("param_probe", context=ctx)
        executor = SingleThreadedExecutor(context=ctx)
        executor.add_node(peer)
        client = AsyncParameterClient(peer, NODE)
        deadline = time.monotonic() + START_TIMEOUT_S
        while not client.services_are_ready() and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.1)
        assert client.services_are_ready(), "parameter services of the node not found"

        def call(send):
            # a request sent while discovery is still matching the service's reply path can
            # be lost for good (the client sees the service, the reply finds no reader yet;
            # seen once under load): sent again after a while; each request here is
            # idempotent (the same set or get), so a late first reply changes nothing
            for _ in range(6):
                future = send()
                executor.spin_until_future_complete(future, timeout_sec=5)
                if future.done():
                    return future.result()
            raise AssertionError("no reply from the node's parameter service in 30 s")

        reply = call(lambda: client.set_parameters([Parameter("payload_mass_kg", value=20000)]))
        assert reply.results[0].successful, reply.results[0].reason
        assert "applies at next reset" in reply.results[0].reason
        reply = call(lambda: client.set_parameters([Parameter("payload_mass_kg", value="heavy")]))
        assert not reply.results[0].successful and reply.results[0].reason
        values = call(lambda: client.get_parameters(["payload_mass_kg", "motor_speed_rpm"])).values
        assert [(v.type, v.double_value) for v in values] == [(3, 20000.0), (3, -712.0)]
        peer.destroy_node()
        executor.shutdown()
    finally:
        rclpy.try_shutdown(context=ctx)
    assert node.stop() == 0, node.log()


def test_integer_in_a_params_file(start_node, tmp_path):
    params = tmp_path / "params.yaml"
    params.write_text("/**:\n  ros__parameters:\n    motor_speed_rpm: -356\n"
                      "    brakes:\n      brake4:\n        delay_s: 0\n")
    node = start_node("--params-file", str(params))
    assert node.wait_up_or_exit() is None, node.log()
    assert "motor_speed_rpm = -356," in node.log()
    assert node.stop() == 0, node.log()


@pytest.mark.parametrize("value, says", [
    ("abc", "motor_speed_rpm = 'abc': must be a number >= -3000 and <= 3000"),
    (".nan", "motor_speed_rpm = nan: must be a number"),
    ("5000", "motor_speed_rpm = 5000.0: must be a number >= -3000 and <= 3000"),
])
def test_bad_start_up_value_exits_2_with_the_reason(start_node, value, says):
    node = start_node("-p", f"motor_speed_rpm:={value}")
    assert node.wait_up_or_exit() == 2, node.log()
    assert f"brake_sim_node: invalid configuration: {says}" in node.log()
    assert "Traceback" not in node.log()


def test_extends_cycle_and_duplicate_keys_in_config_file_exit_2(start_node, tmp_path):
    (tmp_path / "a.yaml").write_text("extends: b.yaml\n")
    (tmp_path / "b.yaml").write_text("extends: a.yaml\n")
    node = start_node("-p", f"config_file:={tmp_path / 'a.yaml'}")
    assert node.wait_up_or_exit() == 2, node.log()
    assert "cycle of extends" in node.log() and "RecursionError" not in node.log()
    assert str((tmp_path / "b.yaml").resolve()) in node.log()
    dup = tmp_path / "dup.yaml"
    dup.write_text("rope_length_m: 5.0\nrope_length_m: 50.0\n")
    node = start_node("-p", f"config_file:={dup}")
    assert node.wait_up_or_exit() == 2, node.log()
    assert f"{dup}:2: key 'rope_length_m' given twice (first at line 1)" in node.log()


def test_start_at_the_limit_switch_is_warned_about(start_node):
    node = start_node("-p", f"config_file:={config_dir() / 'scenarios' / 'scenario_a.yaml'}")
    assert node.wait_up_or_exit() is None, node.log()
    assert "limit switch at start: rope_length_m = 2 m is at or above the upper limit " \
           "switch" in node.log()
    assert node.stop() == 0, node.log()
