"""The gateway's servers in a process of their own (``fieldbus.server_process``, the default).

Why: the servers' request handling is Python (pymodbus, asyncua) and, in the node's process,
takes the GIL from the simulation thread: with a Modbus and an OPC UA client on a 10 ms cycle
that is 100-170 ms of CPU a second (bench/fieldbus_latency.py), the node's missed ticks and
latency. In a child process they have their own interpreter; the node keeps the gateway core
(:class:`~crane_brake_sim.fieldbus.gateway.FieldbusGateway`: outputs, ownership, watchdog,
commands, the input image). Between the two:

* the input image, node to child, in shared memory (:mod:`.shared_image`: written as each
  block is noted; a read in the child never waits on the node);
* a controller's write, child to node, in shared memory too (:mod:`.write_ring`): the child
  checks it against the I/O map (exception 02 / 03 as the node would give them), keeps the
  outputs as written, puts it in the ring and answers the client without waiting for the
  node. The node applies the ring's writes in their order at its next tick, before any
  command enters its queue (a lockstep step after the write included: lockstep stays
  deterministic) and before a message of the child. A node that has not looked for
  :data:`~.write_ring.STALE_NS` (between lockstep steps, paused) is sent ``drain``, which
  its pipe thread does at once. On the wall clock a write beyond the heartbeat rings the
  node's command queue's bell (:meth:`~crane_brake_sim.runtime.commands.CommandQueue.
  bell_fd`: a byte on a pipe the simulation thread waits on), and that thread takes the
  ring at once: it acts now, as a ROS command would, not at the next tick, and no other
  thread of the node is woken for it. A write that finds the ring full goes as ``write``
  over a pipe of its server's own, and waits for its answer;
* over the main pipe, answered by a thread of the node: ``opened`` / ``closed`` (a
  connection; the controller's closing trips the watchdog), ``refused``, ``controller``,
  ``log``, ``drain`` and the servers' status when it changes (looked at every
  :data:`LOOK_PERIOD_S`).

The servers (:mod:`.modbus_server`, :mod:`.opcua_server`) are the same classes as in-process:
the child hands them a :class:`GatewayProxy` in place of the gateway. If the child dies, the
controller is lost: a watchdog stop, as for a closed connection.
"""
from __future__ import annotations

import multiprocessing
import os
import signal
import sys
import threading
import time
from multiprocessing.connection import Connection
from typing import Any

from crane_brake_sim.fieldbus.gateway import GatewayError, check_output, written
from crane_brake_sim.fieldbus.shared_image import SharedImage, input_names
from crane_brake_sim.fieldbus.write_ring import STALE_NS, WriteRing, wakes_the_node
from crane_brake_sim.runtime.commands import ring_bell
from crane_brake_sim.runtime.realtime import REFUSED, use_priority

#: the child's main thread looks this often at its servers' status (it sends changes) and at
#: the writes waiting for a node that stopped looking (its doorbell). Each look takes the GIL
#: from the servers' threads: at 5 ms it took 19-21 ms of CPU a second
LOOK_PERIOD_S = 0.02
START_TIMEOUT_S = 60.0
#: the GIL switch interval in the child and, while it runs, in the node (Python's default is
#: 5 ms: a thread woken by a request waits for the GIL until the thread holding it blocks or
#: 5 ms pass; the node's simulation thread holds it through each tick, the OPC UA server's
#: thread through each of its requests). A request then waits at most about this long.
SWITCH_INTERVAL_S = 0.0002
#: what the servers' process rings the node's bell with (not NOTIFY_BYTE, the queue's own)
WAKE_BYTE = b"w"


