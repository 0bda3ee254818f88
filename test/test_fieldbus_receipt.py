"""A write's receipt instant: stamped where the server's socket delivered it (in the servers'
process), carried with the write to the gateway, onto its commands, and in wall mode into
the queue's stamp (the node clock at that instant, never behind what the loop has taken).
Checked by the order of steady-clock readings, not by how long anything takes."""
from __future__ import annotations

import logging
import time

from pymodbus.client import ModbusTcpClient

from crane_brake_sim.fieldbus.modbus_server import ModbusGatewayServer
from crane_brake_sim.fieldbus.server_process import GatewayServerProcess
from crane_brake_sim.model.actions import SpeedCommand
from crane_brake_sim.runtime.clock import LockstepClock, WallClock
from crane_brake_sim.runtime.commands import ApplyAction, CommandQueue, EmergencyStop
from test_fieldbus_gateway import BRAKES, Bench

LOG = logging.getLogger("test_receipt")
P = 1_000_000


def test_the_gateway_puts_the_receipt_instant_on_its_commands_and_only_a_writes():
    b = Bench(owns="stop,brakes,drive", watchdog_ms=50.0)
    b.gw.write("modbus", "c1", {"stop_channel": 1, "drive_enable": 1, "brake_1_release": 1,
                                "brake_2_release": 1, "heartbeat": 1}, received_ns=111)
    first = len(b.sent)                               # (what the take-over sent)
    b.gw.write("modbus", "c1", {"speed_setpoint": 700.0}, received_ns=222)
    assert [c.received_mono_ns for c in b.sent] == [111] * first + [222]
    assert b.sent[-1].action.rpm == 700.0
    b.t_ns = 10**9                                    # the heartbeat frozen: its stop
    b.gw.check_watchdog()
    assert isinstance(b.sent[-1], EmergencyStop) and b.sent[-1].received_mono_ns == 0


def test_wall_mode_stamps_a_command_at_its_receipt_not_behind_the_model():
    wall = [5 * 10**12]
    clock = WallClock(P, read_ns=lambda: wall[0])
    q = CommandQueue(clock)
    clock.restart(q, P, 1000.0)                 # the loop has taken up to now
    wall[0] += 10 * P                           # 10 ms on
    before = time.monotonic_ns()
    cmd = ApplyAction(received_mono_ns=before - 3 * P)   # received 3 ms before
    q.put(cmd)
    after = time.monotonic_ns()
    # the node clock then: now - (put - receipt), put within [before, after]
    assert wall[0] - 3 * P - (after - before) <= cmd.t_ns <= wall[0] - 3 * P
    # received before the loop last took: at that instant, not earlier
    with q.cond:
        q.taken_ns = wall[0] - P
    old = q.put(ApplyAction(received_mono_ns=time.monotonic_ns() - 10**9))
    assert old.t_ns == wall[0] - P
    # no receipt instant: the clock reading, as before
    assert q.put(ApplyAction()).t_ns == wall[0]


def test_lockstep_stamps_with_the_step_whatever_the_receipt():
    clock = LockstepClock(10 * P)
    q = CommandQueue(clock)
    clock._ns_now = 7 * P
    cmd = q.put(ApplyAction(received_mono_ns=time.monotonic_ns() - 10**9))
    assert cmd.t_ns == 7 * P


def _speed_write(port: int) -> tuple[int, int]:
    c = ModbusTcpClient("127.0.0.1", port=port, timeout=30, retries=0)
    assert c.connect()
    assert not c.write_coils(0, [True, True, False, True, True], device_id=1).isError()
    assert not c.write_registers(0, [1], device_id=1).isError()
    before = time.monotonic_ns()
    assert not c.write_register(1, 7000, device_id=1).isError()     # 700.0 rpm
    after = time.monotonic_ns()
    c.close()
    return before, after


def _speed_commands(b) -> list:
    """The gateway's commands of the 700 rpm write (the take-over sends its own)."""
    return [c for c in b.sent if isinstance(c, ApplyAction) and c.action == SpeedCommand(700.0)]


def test_the_modbus_server_stamps_a_write_where_its_socket_delivered_it():
    b = Bench(owns="stop,brakes,drive")
    srv = ModbusGatewayServer(b.gw, host="127.0.0.1", port=0, log=LOG).start()
    try:
        before, after = _speed_write(srv.port)
    finally:
        srv.close()
    speed = _speed_commands(b)
    assert len(speed) == 1 and before < speed[0].received_mono_ns < after


def test_the_receipt_instant_comes_from_the_servers_process():
    b = Bench(owns="stop,brakes,drive")
    proc = GatewayServerProcess(b.gw, BRAKES, modbus=dict(host="127.0.0.1", port=0),
                                opcua=None, log=LOG).start()
    try:
        port = int(proc.status()["fieldbus.modbus_endpoint"].rsplit(":", 1)[1])
        before, after = _speed_write(port)
        b.gw.drain_writes()             # (what the node's next tick does: the ring's writes)
        speed = _speed_commands(b)
        # stamped in the child (one steady clock for the machine's processes), before the
        # node's gateway had it
        assert len(speed) == 1 and before < speed[0].received_mono_ns < after
        t_gateway = [t0 for t0, cmd, *_ in b.gw.sent if cmd is speed[0]][0]
        assert speed[0].received_mono_ns < t_gateway
    finally:
        proc.close()


def _heartbeat_gateway(wall: bool):
    from crane_brake_sim.fieldbus.gateway import FieldbusGateway, GatewaySettings
    from crane_brake_sim.fieldbus.io_map import io_map

    clock = [10**15]
    sent = []
    gw = FieldbusGateway(io_map(BRAKES), BRAKES, GatewaySettings(watchdog_ms={"modbus": 50.0}),
                         submit=sent.append, now_ns=lambda: clock[0],
                         request_reset=lambda src: (True, ""), log=LOG, wall_clock=wall)
    return gw, clock, sent


def test_wall_mode_dates_a_heartbeat_at_its_receipt_sim_and_lockstep_at_its_handling():
    """A heartbeat may wait in the ring for a tick: in wall mode the watchdog counts from
    where the server received it (30 ms before it was handled here), as the queue stamps a
    command; on a simulated clock from the instant it is handled."""
    for wall, trips in ((True, 1), (False, 0)):
        gw, clock, sent = _heartbeat_gateway(wall)
        gw.write("modbus", "c1", {"stop_channel": 1, "heartbeat": 1})     # the take-over
        gw.write("modbus", "c1", {"heartbeat": 2}, received_ns=time.monotonic_ns() - 30 * P)
        clock[0] += 25 * P                 # 25 ms later on the node clock: 55 ms or 25 ms
        gw.check_watchdog()
        assert gw.trips == trips, wall
        assert [c.source for c in sent if isinstance(c, EmergencyStop)] == (
            ["fieldbus_watchdog"] if trips else [])
