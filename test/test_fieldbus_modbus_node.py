"""brake_sim_node with its Modbus/TCP server, driven by pymodbus's client over real sockets, in
lockstep (a client that writes between two steps is applied at the start of the next)."""
from __future__ import annotations

import socket
import subprocess
import sys
import time

import pytest
from pymodbus.client import ModbusTcpClient

from crane_brake_sim.fieldbus.io_map import STOP_SOURCES, io_map
from crane_brake_sim.fieldbus.registers import unpack
from crane_brake_sim.recording.mcap_reader import read_run
from crane_brake_sim.testing import CraneSim
from fieldbus_checks import kill_servers_and_see_the_watchdog_stop

STEP_S = 0.005
WAIT_S = 120.0
SIG = {s.name: s for s in io_map()}
UNIT = 1


def _endpoint(sim) -> tuple[str, int]:
    sim.step()
    host, port = sim.status()["real-time"]["fieldbus.modbus_endpoint"].rsplit(":", 1)
    return host, int(port)


def _client(sim) -> ModbusTcpClient:
    host, port = _endpoint(sim) if not hasattr(sim, "_mb") else sim._mb
    sim._mb = (host, port)
    c = ModbusTcpClient(host, port=port, timeout=30, retries=0)
    assert c.connect()
    return c


def _inputs(c) -> dict:
    """Every input of the map, as raw values."""
    regs = c.read_input_registers(0, count=19, device_id=UNIT)
    bits = c.read_discrete_inputs(0, count=10, device_id=UNIT)
    assert not regs.isError() and not bits.isError()
    out = {}
    for s in SIG.values():
        if s.table == "input_register":
            out[s.name] = unpack(s, regs.registers[s.address:s.address + s.registers])
        elif s.table == "discrete_input":
            out[s.name] = int(bits.bits[s.address])
    return out


def _ok(resp):
    assert not resp.isError(), resp
    return resp


def _replay(path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "crane_brake_sim.cli", "simulate", "--from",
                           str(path)], capture_output=True, text=True, timeout=WAIT_S)