class GatewayServerProcess:
    """Node side: starts the child, answers it, caches its status (see the module docstring)."""

    def __init__(self, gateway, brakes, *, modbus: dict | None, opcua: dict | None, log,
                 realtime_priority: int = 0, queue=None):
        self.gateway = gateway
        #: the node's command queue, whose bell a write that acts at once rings (wall clock)
        self.queue = queue
        # (one below the simulation thread's: runtime/realtime.py)
        self.realtime_priority = max(int(realtime_priority) - 1, 1) if realtime_priority else 0
        self.brakes = tuple(brakes)
        self.modbus, self.opcua = modbus, opcua
        self.log = log
        self._status: dict[str, Any] = {"fieldbus.server_process": "starting"}
        self._proc = None
        self._conn = self._ctl = None
        self._writes: list = []
        self._thread: threading.Thread | None = None
        self._closing = False
        self.doorbells = 0          # the child's drain messages (the node had not looked)
        self._rung_before = 0       # the queue's bell: its rings before this process

    def start(self) -> "GatewayServerProcess":
        self._switch_interval = sys.getswitchinterval()
        sys.setswitchinterval(SWITCH_INTERVAL_S)
        ctx = multiprocessing.get_context("spawn")   # (the node has DDS threads: no fork)
        conn, child_conn = ctx.Pipe()
        ctl, child_ctl = ctx.Pipe()
        # a pipe of its own for each server's writes: a Modbus write does not wait behind
        # an OPC UA request to the node (or a log line), nor the other way round
        writes = {iface: ctx.Pipe() for iface, kw in (("modbus", self.modbus),
                                                      ("opcua", self.opcua)) if kw is not None}
        # (written by the simulation thread as it notes each block, read by the child)
        shared = SharedImage.allocate(ctx, input_names(self.gateway.signals))
        shared.write(self.gateway.inputs)
        self.gateway.shared_image = shared
        ring = WriteRing.allocate(ctx)
        self.gateway.write_ring = ring
        bell = None   # (the bell's write end, duplicated for the child: the queue keeps its)
        if self.queue is not None and self.gateway.wall_clock:
            self._rung_before = self.queue.rung
            bell = Connection(os.dup(self.queue.bell_fd()), readable=False)
        self._proc = ctx.Process(target=child_main, name="fieldbus-servers", daemon=True,
                                 args=(child_conn, child_ctl, self.brakes,
                                       dict(self.gateway.outputs), self.modbus, self.opcua,
                                       shared.memory, {k: c for k, (_, c) in writes.items()},
                                       ring.shared, self.realtime_priority, bell))
        self._proc.start()
        child_conn.close()
        child_ctl.close()
        if bell is not None:
            bell.close()
        for _, child_end in writes.values():
            child_end.close()
        self._conn, self._ctl = conn, ctl
        self._writes = [node_end for node_end, _ in writes.values()]
        while True:   # the child's log lines until it is up (or why it is not)
            if not conn.poll(START_TIMEOUT_S):
                self.close()
                raise OSError("fieldbus: the server process did not start within "
                              f"{START_TIMEOUT_S:g} s")
            msg = conn.recv()
            if msg[0] == "log":
                self._log(msg[1], msg[2])
            elif msg[0] == "error":
                self.close()
                raise (ValueError if msg[1] == "ValueError" else OSError)(msg[2])
            elif msg[0] == "ready":
                self._status = msg[1]
                break
        self._thread = threading.Thread(target=self._serve, name="fieldbus-ipc", daemon=True)
        self._thread.start()
        for write_conn in self._writes:
            threading.Thread(target=self._serve, args=(write_conn, False), name="fieldbus-ipc",
                             daemon=True).start()
        return self

    def _log(self, level: str, text: str) -> None:
        # (one call site per severity: rclpy's logger refuses two severities at one site)
        if level == "error":
            self.log.error(text)
        elif level == "warning":
            self.log.warning(text)
        else:
            self.log.info(text)

    def _answer(self, msg, conn) -> None:
        gateway = self.gateway
        kind = msg[0]
        if kind in ("write", "closed", "controller", "drain"):
            self.doorbells += kind == "drain"
            gateway.drain_writes()     # (the writes before it, in the ring, come first)
        if kind == "inputs":
            conn.send(gateway.inputs)
        elif kind == "write":
            try:
                gateway.write(msg[1], msg[2], msg[3], msg[4])
                conn.send(("ok", dict(gateway.outputs)))
            except GatewayError as exc:
                conn.send(("refused", str(exc), exc.code))
        elif kind == "opened":
            gateway.connection_opened(msg[1])
        elif kind == "closed":
            gateway.connection_closed(msg[1], msg[2])
        elif kind == "refused":
            gateway.refused_writes += 1
        elif kind == "controller":
            conn.send(gateway.controller)
        elif kind == "status":
            self._status = msg[1]
        elif kind == "log":
            self._log(msg[1], msg[2])

    def _serve(self, conn=None, main: bool = True) -> None:
        """Answer the child on ``conn`` (the main pipe: its end is the child's end)."""
        gateway, conn = self.gateway, conn or self._conn
        try:
            while True:
                msg = conn.recv()
                try:
                    self._answer(msg, conn)
                except (EOFError, OSError):
                    raise
                except Exception as exc:  # noqa: BLE001 - the child must get its answer
                    self.log.error(f"fieldbus: {msg[0]} from the servers' process failed: "
                                   f"{exc!r}")
                    if msg[0] == "write":
                        conn.send(("refused", f"the gateway failed: {exc!r}", 3))
                    elif msg[0] == "inputs":
                        conn.send(gateway._inputs)
                    elif msg[0] == "controller":
                        conn.send(None)
        except (EOFError, OSError):
            pass
        if main and not self._closing:
            self._status = {**self._status, "fieldbus.server_process": "ended"}
            self.log.error("fieldbus: the server process ended")
            self._release_ring()           # (its lock may have gone with it)
            with gateway._lock:
                if gateway.armed:
                    gateway._trip("the fieldbus server process ended")

    def status(self) -> dict[str, Any]:
        rung = self.queue.rung - self._rung_before if self.queue is not None else 0
        return {**self._status, "fieldbus.ring_doorbells": self.doorbells,
                "fieldbus.ring_wakes": rung}

    def close(self) -> None:
        self._closing = True
        if getattr(self, "_switch_interval", None) is not None:
            sys.setswitchinterval(self._switch_interval)
            self._switch_interval = None
        if self._ctl is not None:
            try:
                self._ctl.send("close")
            except (OSError, ValueError):
                pass
        if self._proc is not None:
            self._proc.join(20.0)
            if self._proc.is_alive():
                self._proc.kill()
                self._proc.join(5.0)
        for c in (self._conn, self._ctl, *self._writes):
            if c is not None:
                c.close()
        self._conn = self._ctl = None
        self._writes = []
        self._release_ring()

    def _release_ring(self) -> None:
        """The child has ended: apply the writes it answered before it did, then no ring."""
        if self.gateway.write_ring is not None:
            self.gateway.drain_writes()
            self.gateway.write_ring = None


