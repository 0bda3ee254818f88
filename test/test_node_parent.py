"""A node started by the test harness ends when the process that started it ends, even
without its cleanup (a test or benchmark killed): no node stays behind on a ROS domain the
next run may reserve. Waits on conditions with generous limits, never on a duration."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from crane_brake_sim.process import EXIT_WITH_PARENT, watched_parent
from crane_brake_sim.testing.harness import Peer, reserve_domain, ros_env, wait_for

WAIT_S = 120.0
STARTER = r"""
import os, sys
from pathlib import Path
from crane_brake_sim.testing.harness import NodeProcess
node = NodeProcess(Path(sys.argv[2]), int(sys.argv[1]), {"record": False})
print(node.proc.pid, flush=True)
sys.stdin.readline()
os._exit(0)          # (no cleanup: as a killed test ends)
"""


def _running(pid: int) -> bool:
    """The process exists and is not a zombie waiting to be reaped."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return False
    return state != "Z"


def test_a_node_ends_when_the_process_that_started_it_ends_without_stopping_it(tmp_path):
    domain = reserve_domain()
    starter = node_pid = None
    try:
        starter = subprocess.Popen([sys.executable, "-c", STARTER, str(domain.domain_id),
                                    str(tmp_path)], stdin=subprocess.PIPE,
                                   stdout=subprocess.PIPE, text=True,
                                   env=ros_env(domain.domain_id))
        node_pid = int(starter.stdout.readline())
        peer = Peer(domain.domain_id)
        try:            # (up and running: its spin loop looks at its parent)
            peer.wait_status(lambda s: "ticks" in s.get("real-time", {}), WAIT_S, "status")
        finally:
            peer.close()
        starter.stdin.write("\n")
        starter.stdin.flush()
        assert starter.wait(WAIT_S) == 0
        wait_for(lambda: not _running(node_pid), WAIT_S, "the orphaned node to end", 0.1)
        assert "the process that started it has ended" in (tmp_path / "node.log").read_text()
    finally:
        if node_pid is not None and _running(node_pid):
            os.kill(node_pid, 9)
        if starter is not None and starter.poll() is None:
            starter.kill()
        domain.release()


def test_only_the_process_that_started_the_node_is_watched(monkeypatch):
    monkeypatch.setenv(EXIT_WITH_PARENT, str(os.getppid()))
    assert watched_parent() == (os.getppid() if os.getppid() > 1 else 0)   # (not init)
    monkeypatch.setenv(EXIT_WITH_PARENT, str(os.getpid()))   # (a grandparent, say)
    assert watched_parent() == 0
    monkeypatch.setenv(EXIT_WITH_PARENT, "not a pid")
    assert watched_parent() == 0
    monkeypatch.delenv(EXIT_WITH_PARENT)
    assert watched_parent() == 0
