"""The loop's clock sources on their own (no ROS): what each tick advances to, and when
commands are applied. No assertion depends on how fast the machine is."""
from __future__ import annotations

import threading
import time

import pytest

from crane_brake_sim.runtime.clock import (MAX_SIM_BATCH_NS, LockstepClock, SimClock,
                                           WallClock)
from crane_brake_sim.runtime.commands import CommandQueue, EmergencyStop, Reset, Step

RATE_HZ = 1000.0
PERIOD_NS = 1_000_000


def _queue(clock) -> CommandQueue:
    return CommandQueue(clock)


def test_lockstep_time_moves_only_by_steps_and_commands_apply_at_the_step_start():
    clock = LockstepClock(step_ns=5_000_000)
    q = _queue(clock)
    shutdown = threading.Event()
    stop = q.put(EmergencyStop(source="service"))
    assert stop.t_ns == 0
    tick = clock.wait(q, shutdown)                  # only the stop: time unchanged
    assert not tick.advanced and tick.now_ns == 0 and tick.commands == [stop]
    step = q.put(Step())
    late = q.put(EmergencyStop(source="topic"))    # came in after the step request
    tick = clock.wait(q, shutdown)
    assert tick.step is step and tick.now_ns == step.to_ns == 5_000_000
    assert tick.commands == []
    assert q.put(EmergencyStop()).t_ns == 5_000_000   # taken during the step: its end
    tick = clock.wait(q, shutdown)
    assert not tick.advanced and tick.commands[0] is late and late.t_ns == 0
    clock.set_step_ns(1_000_000, q)
    q.put(Step())
    assert clock.wait(q, shutdown).now_ns == 6_000_000
    assert clock.restart(q, PERIOD_NS, RATE_HZ) == 0 and clock.now_ns() == 0


def test_lockstep_wait_returns_on_shutdown():
    clock = LockstepClock(step_ns=PERIOD_NS)
    q = _queue(clock)
    shutdown = threading.Event()
    threading.Timer(0.05, shutdown.set).start()
    assert clock.wait(q, shutdown) is None


def test_sim_clock_as_fast_as_possible_advances_in_bounded_batches():
    clock = SimClock(RATE_HZ, real_time_factor=0.0)
    q = _queue(clock)
    shutdown = threading.Event()
    seen = [clock.now_ns()]
    for _ in range(20):
        tick = clock.wait(q, shutdown)
        assert tick.advanced
        seen.append(tick.now_ns)
    steps = [b - a for a, b in zip(seen, seen[1:])]
    assert all(0 < s <= MAX_SIM_BATCH_NS for s in steps)
    assert all(t % PERIOD_NS == 0 for t in seen)     # on the sample grid


def test_sim_clock_is_delayed_by_a_stall_never_jumps():
    clock = SimClock(RATE_HZ, real_time_factor=1.0)
    q = _queue(clock)
    shutdown = threading.Event()
    before = clock.wait(q, shutdown).now_ns
    time.sleep(0.3)          # a stall of the loop: 300 samples were due
    after = clock.wait(q, shutdown).now_ns
    assert 0 < after - before <= MAX_SIM_BATCH_NS


def test_sim_clock_pause_holds_time_and_commands_still_come_through():
    clock = SimClock(RATE_HZ, real_time_factor=0.0)
    q = _queue(clock)
    shutdown = threading.Event()
    clock.wait(q, shutdown)
    t = clock.set_paused(True, q)
    stop = q.put(EmergencyStop())
    tick = clock.wait(q, shutdown)
    assert not tick.advanced and tick.commands == [stop] and stop.t_ns == t
    threading.Timer(0.05, shutdown.set).start()
    assert clock.wait(q, shutdown) is None and clock.now_ns() == t   # no time while paused
    shutdown.clear()
    clock.set_paused(False, q)
    assert clock.wait(q, shutdown).now_ns > t


def test_wall_clock_counts_missed_ticks_and_stamps_with_the_node_clock():
    readings = iter(range(10**9, 10**10, 1000))
    clock = WallClock(PERIOD_NS, read_ns=lambda: next(readings))
    q = _queue(clock)
    shutdown = threading.Event()
    clock.restart(q, PERIOD_NS, RATE_HZ)
    time.sleep(0.01)                     # ten periods late
    tick = clock.wait(q, shutdown)
    assert tick.missed >= 9 and tick.late_ns >= 9 * PERIOD_NS
    reset = q.put(Reset())
    tick = clock.wait(q, shutdown)
    assert tick.commands == [reset] and reset.t_ns < tick.now_ns


