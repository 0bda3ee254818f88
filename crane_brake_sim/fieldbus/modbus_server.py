"""The Modbus/TCP server of the gateway (pymodbus), in a thread of its own with its own loop.

The I/O map's four tables are served from the gateway (no copy of the data in pymodbus): a
read returns the latest input image (or the outputs as written), a write goes to
:meth:`FieldbusGateway.write <crane_brake_sim.fieldbus.gateway.FieldbusGateway.write>`.

Bad requests, as a PLC engineer expects them:

* an address outside a table (a read beyond its last address, a write to an address that is
  not an output of the map, e.g. a brake that is not configured): exception 02;
* a value out of range: exception 03, and nothing of the request is applied;
* another unit id: exception 0B (gateway target failed to respond);
* bytes that are not Modbus/TCP (protocol id not 0, a length outside 2..254): that
  connection is closed, nothing else is touched;
* at most ``max_connections`` at once: a connection beyond it replaces the one that has been
  silent the longest, if that one has been silent for :data:`STALL_S`, else it is closed at
  once. A client that connects and sends nothing, or half a frame, holds up nobody: every
  connection is served by the asyncio loop on its own, and no request waits for another.

pymodbus is pinned (``pymodbus==3.16.*``, tools/install.sh): the server uses its
``ModbusServerContext`` interface (``async_getValues`` / ``async_setValues``) and its
request handler's ``callback_data`` / ``handle_later`` / ``handle_request``.
"""
from __future__ import annotations

import asyncio
import contextvars
import socket
import struct
import threading
import time
from typing import Any

from pymodbus.constants import ExcCodes
from pymodbus.datastore import ModbusServerContext
from pymodbus.exceptions import NoSuchIdException
from pymodbus.server import ModbusTcpServer
from pymodbus.server.requesthandler import ServerRequestHandler

from crane_brake_sim.fieldbus.gateway import FieldbusGateway, GatewayError
from crane_brake_sim.fieldbus.io_map import (COIL, DISCRETE_INPUT, HOLDING_REGISTER,
                                             INPUT_REGISTER, Signal)
from crane_brake_sim.fieldbus.registers import check_word_order, pack, unpack

IFACE = "modbus"
STALL_S = 2.0
START_TIMEOUT_S = 30.0
_FUNCTION_TABLE = {1: COIL, 5: COIL, 15: COIL, 2: DISCRETE_INPUT, 4: INPUT_REGISTER,
                   3: HOLDING_REGISTER, 6: HOLDING_REGISTER, 16: HOLDING_REGISTER,
                   22: HOLDING_REGISTER, 23: HOLDING_REGISTER}
_CONNECTION: contextvars.ContextVar = contextvars.ContextVar("modbus_connection", default="")
#: steady clock when the socket delivered the request being handled (0: unknown)
_RECEIVED: contextvars.ContextVar = contextvars.ContextVar("modbus_received", default=0)


class _Tables:
    """Address -> (signal, word within it) for each table, and each table's size."""

    def __init__(self, signals: list[Signal]):
        self.cells: dict[str, dict[int, tuple[Signal, int]]] = {
            t: {} for t in (COIL, DISCRETE_INPUT, INPUT_REGISTER, HOLDING_REGISTER)}
        for s in signals:
            for w in range(s.registers):
                self.cells[s.table][s.address + w] = (s, w)
        from crane_brake_sim.fieldbus.io_map import MAX_BRAKES, io_map
        # the size a table has with every brake slot: reserved slots inside it read as 0
        full = io_map([f"b{i}" for i in range(MAX_BRAKES)])
        self.size = {t: max((s.address + s.registers for s in full if s.table == t),
                            default=0) for t in self.cells}


class _Datastore(ModbusServerContext):
    """The server context pymodbus calls; answers from the gateway."""

    def __init__(self, owner: "ModbusGatewayServer"):  # noqa: D107 - no base init: no store
        self.old_simulator = True     # pymodbus then calls this object's async_* itself
        self.simdevices = []
        self._owner = owner

    def device_ids(self):
        return [self._owner.unit_id]

    def _check_unit(self, device_id: int) -> None:
        if device_id != self._owner.unit_id:
            raise NoSuchIdException(f"unit id {device_id} (this server: "
                                    f"{self._owner.unit_id})")

    async def async_getValues(self, device_id, func_code, address, count=1):
        self._check_unit(device_id)
        return self._owner.read(_FUNCTION_TABLE.get(func_code, ""), address, count)

    async def async_setValues(self, device_id, func_code, address, values):
        self._check_unit(device_id)
        return self._owner.write(_FUNCTION_TABLE.get(func_code, ""), address, list(values),
                                 _CONNECTION.get(), _RECEIVED.get())


