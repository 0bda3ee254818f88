"""The controllers' writes through shared memory (write_ring.py): taken in their order, across
the ring's end, never past its capacity; through the servers' process they are refused
there as the node refuses them, reach the gateway before any later command of the queue,
and reach it without a tick when the node does not look (the doorbell); on the wall clock
a write beyond the heartbeat wakes the node at once. Nothing here depends on how long
anything takes: what waits, waits on an event with a generous limit."""
from __future__ import annotations

import logging
import multiprocessing
import threading
import time

import pytest
from pymodbus.client import ModbusTcpClient

from crane_brake_sim.fieldbus.server_process import GatewayServerProcess
from crane_brake_sim.fieldbus.write_ring import WriteRing, wakes_the_node
from crane_brake_sim.model.actions import SpeedCommand
from crane_brake_sim.runtime.clock import LockstepClock, WallClock
from crane_brake_sim.runtime.commands import ApplyAction, CommandQueue, EmergencyStop, Step
from test_fieldbus_gateway import BRAKES, Bench

LOG = logging.getLogger("test_write_ring")
CTX = multiprocessing.get_context("spawn")
WAIT_S = 60.0


def test_writes_come_out_in_their_order_across_the_rings_end():
    ring = WriteRing.allocate(CTX, capacity=300)
    reader = WriteRing(ring.memory, ring.lock)          # (the node's view of it)
    got, n = [], 0
    for batch in range(40):                              # ~60 bytes a write: wraps often
        for _ in range(batch % 4):
            assert ring.put("modbus", n, {"heartbeat": n}, 1000 + n)
            n += 1
        got += reader.take()
        assert not reader.pending()
    assert [w[1] for w in got] == list(range(n)) and n > 30
    assert got[7] == ("modbus", 7, {"heartbeat": 7}, 1007)


def test_a_full_ring_refuses_a_write_and_takes_it_once_emptied():
    ring = WriteRing.allocate(CTX, capacity=200)
    n = 0
    while ring.put("opcua", "opcua", {"speed_setpoint": float(n)}, n):
        n += 1
    assert 1 <= n < 200 // 20
    assert [w[2]["speed_setpoint"] for w in ring.take()] == [float(i) for i in range(n)]
    assert ring.put("opcua", "opcua", {"speed_setpoint": -1.0}, 0)


def _queue_bench():
    """A gateway on a real lockstep queue, with the queue's hook as in the node."""
    b = Bench(owns="stop,brakes,drive")
    clock = LockstepClock(1_000_000)
    q = CommandQueue(clock)
    b.gw._submit = q.put
    q.feeders.append(b.gw.drain_writes)
    return b, q


def _process(b, queue=None) -> tuple[GatewayServerProcess, ModbusTcpClient]:
    proc = GatewayServerProcess(b.gw, BRAKES, modbus=dict(host="127.0.0.1", port=0),
                                opcua=None, log=LOG, queue=queue).start()
    port = int(proc.status()["fieldbus.modbus_endpoint"].rsplit(":", 1)[1])
    client = ModbusTcpClient("127.0.0.1", port=port, timeout=30, retries=0)
    assert client.connect()
    return proc, client


def test_a_write_comes_before_a_command_sent_after_it():
    b, q = _queue_bench()
    proc, c = _process(b)
    try:
        b.gw.write_ring.mark_taken()      # (the node looks: no doorbell for these writes)
        assert not c.write_coils(0, [True, True, False, True, True], device_id=1).isError()
        assert not c.write_registers(0, [1, 7000], device_id=1).isError()  # take-over, 700
        assert not c.write_coils(0, [False], device_id=1).isError()        # the stop
        q.put(Step())                      # a lockstep step, asked after the writes
        with q.cond:
            items = q.take_locked()
    finally:
        c.close()
        proc.close()
    assert isinstance(items[-1], Step)
    kinds = [type(i).__name__ for i in items[:-1]]
    assert kinds[-1] == "EmergencyStop" and items[-2].source == "modbus"
    assert ApplyAction in map(type, items) and all(
        i.received_mono_ns for i in items[:-1])
    speeds = [i.action for i in items if isinstance(i, ApplyAction)
              and isinstance(i.action, SpeedCommand)]
    assert speeds == [SpeedCommand(700.0)]


def _wait(cond) -> bool:
    deadline = time.monotonic() + WAIT_S
    while not cond():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.002)
    return True


def test_a_node_that_does_not_look_is_rung_and_takes_the_write():
    b = Bench(owns="stop")
    proc, c = _process(b)
    try:
        time.sleep(0.01)                   # (the node has not looked for longer than STALE)
        assert not c.write_coils(0, [True], device_id=1).isError()      # stop channel 1
        assert not c.write_registers(0, [1], device_id=1).isError()     # heartbeat: take-over
        # no tick and no drain call here: the doorbell has the node's pipe thread take them
        assert _wait(lambda: b.gw.armed) and b.sent == []
        # just after the node looked (no doorbell at the write): the child's own check rings
        b.gw.drain_writes()
        assert not c.write_coils(0, [False], device_id=1).isError()     # the stop
        assert _wait(lambda: b.sent)
        assert [s.source for s in b.sent] == ["modbus"]
    finally:
        c.close()
        proc.close()


