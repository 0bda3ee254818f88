"""The soft PLC's tests: in lockstep (one scan per 10 ms step: the same on any machine under any
load) on the crane_sim fixture, and one in ``sim`` mode at real time with its own 10 ms cycle."""
from __future__ import annotations

import threading
import time

import pytest
from pymodbus.client import ModbusTcpClient

from soft_plc import SoftPlc

from crane_brake_sim.testing.harness import NodeProcess, Peer, reserve_domain

GATEWAY = {"modbus.enabled": True, "modbus.port": 0, "modbus.watchdog_ms": 1000.0}
WAIT_S = 120.0


def _plc(sim, **kw) -> SoftPlc:
    sim.step()
    host, port = sim.status()["real-time"]["fieldbus.modbus_endpoint"].rsplit(":", 1)
    client = ModbusTcpClient(host, port=int(port), timeout=30, retries=0)
    assert client.connect()
    return SoftPlc(client, **kw)


def _scan_until(sim, plc, done, max_s: float) -> bool:
    """A scan, then a step (its writes apply at the step's start), until ``done()``."""
    end = sim.time_s + max_s
    while sim.time_s < end:
        plc.scan()
        if done():
            return True
        sim.step()
    return False


@pytest.mark.crane_sim(params=GATEWAY, step_s=0.01)
def test_overspeed_trip_and_healthy_brakes(crane_sim):
    sim = crane_sim
    plc = _plc(sim, overspeed_rpm=820.0)
    plc.scan()
    sim.step()
    sim.speed_command(900.0)          # the drive (ROS) runs the hoist too fast
    assert _scan_until(sim, plc, lambda: plc.tripped_by, max_s=10.0)
    t_trip = sim.time_s
    assert plc.tripped_by.startswith("overspeed") and plc.last.motor_rpm > 820.0
    assert _scan_until(sim, plc, lambda: sim.status()["real-time"].get("phase") == "held"
                       or sim.outcome().held, max_s=5.0)
    _scan_until(sim, plc, lambda: False, max_s=2.0)   # the monitor's budget and more
    out = sim.outcome()
    assert out.held and out.stop_source == "modbus"
    assert float(sim.status()["real-time"]["stop.model_time_s"]) == pytest.approx(t_trip,
                                                                                    abs=1e-9)
    assert not plc.brake_failure
    plc.client.close()


@pytest.mark.crane_sim(params={**GATEWAY, "rope_length_m": 30.0}, step_s=0.01)
def test_hoist_limit_trip(crane_sim):
    sim = crane_sim
    plc = _plc(sim)
    start = plc.read().hook_mm
    plc.hoist_limit_mm = start + 100
    assert _scan_until(sim, plc, lambda: plc.tripped_by, max_s=10.0)
    assert plc.tripped_by.startswith("hoist limit")
    assert plc.last.hook_mm > start + 100
    assert _scan_until(sim, plc, lambda: sim.outcome().held, max_s=5.0)
    assert sim.outcome().stop_source == "modbus"
    plc.client.close()


@pytest.mark.crane_sim(params={**GATEWAY, "rope_length_m": 30.0,
                               "brakes.brake4.failed": True, "brakes.brake6.failed": True},
                       step_s=0.01)
def test_brake_monitor_finds_brakes_that_drop_and_do_not_hold(crane_sim):
    sim = crane_sim
    plc = _plc(sim, brake_budget_s=1.0)
    plc.hoist_limit_mm = plc.read().hook_mm + 20
    assert _scan_until(sim, plc, lambda: plc.tripped_by, max_s=10.0)
    t_trip = sim.time_s
    assert _scan_until(sim, plc, lambda: plc.brake_failure, max_s=5.0)
    x = plc.last
    assert not any(x.brakes_lifted) and abs(x.drum_rpm) > plc.brake_stop_rpm
    # every contact dropped t_bs + 20 ms after the stop; the failure 1 s after that
    assert x.sim_time_ms / 1e3 == pytest.approx(t_trip + 0.2 + 0.02 + 1.0, abs=0.025)
    assert "brake failure" in plc.log[-1]
    plc.client.close()


def test_soft_plc_at_real_time_in_sim_mode(tmp_path):
    domain = reserve_domain()
    node = NodeProcess(tmp_path, domain.domain_id,
                       {**GATEWAY, "modbus.watchdog_ms": 10000.0, "clock_mode": "sim",
                        "rope_length_m": 30.0})
    peer = Peer(domain.domain_id)
    stop = threading.Event()
    try:
        status = peer.wait_status(lambda s: "fieldbus.modbus_endpoint" in s.get("real-time",
                                                                              {}),
                                  WAIT_S, "the gateway on status")
        host, port = status["real-time"]["fieldbus.modbus_endpoint"].rsplit(":", 1)
        client = ModbusTcpClient(host, port=int(port), timeout=30, retries=0)
        assert client.connect()
        plc = SoftPlc(client)
        plc.hoist_limit_mm = plc.read().hook_mm + 50
        worker = threading.Thread(target=plc.run, args=(stop,), daemon=True)
        worker.start()
        status = peer.wait_status(lambda s: s["real-time"].get("stop.source"), WAIT_S,
                                  "the PLC's stop")
        assert status["real-time"]["stop.source"] == "modbus"
        assert plc.tripped_by.startswith("hoist limit")
        n = plc.scans
        deadline = time.monotonic() + WAIT_S
        while plc.scans < n + 10:          # it keeps scanning
            assert time.monotonic() < deadline and worker.is_alive()
            time.sleep(0.05)
    finally:
        stop.set()
        peer.close()
        rc = node.stop()
        domain.release()
    assert rc == 0, node.log()


@pytest.mark.crane_sim(params={**GATEWAY, "fieldbus.owns": "stop,brakes,drive",
                               "rope_length_m": 30.0, "brakes.brake4.failed": True,
                               "brakes.brake6.failed": True}, step_s=0.01)
def test_brake_failure_the_plc_has_the_drive_take_over(crane_sim):
    sim = crane_sim
    plc = _plc(sim, brake_budget_s=0.2, owns_drive=True)
    plc.hoist_limit_mm = plc.read().hook_mm + 20
    assert _scan_until(sim, plc, lambda: plc.tripped_by, max_s=10.0)
    assert _scan_until(sim, plc, lambda: plc.brake_failure, max_s=5.0)
    # drive enable 0 for one scan, then 1: the gateway's takeover edge
    assert _scan_until(sim, plc, lambda: any(a["type"] == "DriveTakeover"
                                             for a in sim.actions()), max_s=1.0)
    [takeover] = [a for a in sim.actions() if a["type"] == "DriveTakeover"]
    assert takeover["source"] == "modbus"
    assert _scan_until(sim, plc, lambda: sim.outcome().final, max_s=5.0)
    out = sim.outcome()
    assert out.outcome == "drive_holding", out.final_reason
    assert "the drive holding the load at zero speed" in out.final_reason
    assert abs(plc.last.motor_rpm) < 1.0 and out.refused_actions == 0
    plc.client.close()