class _ChildLog:
    """The child's logger: lines go to the node's logger (a throttled warning at most once a
    second, as rclpy's ``throttle_duration_sec``)."""

    def __init__(self, send):
        self._send = send
        self._last: dict[str, float] = {}

    def _emit(self, level: str, text: str, throttle_duration_sec: float = 0.0, **_) -> None:
        if throttle_duration_sec:
            now = time.monotonic()
            if now - self._last.get(text, -1e9) < throttle_duration_sec:
                return
            self._last[text] = now
        self._send(("log", level, text))

    def info(self, text, **kw):
        self._emit("info", text, **kw)

    def warning(self, text, **kw):
        self._emit("warning", text, **kw)

    def error(self, text, **kw):
        self._emit("error", text, **kw)


class GatewayProxy:
    """What the servers see of the gateway, in the child: the I/O map, the outputs as written,
    the input image (shared memory), the writes into the ring (else over a pipe) and the rest
    asked of the node over the pipe."""

    def __init__(self, conn, brakes, outputs: dict, shared_memory=None, writes=None,
                 ring=None, bell=None):
        from crane_brake_sim.fieldbus.io_map import by_name, io_map

        self._conn = conn
        self._lock = threading.Lock()       # (both servers' threads share the pipe)
        # interface -> (its pipe for writes, its lock); else the main pipe
        self._writes = {iface: (c, threading.Lock()) for iface, c in (writes or {}).items()}
        self.signals = io_map(brakes)
        self.sig = by_name(self.signals)
        # the node's image (None: asked over the pipe)
        self._shared = (SharedImage(input_names(self.signals), shared_memory)
                        if shared_memory is not None else None)
        self.outputs = dict(outputs)
        self._refused = 0
        # the writes go to the node through this (None: over the pipe, answered)
        self.ring = WriteRing(*ring) if ring is not None else None
        self.ring_lock = threading.Lock()     # (both servers' threads write)
        self._rung = 0                         # the node's last take when we rang
        #: wall clock: the node's bell (a Connection's file descriptor), rung after a write
        #: beyond the heartbeat (write_ring.py); None: the node takes writes at its tick
        self._bell = bell
        if bell is not None:
            os.set_blocking(bell.fileno(), False)

    def _ask(self, msg, pipe: tuple | None = None):
        """Send ``msg`` and wait for the answer, on ``pipe`` ((connection, its lock); None:
        the main pipe)."""
        conn, lock = pipe or (self._conn, self._lock)
        with lock:
            conn.send(msg)
            return conn.recv()

    def send(self, msg) -> None:
        with self._lock:
            self._conn.send(msg)

    @property
    def inputs(self):
        """The latest image: from the shared memory the node writes (never waits on the
        node), else asked over the pipe."""
        image = self._shared.read() if self._shared is not None else None
        return image if image is not None else self._ask(("inputs",))

    @property
    def controller(self):
        return self._ask(("controller",))

    def write(self, iface: str, conn: Any, values: dict, received_ns: int = 0) -> None:
        """As :meth:`FieldbusGateway.write`: checked here, then into the ring (the node
        applies it at its next look) or, if the ring is full, over the pipe."""
        try:
            for name, value in values.items():
                check_output(self.sig, name, value)
        except GatewayError:
            self.refused_writes += 1
            raise
        # (the steady clock is the machine's: the node maps it to its clock)
        if self.ring is not None:
            with self.ring_lock:
                if self.ring.put(iface, conn, values, received_ns):
                    self.outputs = {**self.outputs, **written(self.sig, values)}
                    if self._bell is not None and wakes_the_node(values):
                        ring_bell(self._bell.fileno(), WAKE_BYTE)   # (now, not at its tick)
                    else:
                        self.ring_if_stale()
                    return
        answer = self._ask(("write", iface, conn, values, received_ns), self._writes.get(iface))
        if answer[0] == "refused":
            raise GatewayError(answer[1], answer[2])
        self.outputs = answer[1]

    def ring_if_stale(self) -> None:
        """Writes wait and the node has not looked for STALE_NS: ``drain`` (once until it
        has looked again). At each write, and every :data:`LOOK_PERIOD_S` (a write put
        just after the node's last look, which then stopped looking: lockstep, paused)."""
        ring = self.ring
        last = ring.last_taken_ns()
        if time.monotonic_ns() - last > STALE_NS and last != self._rung and ring.pending():
            self._rung = last
            self.send(("drain",))

    def connection_opened(self, iface: str) -> None:
        self.send(("opened", iface))

    def connection_closed(self, iface: str, conn: Any) -> None:
        self.send(("closed", iface, conn))

    @property
    def refused_writes(self) -> int:
        return self._refused

    @refused_writes.setter
    def refused_writes(self, value: int) -> None:
        for _ in range(int(value) - self._refused):
            self.send(("refused",))
        self._refused = int(value)