def test_the_servers_process_refuses_what_the_node_refuses_and_keeps_nothing_of_it():
    b = Bench(owns="stop,brakes,drive")
    proc, c = _process(b)
    try:
        r = c.write_registers(0, [1, 31000], device_id=1)   # 3100 rpm: beyond the range
        assert r.isError() and r.exception_code == 3
        assert not c.write_registers(0, [2], device_id=1).isError()
        time.sleep(0.01)
        b.gw.drain_writes()
        assert _wait(lambda: b.gw.refused_writes == 1)    # ("refused" goes on the pipe)
        assert b.gw.outputs["heartbeat"] == 2 and b.gw.outputs["speed_setpoint"] == 0
        regs = c.read_holding_registers(0, count=2, device_id=1)
        assert regs.registers == [2, 0]                    # the child's outputs: the same
    finally:
        c.close()
        proc.close()


@pytest.mark.parametrize("n", [500])
def test_more_writes_than_the_ring_holds_all_arrive_in_order(n):
    b = Bench(owns="stop")
    proc, c = _process(b)
    seen = []
    real_write = b.gw.write

    def spy(iface, conn, values, received_ns=0):
        seen.append(values.get("heartbeat"))
        real_write(iface, conn, values, received_ns)
    b.gw.write = spy
    try:
        for hb in range(1, n + 1):          # no tick drains: the ring fills, then the pipe
            assert not c.write_register(0, hb, device_id=1).isError()
        b.gw.drain_writes()
    finally:
        c.close()
        proc.close()
    assert seen == list(range(1, n + 1))
    assert b.gw.outputs["heartbeat"] == n


def test_a_servers_process_that_dies_is_a_watchdog_stop_and_leaves_no_ring():
    b = Bench(owns="stop")
    proc, c = _process(b)
    try:
        assert not c.write_coils(0, [True], device_id=1).isError()
        assert not c.write_registers(0, [1], device_id=1).isError()     # the take-over
        assert _wait(lambda: b.gw.armed)
        proc._proc.kill()                  # (as if it crashed, maybe in the middle of a put)
        assert _wait(lambda: b.gw.write_ring is None and b.gw.trips == 1)
        assert [s.source for s in b.sent] == ["fieldbus_watchdog"]
        assert proc.status()["fieldbus.server_process"] == "ended"
        b.gw.drain_writes()                # (nothing to take, nothing to wait for)
    finally:
        c.close()
        proc.close()


def test_a_write_beyond_the_heartbeat_is_one_the_node_takes_at_once():
    assert not wakes_the_node({"heartbeat": 7})       # (the tick takes it: nothing acts)
    for values in ({"heartbeat": 2, "speed_setpoint": 300.0}, {"stop_channel": 0.0},
                   {"brake_1_release": 1.0}, {"reset_request": 1.0}):
        assert wakes_the_node(values)


def test_a_set_point_wakes_the_wall_clock_at_once_not_at_its_next_tick():
    """Over Modbus, through the servers' process: the wall clock, whose next tick is an hour
    away, returns with the set-point's command (a wake-up, not a tick); a heartbeat alone
    leaves the clock waiting for its tick."""
    b = Bench(owns="stop,brakes,drive")
    b.gw.wall_clock = True                       # (the servers' process then rings the bell)
    clock = WallClock(3_600_000_000_000)
    q = CommandQueue(clock)
    b.gw._submit = q.put
    q.feeders.append(b.gw.drain_writes)
    shutdown = threading.Event()
    assert clock.wait(q, shutdown).advanced      # the run's first tick; the next in an hour

    def give_up():                               # (no wake: the wait ends, the test fails)
        shutdown.set()
        with q.cond:
            q.notify_locked()
    guard = threading.Timer(WAIT_S, give_up)
    proc, c = _process(b, q)
    try:
        assert not c.write_coils(0, [True, True, False, True, True], device_id=1).isError()
        assert not c.write_registers(0, [1], device_id=1).isError()     # take-over
        assert _wait(lambda: b.gw.armed)
        with b.gw._lock:                         # (the take-over's commands are all in)
            pass
        with q.cond:
            q.take_locked()                      # (the take-over's commands)
            q.wait_locked(0.0)                   # (and its rings of the bell)
        wakes = proc.status()["fieldbus.ring_wakes"]
        assert wakes >= 1                        # (the take-over released the brakes)
        assert not c.write_registers(0, [2], device_id=1).isError()     # a heartbeat only
        assert not c.write_registers(1, [4000], device_id=1).isError()  # 400.0 rpm
        guard.start()
        tick = clock.wait(q, shutdown)
    finally:
        guard.cancel()
        c.close()
        proc.close()
    assert tick is not None, "no wake within the limit"
    assert not tick.advanced, "the clock waited for its tick"
    assert [cmd.action for cmd in tick.commands] == [SpeedCommand(400.0)]
    assert proc.status()["fieldbus.ring_wakes"] == wakes + 1      # (not the heartbeat)
    assert b.gw.outputs["heartbeat"] == 2
