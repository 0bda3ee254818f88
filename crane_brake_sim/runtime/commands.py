"""What the executor hands to the simulation loop: typed commands and the queue they go through.

The executor's callbacks only build a command and :meth:`CommandQueue.put` it; the queue stamps
it with the clock reading (``t_ns``: node clock in wall mode, simulated time otherwise) under
its lock, the lock under which the loop's clock reads the time it advances the model to, so a
command is never stamped behind the model. The loop handles each command and sets ``done``;
a caller that needs the outcome (a service) waits on it.

Another process can wake the waiting loop too, through the queue's bell (:meth:`CommandQueue.
bell_fd`: a pipe the loop's clock then waits on with ``select``): the fieldbus servers'
process rings it after a write that acts at once, so the simulation thread itself takes the
write, with no thread of the node woken between the two processes.
"""
from __future__ import annotations

import os
import select
import threading
import time
from dataclasses import dataclass, field
from typing import Any


@dataclass
class Command:
    t_ns: int = 0                   # clock reading when it was taken (set by the queue)
    mono_ns: int = 0                # steady clock when it was taken
    wall_ns: int = 0                # system clock when it was taken (latency from a sender)
    #: steady clock when the interface received it, before the queue (the fieldbus servers'
    #: process stamps a write where its socket delivered it); 0: received at the queue
    received_mono_ns: int = 0
    applied_mono_ns: int = 0        # steady clock when the model applied it (0: not)
    done: threading.Event = field(default_factory=threading.Event)
    ok: bool = False
    message: str = ""

    def finish(self, ok: bool, message: str) -> None:
        self.ok, self.message = ok, message
        self.done.set()


@dataclass
class EmergencyStop(Command):
    """Stop the run (category 0: motor torque cut, brakes drop) at ``t_ns``."""

    source: str = ""                # "topic", "service"
    info: dict | None = None        # rmw message info of a topic stop
    data: bytes | None = None       # CDR bytes of the received message (recorded)


@dataclass
class StopReleased(Command):
    """``emergency_stop`` with ``data: false``: recorded, no action."""

    data: bytes | None = None
    info: dict | None = None


@dataclass
class ApplyAction(Command):
    """A :mod:`crane_brake_sim.model.actions` action (brake release, brake fault, speed
    command, sensor fault) at ``t_ns``; ``source``: "topic", "parameter", "schedule"."""

    action: Any = None
    source: str = ""


@dataclass
class Reset(Command):
    """Start a new run from steady motion with a prepared run."""

    run: Any = None                 # the prepared Run
    applied: dict | None = None     # the held parameter changes it applies


@dataclass
class Step(Command):
    """Lockstep: advance simulated time by one step; ``to_ns`` is the new time."""

    to_ns: int = 0


#: the queue's own notifications on its bell; another process rings with any other byte
NOTIFY_BYTE = b"\0"


def ring_bell(fd: int, byte: bytes) -> None:
    """One byte on a bell (non-blocking): a full pipe has rung already, a closed one has no
    one left to wake."""
    try:
        os.write(fd, byte)
    except (BlockingIOError, BrokenPipeError):
        pass


def _drain(fd: int) -> int:
    """Read a bell empty; how many of its bytes came from another process."""
    rung = 0
    while True:
        try:
            data = os.read(fd, 4096)
        except BlockingIOError:
            return rung
        rung += len(data) - data.count(NOTIFY_BYTE)
        if len(data) < 4096:
            return rung