class _Handler(ServerRequestHandler):
    """One connection: MBAP framing checked, the gateway told when it goes."""

    def __init__(self, owner: "ModbusGatewayServer", server, *args):
        super().__init__(server, *args)
        self.owner = owner
        self.last_rx = time.monotonic()
        self.rx_ns = 0            # steady clock when the socket delivered the last bytes
        self.opened = time.monotonic()
        self._gone = False
        self.reject = False
        self._requests: set = set()       # (the requests being handled: handle_later)

    def connection_made(self, transport) -> None:
        super().connection_made(transport)
        if self.reject:
            self.owner.refused += 1
            transport.close()
            return
        self.owner.gateway.connection_opened(IFACE)
        self.owner.handlers[self.unique_id] = self

    def callback_disconnected(self, exc) -> None:
        super().callback_disconnected(exc)
        self._went()

    def _went(self) -> None:
        if self._gone or self.reject:
            return
        self._gone = True
        self.owner.handlers.pop(self.unique_id, None)
        self.owner.gateway.connection_closed(IFACE, self.unique_id)

    def drop(self, why: str) -> None:
        """Close this connection (and only it)."""
        self.owner.log.warning(f"modbus: connection closed: {why}")
        if self.transport is not None:
            self.transport.close()
        self._went()

    def callback_data(self, data: bytes, addr=None) -> int:
        # (a write's receipt instant: the bytes that complete it came in now; a client sends
        # one request and waits for its answer, so these are its bytes)
        self.rx_ns = time.monotonic_ns()
        self.last_rx = self.rx_ns / 1e9
        # every complete MBAP header in the buffer must be Modbus/TCP's: protocol id 0 and a
        # length (unit id + PDU) of 2..254; else this is not a Modbus client: close it
        at = 0
        while len(data) - at >= 6:
            _, protocol, length = struct.unpack_from(">HHH", data, at)
            if protocol != 0 or not 2 <= length <= 254:
                self.owner.garbage += 1
                self.drop(f"not Modbus/TCP (protocol id {protocol}, length {length})")
                return len(data)
            at += 6 + length
        return super().callback_data(data, addr)

    def handle_later(self, pdu, addr=None) -> None:
        # pymodbus hands each decoded request to the loop with run_coroutine_threadsafe,
        # which wakes the loop through its self-pipe (two syscalls and one more turn of the
        # loop a request); this runs in the loop's own thread, so a task now does the same.
        # a quarter less CPU a request (bench/modbus_request_cost.py). (The loop
        # keeps only a weak reference to a task: the set keeps it until it is done.)
        task = self.loop.create_task(self.handle_request(pdu, addr))
        self._requests.add(task)
        task.add_done_callback(self._requests.discard)

    async def handle_request(self, pdu, addr=None) -> None:
        token = _CONNECTION.set(self.unique_id)
        received = _RECEIVED.set(self.rx_ns)
        try:
            await super().handle_request(pdu, addr)
        finally:
            _RECEIVED.reset(received)
            _CONNECTION.reset(token)


