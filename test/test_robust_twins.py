"""Issue 25, item 9: two brake_sim_node in one namespace on one ROS domain.

The probe: ``watch`` showed one merged node and one ``stop`` stopped both, with nothing saying
so. Now each node finds the other (warning in its log and on ``status``, ``nodes_in_namespace``)
and watch/stop/reset say how many nodes answer and refuse to act on more than one without
``--all`` (exit status 6). Real node processes and the real CLI, each in its own process, on a
ROS domain of this test's own; every wait is on a condition."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from crane_brake_sim.testing.harness import (NodeProcess, Peer, reserve_domain, ros_env,
                                             wait_for)

REPO_ROOT = Path(__file__).resolve().parents[1]
NS = "/crane"
WAIT_S = 120.0
TWIN_WARNING = f"2 nodes publish {NS}/status"


@pytest.fixture(scope="module")
def twins(tmp_path_factory):
    domain = reserve_domain()
    nodes = []
    try:
        for name in ("a", "b"):
            nodes.append(NodeProcess(tmp_path_factory.mktemp(f"twin_{name}"), domain.domain_id,
                                     {"rope_length_m": 30.0}))
        yield domain.domain_id, nodes
    finally:
        for n in nodes:
            if n.alive:
                n.stop()
        domain.release()


def cbs(domain_id: int, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "crane_brake_sim.cli", *args],
                          env=ros_env(domain_id), cwd=REPO_ROOT, capture_output=True, text=True,
                          timeout=WAIT_S + 60)


def test_each_node_finds_its_twin_and_says_so(twins):
    domain_id, nodes = twins
    for node in nodes:
        wait_for(lambda: TWIN_WARNING in node.log(), WAIT_S, "the twin warning in the log")
    peer = Peer(domain_id, "twin_watcher")
    try:
        status = peer.wait_status(
            lambda st: st.get("real-time", {}).get("nodes_in_namespace") == "2", WAIT_S,
            "nodes_in_namespace = 2 on status")
    finally:
        peer.close()
    assert TWIN_WARNING in status["real-time"]["_message"]
    assert int(status["real-time"]["_level"]) >= 1


def test_stop_reset_watch_refuse_two_nodes_without_all(twins):
    domain_id, nodes = twins
    for node in nodes:  # both have found each other (so each reports 2 on status)
        wait_for(lambda: TWIN_WARNING in node.log(), WAIT_S, "the twin warning in the log")
    for command in (["stop"], ["stop", "--topic"], ["reset"], ["watch", "--once"]):
        r = cbs(domain_id, *command, "--namespace", NS, "--timeout", str(WAIT_S / 2))
        assert r.returncode == 6, (command, r.stdout, r.stderr)
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1 and "2 nodes answer in /crane" in lines[0], r.stderr
        assert "--all" in lines[0]
    for node in nodes:
        assert "emergency stop (" not in node.log()
    r = cbs(domain_id, "stop", "--all", "--namespace", NS, "--timeout", str(WAIT_S / 2))
    assert r.returncode == 0, r.stderr
    assert "2 nodes answer in /crane" in r.stderr
    for node in nodes:   # published once all nodes' subscriptions are matched: both stop
        wait_for(lambda: "emergency stop (topic) applied" in node.log(), WAIT_S,
                 "the stop in each node's log")
