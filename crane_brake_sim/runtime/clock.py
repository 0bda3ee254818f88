"""Where the simulation loop's time comes from: the wall clock, a simulated clock, lockstep.

The loop asks its clock for the next :class:`Tick` (:meth:`wait`): the instant to advance the
model to and the commands taken since the last tick, read together under the command queue's
lock. Commands are stamped with :meth:`now_ns` under the same lock, so a command is never
stamped behind the model. Nothing else in the node reads a clock.

``wall``      the node clock (system time). Ticks on an absolute steady-clock schedule
              (``t_next += period``; a tick that wakes after the next one was due counts the
              skipped ones as missed). Model time 0 of a run is the clock reading at its start.
``sim``       simulated time, from 0 at each run, advanced by the loop in whole sample periods
              at ``real_time_factor`` x the steady clock (0: as fast as the machine allows).
              A stall delays simulated time: it is re-anchored, never skipped. Pausable.
``lockstep``  simulated time advances only by a :class:`~.commands.Step` command, by
              ``step_ns`` each.

Commands wake the loop at once: a command taken at simulated time T is applied at T, which in
lockstep is the start of the next step; in ``wall`` the loop advances the model to the
command's instant between two ticks.
"""
from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field

from crane_brake_sim.runtime.commands import Command, CommandQueue, Step

WALL = "wall"
SIM = "sim"
LOCKSTEP = "lockstep"
CLOCK_MODES = (WALL, SIM, LOCKSTEP)

#: sim mode: at most this much simulated time per tick (bounds the command latency and the
#: work between two looks at the queue)
MAX_SIM_BATCH_NS = 10_000_000
_IDLE_WAIT_S = 0.1   # paused / lockstep: look at the shutdown flag this often


@dataclass
class Tick:
    """One wake-up of the simulation loop."""

    now_ns: int                     # the clock instant the model is advanced to
    commands: list[Command] = field(default_factory=list)
    wake_ns: int = 0                # steady clock at the wake-up
    late_ns: int = 0                # wall: wake-up lateness (the lag on status); else 0
    missed: int = 0                 # wall: ticks skipped because the loop woke late
    advanced: bool = True           # False: only commands (sim/lockstep), time unchanged
    step: Step | None = None        # lockstep: the step this tick answers


class WallClock:
    """The node clock, ticked on an absolute steady-clock schedule."""

    mode = WALL

    def __init__(self, period_ns: int, read_ns=time.time_ns):
        self._read = read_ns
        self._period = int(period_ns)
        self._t_next = time.monotonic_ns()

    def now_ns(self) -> int:
        return self._read()

    def restart(self, queue: CommandQueue, period_ns: int, sample_rate_hz: float) -> int:
        """A new run starts now; returns its origin (model time 0) on the node clock."""
        self._period = int(period_ns)
        self._t_next = time.monotonic_ns()
        with queue.cond:
            queue.taken_ns = self._read()
            return queue.taken_ns

    def wait(self, queue: CommandQueue, shutdown: threading.Event) -> Tick | None:
        with queue.cond:
            while True:
                delay = self._t_next - time.monotonic_ns()
                if delay <= 0 or shutdown.is_set():
                    break
                if queue.pending_locked():
                    # a command wakes the loop at once (it acts at its instant: the loop
                    # advances the model to it); the ticks keep their schedule
                    return Tick(self._read(), queue.take_locked(),
                                wake_ns=time.monotonic_ns(), advanced=False)
                queue.wait_locked(delay * 1e-9)
        wake = time.monotonic_ns()
        scheduled = self._t_next
        late = wake - scheduled
        missed = 0
        if late >= self._period:                 # the next tick(s) were due already
            missed = late // self._period
            self._t_next += missed * self._period
        self._t_next += self._period
        if shutdown.is_set():
            return None
        queue.feed()      # (what waits to go in, e.g. a fieldbus write, is this tick's)
        with queue.cond:
            now = queue.taken_ns = self._read()
            cmds = queue.take_locked()
        return Tick(now, cmds, wake_ns=wake, late_ns=late, missed=int(missed))

    def status(self) -> dict:
        return {"clock_mode": self.mode}