def test_every_signal_a_stop_in_braking_a_reconnect_and_the_replay(tmp_path):
    params = {"modbus.enabled": True, "modbus.port": 0, "fieldbus.owns": "stop,brakes,drive",
              "modbus.watchdog_ms": 1000.0}
    with CraneSim(tmp_path, params, step_s=STEP_S) as sim:
        c = _client(sim)
        sim.step()
        raw = _inputs(c)
        assert raw["sample_index"] == round(sim.time_s * 1000) and raw["sim_time"] == round(
            sim.time_s * 1000)
        assert raw["run_index"] == 1 and raw["phase"] == 0 and raw["stop_source"] == 0
        assert raw["stop_latched"] == 0 and raw["outputs_owned"] == 0
        assert raw["brake_1_lifted"] == raw["brake_2_lifted"] == 1
        assert all(raw[f"{s}_ok"] == 1 for s in ("motor_encoder", "drum_encoder", "load_cell",
                                                  "hook_position"))
        assert SIG["motor_speed"].value_of(raw["motor_speed"]) == pytest.approx(712.0, abs=1.0)
        # gear ratio 81.7; one count of the drum encoder (8192/rev) in its 20 ms window
        assert SIG["drum_speed"].value_of(raw["drum_speed"]) == pytest.approx(
            712.0 / 81.7, abs=60 / 8192 / 0.02 + 0.01)
        assert raw["load_cell"] == pytest.approx(32816 * 9.81, rel=0.02)
        assert raw["motor_encoder_counts"] == pytest.approx(712 / 60 * sim.time_s * 2048,
                                                            abs=60)
        assert raw["drum_encoder_counts"] > 0 and raw["hook_position"] > 0
        # the take-over: coils first, then the heartbeat (as a PLC's first scan writes them)
        _ok(c.write_coils(0, [True, True, False, True, True], device_id=UNIT))
        _ok(c.write_registers(0, [1, 7120], device_id=UNIT))
        assert _ok(c.read_coils(0, count=5, device_id=UNIT)).bits[:5] == [True, True, False,
                                                                           True, True]
        assert _ok(c.read_holding_registers(0, count=2, device_id=UNIT)).registers == [1, 7120]
        hb = 1
        for _ in range(4):
            sim.step()
            hb += 1
            _ok(c.write_register(0, hb, device_id=UNIT))
        raw = _inputs(c)
        assert raw["outputs_owned"] == 1 and raw["heartbeat_echo"] == hb - 1
        assert sim.applied_actions() == 0      # 712 rpm, brakes lifted: nothing to change
        t_speed = sim.time_s
        _ok(c.write_register(1, 6000, device_id=UNIT))          # 600.0 rpm
        sim.step()
        t_drop = sim.time_s
        _ok(c.write_coil(4, False, device_id=UNIT))            # brake 2 (brake6) drops
        sim.step()
        assert sim.applied_actions() == 2
        for _ in range(10):
            hb += 1
            _ok(c.write_register(0, hb, device_id=UNIT))
            sim.step()
        t_stop = sim.time_s
        _ok(c.write_coil(0, False, device_id=UNIT))            # the stop channel
        sim.run_for(0.1)
        raw = _inputs(c)
        assert raw["phase"] == 1 and raw["stop_latched"] == 1
        assert raw["stop_source"] == STOP_SOURCES["modbus"]
        # in the middle of braking the controller's connection goes, and comes back
        c.close()
        sim.run_for(0.05)
        c = _client(sim)
        raw = _inputs(c)
        assert raw["outputs_owned"] == 0 and raw["phase"] == 1
        assert raw["stop_source"] == STOP_SOURCES["modbus"]      # the first stop counts
        hb += 1
        _ok(c.write_register(0, hb, device_id=UNIT))
        contacts = []
        while sim.time_s < t_stop + 0.4:
            sim.step()
            r = _inputs(c)
            contacts.append((sim.time_s, r["brake_1_lifted"], r["brake_2_lifted"]))
            hb += 1
            _ok(c.write_register(0, hb, device_id=UNIT))
        assert _inputs(c)["outputs_owned"] == 1
        assert sim.step_until(lambda s: s.phase == "held", max_s=10.0)
        rt = sim.status()["real-time"]
        path = rt["mcap_file"]
        assert rt["stop.source"] == "modbus"
        c.close()
    # brake 1 drops with the stop, brake 2 dropped before: their contacts t_bs + 20 ms later
    first_1 = next(t for t, b1, _ in contacts if not b1)
    assert t_stop + 0.2 + 0.02 - 1e-9 <= first_1 <= t_stop + 0.2 + 0.02 + STEP_S + 1e-9
    assert all(not b2 for t, _, b2 in contacts if t >= t_drop + 0.25), (t_drop, contacts)
    rec = read_run(path)
    assert rec.metadata.stop_source == "modbus"
    assert rec.stop_time_s == pytest.approx(t_stop, abs=1e-12)
    assert [(a["type"], a["source"]) for a in rec.actions] == [("SpeedCommand", "modbus"),
                                                               ("BrakeRelease", "modbus")]
    assert rec.actions[0]["t_s"] == pytest.approx(t_speed, abs=1e-12)
    assert rec.actions[0]["rpm"] == pytest.approx(600.0)
    assert rec.actions[1] == {"t_s": pytest.approx(t_drop, abs=1e-12), "source": "modbus",
                              "type": "BrakeRelease", "brake": "brake6", "released": False}
    res = _replay(path)
    assert res.returncode == 0, res.stdout + res.stderr


def _exc(resp) -> int:
    assert resp.isError(), resp
    return resp.exception_code


