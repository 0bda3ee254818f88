"""The opt-in real-time priority (runtime/realtime.py): checked like any parameter, refused
with a reason the user can act on, and when the system grants it, held by the thread that
asked (and by the threads it starts), not by the others."""
from __future__ import annotations

import os
import threading
from pathlib import Path

import pytest

from crane_brake_sim.runtime.realtime import MAX_PRIORITY, check_priority, use_priority
from crane_brake_sim.testing.harness import NodeProcess, Peer, reserve_domain

WAIT_S = 120.0


@pytest.mark.parametrize("bad", [-1, MAX_PRIORITY + 1, 2.5, True, "3"])
def test_a_priority_outside_0_to_99_is_refused_naming_it_and_the_range(bad):
    with pytest.raises(ValueError) as err:
        check_priority(bad)
    assert f"realtime_priority = {bad!r}" in str(err.value) and "0 (off" in str(err.value)


def test_zero_is_the_normal_scheduler_and_asks_nothing_of_the_system():
    def setter(*args):
        raise AssertionError("asked the system")
    assert use_priority(0, setter) == "off"


def test_a_granted_priority_is_sched_fifo_of_the_calling_thread():
    calls = []
    assert use_priority(40, lambda *a: calls.append(a)) == "SCHED_FIFO 40"
    (pid, policy, param), = calls
    assert pid == 0 and policy == os.SCHED_FIFO and param.sched_priority == 40


def test_a_refused_priority_says_why_and_what_would_grant_it():
    def setter(*args):
        raise PermissionError(1, "Operation not permitted")
    said = use_priority(20, setter)
    assert said.startswith("refused: Operation not permitted") and "ulimit -r" in said


def test_the_system_gives_it_to_the_asking_thread_and_its_children_only():
    """Whatever this machine allows: what use_priority says is what the thread has."""
    seen = {}

    def child():
        seen["child"] = os.sched_getscheduler(0)

    def asker():
        seen["said"] = use_priority(1)
        seen["asker"] = os.sched_getscheduler(0)
        t = threading.Thread(target=child)
        t.start()
        t.join()
    t = threading.Thread(target=asker)
    t.start()
    t.join()
    granted = seen["said"] == "SCHED_FIFO 1"
    assert granted or seen["said"].startswith("refused: ")
    assert (seen["asker"] == os.SCHED_FIFO) == granted
    assert (seen["child"] == os.SCHED_FIFO) == granted
    assert os.sched_getscheduler(0) != os.SCHED_FIFO    # (this thread did not ask)


def _fifo_threads(pid: int) -> dict[int, int]:
    """Thread id -> SCHED_FIFO priority of the threads of ``pid`` on SCHED_FIFO."""
    out = {}
    for task in Path(f"/proc/{pid}/task").iterdir():
        try:
            if os.sched_getscheduler(int(task.name)) == os.SCHED_FIFO:
                out[int(task.name)] = os.sched_getparam(int(task.name)).sched_priority
        except OSError:       # (a thread that ended meanwhile)
            continue
    return out


def test_the_node_gives_it_to_its_simulation_thread_and_one_lower_to_the_servers(tmp_path):
    """A real node with a Modbus server in its own process: what status says holds, on this
    machine, whether it grants the priority or not."""
    domain = reserve_domain()
    node = NodeProcess(tmp_path, domain.domain_id,
                       {"record": False, "realtime_priority": 3, "modbus.enabled": True,
                        "modbus.port": 0})
    peer = Peer(domain.domain_id, telemetry=False)
    try:
        rt = peer.wait_status(lambda s: "fieldbus.server_pid" in s.get("real-time", {}),
                              WAIT_S, "status with the servers' process")["real-time"]
        said, server_said = rt["realtime_priority"], rt["fieldbus.server_realtime"]
        node_fifo = _fifo_threads(node.proc.pid)
        server_fifo = _fifo_threads(int(rt["fieldbus.server_pid"]))
    finally:
        peer.close()
        node.stop()
        domain.release()
    if said == "SCHED_FIFO 3":
        assert list(node_fifo.values()) == [3]        # the simulation thread, no other
        assert server_said == "SCHED_FIFO 2" and set(server_fifo.values()) == {2}
    else:
        assert said.startswith("refused: ") and server_said.startswith("refused: ")
        assert node_fifo == {} and server_fifo == {}
        assert "runs on the normal scheduler" in (tmp_path / "node.log").read_text()