def child_main(conn, ctl, brakes, outputs, modbus: dict | None, opcua: dict | None,
               shared_memory=None, writes=None, ring=None, realtime_priority: int = 0,
               bell=None) -> None:
    """The child process: the servers on a :class:`GatewayProxy` until told to close."""
    # Ctrl-C in a terminal reaches the whole process group: the node closes this process
    # itself on its way down (or it sees the node's end on the pipe)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    sys.setswitchinterval(SWITCH_INTERVAL_S)
    # (before the servers start their threads: they inherit it)
    realtime = use_priority(realtime_priority)
    proxy = GatewayProxy(conn, brakes, outputs, shared_memory, writes, ring, bell)
    log = _ChildLog(proxy.send)
    if realtime.startswith(REFUSED):
        log.warning(f"fieldbus servers' process: realtime priority {realtime_priority} "
                    f"{realtime}; it runs on the normal scheduler")
    servers = []
    try:
        if modbus is not None:
            from crane_brake_sim.fieldbus.modbus_server import ModbusGatewayServer

            servers.append(ModbusGatewayServer(proxy, log=log, **modbus).start())
        if opcua is not None:
            from crane_brake_sim.fieldbus.opcua_server import OpcUaGatewayServer

            servers.append(OpcUaGatewayServer(proxy, log=log, **opcua).start())
    except (ValueError, OSError) as exc:
        for server in servers:
            server.close()
        proxy.send(("error", "ValueError" if isinstance(exc, ValueError) else "OSError",
                    str(exc)))
        return

    def status() -> dict:
        out = {"fieldbus.server_process": "running", "fieldbus.server_pid": os.getpid()}
        if realtime_priority:
            out["fieldbus.server_realtime"] = realtime
        for server in servers:
            out.update(server.status())
        return out
    last = status()
    proxy.send(("ready", last))
    try:
        while not ctl.poll(LOOK_PERIOD_S):
            if proxy.ring is not None:
                with proxy.ring_lock:
                    proxy.ring_if_stale()
            now = status()
            if now != last:
                proxy.send(("status", now))
                last = now
    except (EOFError, OSError):
        pass
    for server in servers:
        server.close()
