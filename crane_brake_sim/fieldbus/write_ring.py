"""The controllers' writes in shared memory, from the servers' process to the node.

Why: a write that went to the node over a pipe and waited for its answer woke the node's pipe
thread for every one (the heartbeats alone: 100 a second per controller), and that thread
took the GIL from the simulation thread; the write's answer waited for it too. Now the
servers' process checks a write against the I/O map itself (it refuses what the node would:
exception 02 / 03), puts it in this ring and answers the client at once. The node takes the
ring's writes, in their order (:meth:`~crane_brake_sim.fieldbus.gateway.FieldbusGateway.
drain_writes`, a feeder of the node's command queue): before the clock takes a tick's
commands (the simulation thread, every tick), before any command enters the queue (so a
write always comes before a command sent after it, e.g. a lockstep step: lockstep stays
deterministic) and before a message of the servers' process. If the node has not taken the ring
for :data:`STALE_NS` (a lockstep node between steps, a paused one), the servers' process
rings its doorbell: a message that has the node's pipe thread take it at once.

On the wall clock a write that is more than a heartbeat (:func:`wakes_the_node`: a stop, a
brake's release, a set-point) also has the servers' process ring the bell of the node's command
queue (:meth:`~crane_brake_sim.runtime.commands.CommandQueue.bell_fd`): the simulation thread,
which waits on it between ticks, takes the ring at once and applies the write as it does a ROS
command, instead of at the next tick (up to a period). A heartbeat waits for the tick: it
changes nothing in the model, and 200 of them a second would wake that thread for nothing.

One writer (the servers' process; its threads take turns under a lock of their own) and one
reader at a time (the gateway's lock). ``head`` and ``tail`` count bytes written and taken;
a record is its length (4 bytes) and a pickle of (interface, connection, values, receipt
instant). A ``multiprocessing`` lock guards the counters: its acquire and release are the
memory barriers that make the record visible before its count, on any CPU.
"""
from __future__ import annotations

import pickle
import struct
import time

_HEAD = struct.Struct("<qqq")     # head (bytes written), tail (bytes taken), last take (ns)
_COUNT = struct.Struct("<q")      # one of them, at its offset:
_HEAD_AT, _LAST_TAKEN_AT = 0, 16
_LEN = struct.Struct("<I")
CAPACITY = 1 << 16                # 500-900 writes (a record: 70-130 bytes)
#: waits for the lock at most (the other side holds it for microseconds; a process that was
#: preempted or died holding it must not stall the simulation thread: its writes wait for the
#: next look, or go over the pipe)
PUT_TIMEOUT_S = 0.05
TAKE_TIMEOUT_S = 0.005
#: the node has not taken the ring for this long: a write rings the doorbell (at 1 kHz the
#: simulation thread takes it every 1 ms)
STALE_NS = 2_000_000


def wakes_the_node(values: dict) -> bool:
    """A write the node takes at once on the wall clock: more than the heartbeat."""
    return any(name != "heartbeat" for name in values)


class WriteRing:
    """A byte ring of pickled writes in shared memory (see the module docstring)."""

    def __init__(self, memory, lock):
        self.memory = memory
        self.lock = lock
        self._buf = memoryview(memory).cast("B")
        self._cap = len(self._buf) - _HEAD.size

    @classmethod
    def allocate(cls, ctx, capacity: int = CAPACITY) -> "WriteRing":
        """New shared memory and its lock (``ctx``: a multiprocessing context)."""
        ring = cls(ctx.RawArray("B", _HEAD.size + int(capacity)), ctx.Lock())
        ring.mark_taken()
        return ring

    # ------------------------------------------------------------------ the servers' side
    def put(self, iface: str, conn, values: dict, received_ns: int) -> bool:
        """Append a write; False if the ring is full or its lock cannot be had (the caller
        then sends the write over the pipe)."""
        record = pickle.dumps((iface, conn, values, int(received_ns)), protocol=5)
        n = _LEN.size + len(record)
        if not self.lock.acquire(timeout=PUT_TIMEOUT_S):
            return False
        try:
            head, tail, _ = _HEAD.unpack_from(self._buf, 0)
            if head + n - tail > self._cap:
                return False
            self._copy_in(head, _LEN.pack(len(record)) + record)
            _COUNT.pack_into(self._buf, _HEAD_AT, head + n)
            return True
        finally:
            self.lock.release()

    @property
    def shared(self) -> tuple:
        """What the servers' process is given of the ring (``WriteRing(*shared)``)."""
        return self.memory, self.lock

    def last_taken_ns(self) -> int:
        """Steady clock when the node last looked at the ring."""
        return _COUNT.unpack_from(self._buf, _LAST_TAKEN_AT)[0]

    # ------------------------------------------------------------------ the node's side
    def pending(self) -> bool:
        """Writes are waiting (a look without the lock: a write it misses is concurrent)."""
        head, tail, _ = _HEAD.unpack_from(self._buf, 0)
        return head != tail

    def mark_taken(self) -> None:
        """The node looked (nothing to take): the servers' process then rings no doorbell."""
        _COUNT.pack_into(self._buf, _LAST_TAKEN_AT, time.monotonic_ns())

    def take(self) -> list[tuple]:
        """The writes in their order: (interface, connection, values, receipt instant)."""
        if not self.lock.acquire(timeout=TAKE_TIMEOUT_S):
            return []
        try:
            head, tail, _ = _HEAD.unpack_from(self._buf, 0)
            data = self._copy_out(tail, head - tail)
            _HEAD.pack_into(self._buf, 0, head, head, time.monotonic_ns())
        finally:
            self.lock.release()
        out, at = [], 0
        while at < len(data):
            n = _LEN.unpack_from(data, at)[0]
            out.append(pickle.loads(data[at + _LEN.size:at + _LEN.size + n]))
            at += _LEN.size + n
        return out

    # ------------------------------------------------------------------ the bytes
    def _copy_in(self, pos: int, data: bytes) -> None:
        at = _HEAD.size + pos % self._cap
        first = min(len(data), _HEAD.size + self._cap - at)
        self._buf[at:at + first] = data[:first]
        if first < len(data):
            self._buf[_HEAD.size:_HEAD.size + len(data) - first] = data[first:]

    def _copy_out(self, pos: int, n: int) -> bytes:
        at = _HEAD.size + pos % self._cap
        first = min(n, _HEAD.size + self._cap - at)
        data = bytes(self._buf[at:at + first])
        if first < n:
            data += bytes(self._buf[_HEAD.size:_HEAD.size + n - first])
        return data