class CommandQueue:
    """Commands in arrival order, stamped by the clock under one lock."""

    def __init__(self, clock=None):
        self.cond = threading.Condition(threading.Lock())
        self._items: list[Command] = []
        self.clock = clock
        #: wall mode: the clock reading the loop last advanced to (set under the lock by the
        #: clock when it takes commands) and the last stamp given: a stamp never goes behind
        #: either (the model is never asked to act in its past; stamps keep arrival order)
        self.taken_ns = 0
        self._last_ns = 0
        #: called (without the lock) before a command goes in and before the clock takes a
        #: tick's commands: what came in earlier by another way goes in first (the fieldbus
        #: gateway's writes from shared memory)
        self.feeders: list = []
        self._bell: tuple[int, int] | None = None   # (read, write) ends, once asked for
        self._on_bell = False       # the clock waits on the bell now (set under the lock)
        #: the rings of another process (the bell's bytes other than the queue's own)
        self.rung = 0

    def feed(self) -> None:
        for feeder in self.feeders:
            feeder()

    def bell_fd(self) -> int:
        """The write end of the queue's bell, for another process (duplicate it for that
        process; never close this one): a byte on it other than :data:`NOTIFY_BYTE` wakes
        the loop's clock, which then takes what :attr:`feeders` have. From the first call on
        the clock waits on the bell, the queue's own notifications included."""
        with self.cond:
            if self._bell is None:
                read, write = os.pipe()
                os.set_blocking(read, False)
                os.set_blocking(write, False)
                self._bell = (read, write)
                self.cond.notify_all()      # (a clock waiting on the condition waits anew)
            return self._bell[1]

    def notify_locked(self) -> None:
        """Wake the waiting clock (the lock held). The bell only while the clock waits on it:
        a clock that is not waiting looks at the queue under the lock before it waits again
        (no byte, then, for the next wait to read back for nothing)."""
        self.cond.notify_all()
        if self._on_bell:
            ring_bell(self._bell[1], NOTIFY_BYTE)

    def wait_locked(self, timeout_s: float) -> None:
        """As ``cond.wait(timeout_s)`` (the lock held, released while waiting): until a
        notification, a ring of the bell or the timeout, whichever is first. A ring from
        another process feeds the queue before the lock is taken again."""
        bell = self._bell
        if bell is None:
            self.cond.wait(timeout_s)
            return
        self._on_bell = True
        self.cond.release()
        rung = 0
        try:
            if select.select([bell[0]], [], [], max(timeout_s, 0.0))[0]:
                rung = _drain(bell[0])
        finally:
            self.cond.acquire()
            self._on_bell = False
        if rung:
            self.rung += rung
            self.cond.release()         # (the feeders put commands: the lock is theirs)
            try:
                self.feed()
            finally:
                self.cond.acquire()

    def put(self, cmd: Command) -> Command:
        self.feed()
        with self.cond:
            now = self.clock.now_ns()
            cmd.mono_ns = time.monotonic_ns()
            cmd.wall_ns = time.time_ns()
            if cmd.received_mono_ns and getattr(self.clock, "mode", "") == "wall":
                # received before the queue (another process, a socket): the node clock at
                # that instant, as far as the model is not already past it
                now = max(now - max(cmd.mono_ns - cmd.received_mono_ns, 0), self.taken_ns,
                          self._last_ns)
            cmd.t_ns = self._last_ns = now
            self._items.append(cmd)
            self.notify_locked()
        return cmd

    def pending_locked(self) -> bool:
        return bool(self._items)

    def take_locked(self, until: type | None = None) -> list[Command]:
        """Take the queued commands (up to and including the first of type ``until``)."""
        if until is None:
            out, self._items = self._items, []
            return out
        for i, cmd in enumerate(self._items):
            if isinstance(cmd, until):
                out, self._items = self._items[:i + 1], self._items[i + 1:]
                return out
        out, self._items = self._items, []
        return out

    def push_front(self, cmds: list[Command]) -> None:
        """Put commands back at the head (those after a reset belong to the new run)."""
        if cmds:
            with self.cond:
                self._items[:0] = cmds
                self.notify_locked()

    def __len__(self) -> int:
        with self.cond:
            return len(self._items)


# --------------------------------------------------------------------------- coalescing
#
# A controller (or a fault in one) can send commands far faster than the model samples: brake4's
# release toggled at 10 kHz ended a run in "chattering ... call reset". What one sample of the
# output can show of a command is its last value, so of the commands to one output (a brake's
# release, the speed set-point) that fall within one sample period about two act: the first
# when it comes (wall mode, before the stop; runtime/loop.py, SimulationLoop._hold) and the
# last of the rest at the period's end (elsewhere only the last); the others are recorded as
# coalesced. The model's chattering guard is then left to the physics.

def command_slot(cmd: Command) -> tuple | None:
    """The output a command sets (None: not coalesced: stops, faults, resets, ...)."""
    from crane_brake_sim.model.actions import BrakeRelease, SpeedCommand

    if not isinstance(cmd, ApplyAction):
        return None
    if isinstance(cmd.action, BrakeRelease):
        return ("release", cmd.action.brake)
    if isinstance(cmd.action, SpeedCommand):
        return ("speed",)
    return None


def sample_of(cmd: Command, origin_ns: int, period_ns: int) -> int:
    """The run's sample period ((k-1) P, k P] a command's instant falls in: k."""
    return -((origin_ns - cmd.t_ns) // period_ns)


def same_sample(a: Command, b: Command, origin_ns: int, period_ns: int) -> bool:
    return sample_of(a, origin_ns, period_ns) == sample_of(b, origin_ns, period_ns)
