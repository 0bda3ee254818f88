"""The Modbus/TCP server in this process on a gateway fed by a real run (no ROS): the little
word order, the drive outputs, and a connection beyond the limit with nobody silent."""
from __future__ import annotations

import logging
import socket
import time

from pymodbus.client import ModbusTcpClient

from crane_brake_sim.fieldbus.io_map import io_map
from crane_brake_sim.fieldbus.modbus_server import ModbusGatewayServer
from crane_brake_sim.fieldbus.registers import unpack
from crane_brake_sim.model.actions import SpeedCommand
from test_fieldbus_gateway import BRAKES, Bench, _feed, _run

LOG = logging.getLogger("test_modbus")


def _server(b, **kw):
    return ModbusGatewayServer(b.gw, host="127.0.0.1", port=0, log=LOG, **kw).start()


def test_little_word_order_and_every_register_of_a_real_run():
    b = Bench()
    srv = _server(b, word_order="little")
    try:
        run = _run()
        _feed(b.gw, run, 0.3, chunk=0.05)
        c = ModbusTcpClient("127.0.0.1", port=srv.port, timeout=30, retries=0)
        assert c.connect()
        regs = c.read_input_registers(0, count=19, device_id=1).registers
        raw = b.gw.inputs.raw
        for s in io_map(BRAKES):
            if s.table == "input_register":
                words = regs[s.address:s.address + s.registers]
                assert unpack(s, words, "little") == raw[s.name], s.name
        # the low word first: the sample index (300 at 0.3 s) is all in the first register
        assert regs[16] == raw["sample_index"] == 300 and regs[17] == 0
        c.close()
    finally:
        srv.close()


def test_drive_outputs_over_modbus():
    b = Bench(owns="stop,brakes,drive")
    srv = _server(b)
    try:
        c = ModbusTcpClient("127.0.0.1", port=srv.port, timeout=30, retries=0)
        assert c.connect()
        assert not c.write_coils(0, [True, True, False, True, True], device_id=1).isError()
        assert not c.write_registers(0, [1, 2**16 - 5000], device_id=1).isError()  # -500.0
        assert b.actions() == [SpeedCommand(-500.0)] and b.stops() == []
        assert not c.write_coil(1, False, device_id=1).isError()
        assert b.stops() == ["fieldbus_drive_disabled"]
        c.close()
    finally:
        srv.close()


def test_a_connection_beyond_the_limit_is_closed_when_nobody_is_silent():
    b = Bench()
    srv = _server(b, max_connections=1)
    try:
        c = ModbusTcpClient("127.0.0.1", port=srv.port, timeout=30, retries=0)
        assert c.connect()
        assert not c.read_coils(0, count=1, device_id=1).isError()
        extra = socket.create_connection(("127.0.0.1", srv.port), timeout=30)
        assert extra.recv(10) == b""                 # closed at once: c was not silent
        extra.close()
        assert not c.read_coils(0, count=1, device_id=1).isError()
        deadline = time.monotonic() + 30
        while srv.refused < 1 and time.monotonic() < deadline:
            time.sleep(0.01)
        assert srv.refused == 1 and srv.status()["fieldbus.modbus_refused_connections"] == 1
        c.close()
    finally:
        srv.close()