class _Server(ModbusTcpServer):
    def __init__(self, owner: "ModbusGatewayServer", *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.owner = owner

    def callback_new_connection(self):
        handler = _Handler(self.owner, self, self.trace_packet, self.trace_pdu,
                           self.trace_connect)
        owner = self.owner
        if len(owner.handlers) >= owner.max_connections:
            now = time.monotonic()
            quiet = [h for h in owner.handlers.values()
                     if owner.gateway.controller != (IFACE, h.unique_id)]
            oldest = min(quiet, key=lambda h: h.last_rx, default=None)
            if oldest is not None and now - oldest.last_rx >= STALL_S:
                owner.evicted += 1
                oldest.drop(f"silent for {now - oldest.last_rx:.1f} s; a new connection "
                            f"takes its place (modbus.max_connections = "
                            f"{owner.max_connections})")
            else:
                handler.reject = True
        return handler


class ModbusGatewayServer:
    """The Modbus/TCP server of a :class:`FieldbusGateway` (see the module docstring)."""

    def __init__(self, gateway: FieldbusGateway, *, host: str = "127.0.0.1", port: int = 1502,
                 unit_id: int = 1, word_order: str = "big", max_connections: int = 4, log):
        self.gateway = gateway
        self.host, self.port = host, int(port)
        self.unit_id = int(unit_id)
        self.word_order = check_word_order(word_order)
        self.max_connections = int(max_connections)
        self.log = log
        self.tables = _Tables(gateway.signals)
        self.handlers: dict[str, _Handler] = {}
        self.garbage = self.refused = self.evicted = 0
        self._loop: asyncio.AbstractEventLoop | None = None
        self._server: _Server | None = None
        self._thread: threading.Thread | None = None
        self._ready = threading.Event()
        self._error: BaseException | None = None

    # ------------------------------------------------------------------ data
    def read(self, table: str, address: int, count: int):
        if not table or address < 0 or address + count > self.tables.size[table]:
            return ExcCodes.ILLEGAL_ADDRESS
        cells = self.tables.cells[table]
        if table in (COIL, HOLDING_REGISTER):
            values = self.gateway.outputs
            raw_of = {s.name: s.raw_of(values[s.name]) for s, _ in cells.values()}
        else:
            raw_of = self.gateway.inputs.raw
        out = []
        for a in range(address, address + count):
            cell = cells.get(a)
            if cell is None:
                out.append(0)     # a reserved slot (a brake not configured)
                continue
            sig, w = cell
            if sig.type == "bool":
                out.append(bool(raw_of[sig.name]))
            else:
                out.append(pack(sig, raw_of[sig.name], self.word_order)[w])
        return out

    def write(self, table: str, address: int, values: list, conn: str, received_ns: int = 0):
        if table not in (COIL, HOLDING_REGISTER):
            return ExcCodes.ILLEGAL_ADDRESS
        cells = self.tables.cells[table]
        new: dict[str, float] = {}
        words: dict[str, list] = {}
        for a, v in zip(range(address, address + len(values)), values):
            cell = cells.get(a)
            if cell is None:
                self.gateway.refused_writes += 1
                return ExcCodes.ILLEGAL_ADDRESS
            sig, w = cell
            words.setdefault(sig.name, [0] * sig.registers)[w] = int(v)
        for name, ws in words.items():
            sig = self.gateway.sig[name]
            if sig.type == "bool":
                new[name] = bool(ws[0])
            else:
                new[name] = sig.value_of(unpack(sig, ws, self.word_order))
        try:
            self.gateway.write(IFACE, conn, new, received_ns)
        except GatewayError as exc:
            _warn_throttled(self.log, f"modbus: write refused (exception {exc.code:02d}): "
                                      f"{exc}")
            return ExcCodes.ILLEGAL_ADDRESS if exc.code == 2 else ExcCodes.ILLEGAL_VALUE
        return None

    # ------------------------------------------------------------------ lifecycle
    def start(self) -> "ModbusGatewayServer":
        """Bind and serve; OSError (naming the address) if the port cannot be had."""
        self._thread = threading.Thread(target=self._main, name="fieldbus-modbus",
                                        daemon=True)
        self._thread.start()
        if not self._ready.wait(START_TIMEOUT_S):
            raise OSError(f"modbus: the server did not start within {START_TIMEOUT_S:g} s")
        if self._error is not None:
            raise self._error
        self.log.info(f"modbus: serving the I/O map on {self.host}:{self.port} (unit id "
                      f"{self.unit_id}, word order {self.word_order})")
        return self

    def _main(self) -> None:
        loop = asyncio.new_event_loop()
        self._loop = loop
        try:
            loop.run_until_complete(self._listen())
        except BaseException as exc:  # noqa: BLE001 - reported by start()
            self._error = exc if isinstance(exc, OSError) else OSError(
                f"modbus: cannot start the server on {self.host}:{self.port}: {exc!r}")
            self._ready.set()
            loop.close()
            return
        self._ready.set()
        try:
            loop.run_forever()
        finally:
            loop.close()

    async def _listen(self) -> None:
        # bind once here first: pymodbus only logs why it could not listen
        probe = socket.socket(socket.AF_INET6 if ":" in self.host else socket.AF_INET)
        probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            probe.bind((self.host, self.port))
            if self.port == 0:
                self.port = probe.getsockname()[1]
        except OSError as exc:
            raise OSError(f"modbus.bind/modbus.port: cannot listen on {self.host}:"
                          f"{self.port}: {exc.strerror or exc}") from None
        finally:
            probe.close()
        self._server = _Server(self, _Datastore(self), address=(self.host, self.port))
        await self._server.serve_forever(background=True)

    def close(self) -> None:
        loop = self._loop
        if loop is None or loop.is_closed():
            return

        async def stop():
            if self._server is not None:
                await self._server.shutdown()
            loop.stop()
        try:
            asyncio.run_coroutine_threadsafe(stop(), loop)
        except RuntimeError:
            return
        if self._thread is not None:
            self._thread.join(timeout=10.0)

    def status(self) -> dict[str, Any]:
        return {"fieldbus.modbus_endpoint": f"{self.host}:{self.port}",
                "fieldbus.modbus_closed_not_modbus": self.garbage,
                "fieldbus.modbus_refused_connections": self.refused,
                "fieldbus.modbus_replaced_silent_connections": self.evicted}


def _warn_throttled(log, message: str) -> None:
    """Once a second at most with an rclpy logger (a flood of bad writes); a plain
    logging.Logger (tests) has no throttle."""
    if hasattr(log, "isEnabledFor"):
        log.warning(message)
    else:
        log.warning(message, throttle_duration_sec=1.0)