@pytest.mark.parametrize("server_process", [True, False], ids=["own_process", "threads"])
def test_bad_requests_garbage_stalled_clients_and_the_connection_limit(tmp_path,
                                                                       server_process):
    params = {"modbus.enabled": True, "modbus.port": 0, "modbus.max_connections": 3,
              "fieldbus.server_process": server_process}
    with CraneSim(tmp_path, params, step_s=STEP_S) as sim:
        c = _client(sim)
        sim.step()
        assert _exc(c.read_input_registers(18, count=2, device_id=UNIT)) == 2   # beyond
        assert _exc(c.read_discrete_inputs(10, count=1, device_id=UNIT)) == 2
        assert _ok(c.read_discrete_inputs(4, count=2, device_id=UNIT)).bits[:2] == [False,
                                                                                     False]
        assert _exc(c.write_coil(5, True, device_id=UNIT)) == 2        # brake 3: none here
        assert _exc(c.write_register(2, 1, device_id=UNIT)) == 2
        _ok(c.write_registers(0, [5, 100], device_id=UNIT))
        assert _exc(c.write_register(1, 30001, device_id=UNIT)) == 3   # 3000.1 rpm
        assert _exc(c.write_registers(0, [6, 30001], device_id=UNIT)) == 3
        assert _ok(c.read_holding_registers(0, count=2, device_id=UNIT)).registers == [5, 100]
        assert _exc(c.read_coils(0, count=1, device_id=7)) == 0x0B
        # garbage closes that connection only
        g = socket.create_connection(sim._mb, timeout=WAIT_S)
        g.sendall(b"GET / HTTP/1.1\r\nHost: crane\r\n\r\n")
        assert g.recv(100) == b""
        g.close()
        assert not c.read_coils(0, count=3, device_id=UNIT).isError()
        # stalled clients: one silent, one with half a request; nobody waits for them
        silent = socket.create_connection(sim._mb, timeout=WAIT_S)
        half = socket.create_connection(sim._mb, timeout=WAIT_S)
        half.sendall(bytes([0, 1, 0, 0, 0, 6, 1, 4]))
        for _ in range(3):
            sim.step()
            assert not c.read_input_registers(0, count=19, device_id=UNIT).isError()
        # the limit (3 here): a fourth replaces the one silent longest, after 2 s of silence
        time.sleep(2.2)
        d = ModbusTcpClient(*sim._mb[:1], port=sim._mb[1], timeout=30, retries=0)
        assert d.connect()
        assert not d.read_input_registers(0, count=2, device_id=UNIT).isError()
        sim.run_for(0.15)          # a status at least (status_rate_hz 10 of simulated time)
        rt = sim.status()["real-time"]
        assert int(rt["fieldbus.modbus_closed_not_modbus"]) == 1
        assert int(rt["fieldbus.modbus_replaced_silent_connections"]) == 1
        assert int(rt["fieldbus.modbus_connections"]) == 3
        for s in (silent, half):
            s.close()
        c.close()
        d.close()
        assert sim.node.alive


def test_watchdog_by_simulated_time_and_a_reset_request(tmp_path):
    params = {"modbus.enabled": True, "modbus.port": 0, "modbus.watchdog_ms": 50.0}
    with CraneSim(tmp_path, params, step_s=STEP_S) as sim:
        c = _client(sim)
        _ok(c.write_coil(0, True, device_id=UNIT))
        _ok(c.write_register(0, 1, device_id=UNIT))    # the take-over, at t0
        t0 = sim.time_s
        sim.run_for(0.05)                              # unchanged for 50 ms: not yet
        assert sim.status()["real-time"].get("stop.source") in (None, "")
        sim.step()                                     # 55 ms: the watchdog trips
        sim.step()
        rt = sim.status()["real-time"]
        assert rt["stop.source"] == "fieldbus_watchdog"
        assert float(rt["stop.model_time_s"]) == pytest.approx(t0 + 0.055, abs=1e-9)
        assert _inputs(c)["stop_source"] == STOP_SOURCES["fieldbus_watchdog"]
        # a new heartbeat, then a reset request: run 2, and it keeps running
        _ok(c.write_register(0, 2, device_id=UNIT))
        _ok(c.write_coil(2, True, device_id=UNIT))
        deadline = time.monotonic() + WAIT_S
        hb = 2
        while _inputs(c)["run_index"] != 2:
            assert time.monotonic() < deadline, "no reset"
            hb += 1
            _ok(c.write_register(0, hb, device_id=UNIT))
            sim.step()
        for _ in range(20):
            hb += 1
            _ok(c.write_register(0, hb, device_id=UNIT))
            sim.step()
        raw = _inputs(c)
        assert raw["stop_latched"] == 0 and raw["phase"] == 0 and raw["outputs_owned"] == 1
        c.close()


def test_the_servers_process_ending_is_a_watchdog_stop(tmp_path):
    """The servers run in a process of their own: if it dies the controller is lost."""
    params = {"modbus.enabled": True, "modbus.port": 0, "modbus.watchdog_ms": 60000.0}
    with CraneSim(tmp_path, params, step_s=STEP_S) as sim:
        c = _client(sim)
        _ok(c.write_coil(0, True, device_id=UNIT))
        _ok(c.write_register(0, 1, device_id=UNIT))    # the take-over
        sim.run_for(0.2)                               # (status: the servers' pid)
        rt = sim.status()["real-time"]
        assert rt.get("stop.source") in (None, "")
        pid = int(rt["fieldbus.server_pid"])
        assert pid != sim.node.proc.pid
        kill_servers_and_see_the_watchdog_stop(sim, pid, WAIT_S)   # (not the heartbeat's 60 s)
        c.close()
        assert sim.node.alive


def test_no_gateway_no_server_library():
    code = ("import sys, crane_brake_sim.ros.node; "
            "assert not {'pymodbus', 'asyncua'} & set(sys.modules), sys.modules.keys()")
    subprocess.run([sys.executable, "-c", code], check=True, timeout=WAIT_S)