def test_queue_takes_up_to_the_first_step():
    q = _queue(LockstepClock(PERIOD_NS))
    a, s1, b, s2 = (q.put(x) for x in (EmergencyStop(), Step(), EmergencyStop(), Step()))
    with q.cond:
        assert q.take_locked(until=Step) == [a, s1]
        assert q.take_locked(until=Step) == [b, s2]
        assert q.take_locked() == []


@pytest.mark.parametrize("factor", [0.5, 4.0])
def test_sim_clock_rate_follows_the_real_time_factor(factor):
    """Over many ticks simulated time runs at about factor x the steady clock (a lower
    bound only: a busy machine can only make it slower)."""
    clock = SimClock(RATE_HZ, real_time_factor=factor)
    q = _queue(clock)
    shutdown = threading.Event()
    t0 = time.monotonic()
    while clock.now_ns() < 50 * PERIOD_NS:
        clock.wait(q, shutdown)
    elapsed = time.monotonic() - t0
    assert elapsed >= 0.05 / factor * 0.9   # never faster than asked


def test_commands_taken_with_a_reset_apply_at_the_new_runs_start():
    """A stop that came in after a reset in the same tick belongs to the new run, at its
    start (in sim time the old run's stamp would be seconds into the new run)."""
    from types import SimpleNamespace

    from crane_brake_sim.runtime.loop import SimulationLoop
    from crane_brake_sim.runtime.clock import Tick

    clock = LockstepClock(PERIOD_NS)
    clock._ns_now = 5_000_000_000          # the old run is 5 s in
    q = _queue(clock)
    loop = SimulationLoop.__new__(SimulationLoop)
    loop.queue, loop.clock = q, clock
    loop._input_refusals, loop._held = [], {}   # (what __init__ would set)
    new_run = SimpleNamespace(origin_ns=0)

    def fake_reset(run, cmd):
        clock.restart(q, PERIOD_NS, RATE_HZ)
        loop.run = new_run
    loop._reset = fake_reset
    loop.run = SimpleNamespace(stats=SimpleNamespace(missed_ticks=0))
    reset, stop = Reset(), EmergencyStop()
    stop.t_ns = 5_000_000_000
    loop._tick(Tick(5_000_000_000, [reset, stop], advanced=False))
    with q.cond:
        assert q.take_locked() == [stop]
    assert stop.t_ns == 0


def _ring_from_another_process(bell, byte: bytes) -> None:
    import os
    os.write(bell.fileno(), byte)


def test_the_bell_wakes_a_waiting_wall_clock_from_another_process_and_feeds_it():
    """Once the queue has a bell, its clock waits on it: a ring from another process (a
    spawned one, with a duplicate of the bell's write end, as the fieldbus servers' process
    has) wakes it, the feeders put what they have, and the clock returns with that command,
    not at its tick an hour away. A command put by a thread wakes it as before."""
    import multiprocessing
    from multiprocessing.connection import Connection
    import os

    clock = WallClock(3_600_000_000_000)
    q = _queue(clock)
    shutdown = threading.Event()
    assert clock.wait(q, shutdown).advanced          # the first tick; the next in an hour
    waiting = []
    q.feeders.append(lambda: waiting and q.put(waiting.pop()))
    bell = Connection(os.dup(q.bell_fd()), readable=False)
    ctx = multiprocessing.get_context("spawn")
    give_up = threading.Timer(120.0, lambda: (shutdown.set(), q.put(Reset())))
    give_up.start()
    try:
        stop = EmergencyStop(source="fieldbus")
        waiting.append(stop)                         # (as a write waits in the ring)
        proc = ctx.Process(target=_ring_from_another_process, args=(bell, b"w"))
        proc.start()
        bell.close()
        tick = clock.wait(q, shutdown)
        proc.join(60)
        assert not tick.advanced and tick.commands == [stop] and q.rung == 1
        threading.Timer(0.05, lambda: q.put(EmergencyStop(source="topic"))).start()
        tick = clock.wait(q, shutdown)
        assert not tick.advanced and [c.source for c in tick.commands] == ["topic"]
        assert q.rung == 1                           # (the queue's own notice is no ring)
    finally:
        give_up.cancel()
    assert not shutdown.is_set()