class SimClock:
    """Simulated time at ``real_time_factor`` x the steady clock, in whole sample periods."""

    mode = SIM

    def __init__(self, sample_rate_hz: float, real_time_factor: float = 1.0):
        self._rate = float(sample_rate_hz)
        self._k = 0                       # simulated time = sample k of the run
        self._factor = float(real_time_factor)
        self._paused = False
        self._anchor_k = 0                # steady-clock instant _anchor_wall is sample _anchor_k
        self._anchor_wall = time.monotonic_ns()
        self._lock = threading.Lock()

    def _ns(self, k: int) -> int:
        return int(round(k * 1e9 / self._rate))

    def now_ns(self) -> int:
        return self._ns(self._k)

    def restart(self, queue: CommandQueue, period_ns: int, sample_rate_hz: float) -> int:
        with queue.cond:
            self._rate = float(sample_rate_hz)
            self._k = 0
            self._reanchor()
            queue.notify_locked()
        return 0

    def _reanchor(self) -> None:
        self._anchor_k = self._k
        self._anchor_wall = time.monotonic_ns()

    def set_real_time_factor(self, factor: float, queue: CommandQueue) -> None:
        with queue.cond:
            self._factor = float(factor)
            self._reanchor()
            queue.notify_locked()

    def set_paused(self, paused: bool, queue: CommandQueue) -> int:
        """Pause or resume; returns the simulated time at which it took effect."""
        with queue.cond:
            if self._paused and not paused:
                self._reanchor()
            self._paused = bool(paused)
            queue.notify_locked()
            return self.now_ns()

    @property
    def paused(self) -> bool:
        return self._paused

    @property
    def real_time_factor(self) -> float:
        return self._factor

    def _batch(self) -> int:
        """Samples in MAX_SIM_BATCH_NS (at least one)."""
        return max(1, int(MAX_SIM_BATCH_NS * self._rate / 1e9))

    def _target_k(self, wall: int) -> tuple[int, float]:
        """(sample to advance to, seconds to wait first) at steady-clock instant ``wall``."""
        batch = self._batch()
        if self._factor <= 0:
            return self._k + batch, 0.0
        due_k = self._anchor_k + int((wall - self._anchor_wall) * 1e-9 * self._factor
                                     * self._rate)
        if due_k <= self._k:               # the next sample is not due yet
            next_wall = self._anchor_wall + (self._k + 1 - self._anchor_k) / (
                self._factor * self._rate) * 1e9
            return self._k, max((next_wall - wall) * 1e-9, 0.0)
        return min(due_k, self._k + batch), 0.0

    def wait(self, queue: CommandQueue, shutdown: threading.Event) -> Tick | None:
        queue.feed()      # (what waits to go in, e.g. a fieldbus write, before this tick)
        with queue.cond:
            while not shutdown.is_set():
                if queue.pending_locked():
                    return Tick(self.now_ns(), queue.take_locked(),
                                wake_ns=time.monotonic_ns(), advanced=False)
                if self._paused:
                    queue.wait_locked(_IDLE_WAIT_S)
                    continue
                wall = time.monotonic_ns()
                k, wait_s = self._target_k(wall)
                if wait_s > 0 or k == self._k:
                    queue.wait_locked(min(max(wait_s, 1e-4), _IDLE_WAIT_S))
                    continue
                behind = k - self._k == self._batch()
                self._k = k
                if behind and self._factor > 0:
                    # a stall (or a slow machine): simulated time is delayed, not skipped
                    self._reanchor()
                return Tick(self.now_ns(), [], wake_ns=wall)
        return None

    def status(self) -> dict:
        return {"clock_mode": self.mode, "real_time_factor": self._factor,
                "paused": self._paused}


class LockstepClock:
    """Simulated time that advances by ``step_ns`` per :class:`Step` command only."""

    mode = LOCKSTEP

    def __init__(self, step_ns: int):
        self._ns_now = 0
        self.step_ns = int(step_ns)

    def now_ns(self) -> int:
        return self._ns_now

    def restart(self, queue: CommandQueue, period_ns: int, sample_rate_hz: float) -> int:
        with queue.cond:
            self._ns_now = 0
        return 0

    def set_step_ns(self, step_ns: int, queue: CommandQueue) -> None:
        with queue.cond:
            self.step_ns = int(step_ns)

    def wait(self, queue: CommandQueue, shutdown: threading.Event) -> Tick | None:
        with queue.cond:
            while not shutdown.is_set():
                if queue.pending_locked():
                    # the commands before the first step apply now; the step then advances
                    # the clock (under the lock: whatever comes in during the step is stamped
                    # with the new time, i.e. applied at the start of the next step)
                    cmds = queue.take_locked(until=Step)
                    step = cmds.pop() if isinstance(cmds[-1], Step) else None
                    if step is None:
                        return Tick(self._ns_now, cmds, wake_ns=time.monotonic_ns(),
                                    advanced=False)
                    self._ns_now += self.step_ns
                    step.to_ns = self._ns_now
                    return Tick(self._ns_now, cmds, wake_ns=time.monotonic_ns(), step=step)
                queue.wait_locked(_IDLE_WAIT_S)
        return None

    def status(self) -> dict:
        return {"clock_mode": self.mode, "lockstep_step_s": self.step_ns / 1e9}
