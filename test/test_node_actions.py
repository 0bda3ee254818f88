"""What a safety controller does besides the stop, through the real node: brake release outputs,
brake faults set as parameters during the braking, the scenario's fault schedule, in lockstep
(equalities with the batch model) and on the wall clock with the look-ahead process (the
recorded run is reproduced exactly by ``simulate --from``, whenever the fault came)."""
from __future__ import annotations

import subprocess
import sys
import time

import numpy as np
import pytest
import yaml

from crane_brake_sim.model.actions import BrakeFault, BrakeRelease
from crane_brake_sim.model.parameters import config_dir, load_config
from crane_brake_sim.numerics.batch import simulate
from crane_brake_sim.numerics.simulator import BrakingSimulator
from crane_brake_sim.recording.mcap_reader import read_run
from crane_brake_sim.testing import CraneSim
from crane_brake_sim.testing.harness import matched_peer, reserve_domain, running_node

RATE_HZ = 1000.0
WAIT_S = 120.0
SCENARIO_B = config_dir() / "scenarios" / "scenario_b.yaml"


def _replay(path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "crane_brake_sim.cli", "simulate", "--from",
                           str(path), "--tolerance-torque", "1e-6", "--tolerance-force", "1e-5",
                           "--tolerance-moment", "1e-4"], capture_output=True, text=True,
                          timeout=WAIT_S)


def _batch(config, inputs, t_end):
    """The batch model with the stop / actions at the same instants as the node."""
    sim = BrakingSimulator(config, sample_rate_hz=RATE_HZ)
    blocks = []
    for t, what in inputs:
        blocks.append(sim.advance_to(t))
        if what == "stop":
            sim.trigger_emergency_stop(t, source="test")
        else:
            sim.apply(what, t)
    blocks.append(sim.advance_to(t_end))
    from crane_brake_sim.model.telemetry import Telemetry

    return Telemetry.concatenate([b for b in blocks if len(b)]), sim


def _braking_time(tel, stop_t) -> float:
    moving = np.abs(tel.body_speed_rad_s[:, list(tel.body_names).index("J5")]) > 1e-9
    last = np.flatnonzero(moving & (tel.time_s >= stop_t))
    return float(tel.time_s[last[-1]] - stop_t)


def test_brake_fault_parameter_during_braking_is_exact_and_replayed(tmp_path):
    with CraneSim(tmp_path, scenario=SCENARIO_B, step_s=0.005) as sim:
        sim.run_for(0.1)
        sim.stop()
        sim.run_for(0.35)
        r = sim.set_parameters({"brakes.brake4.capacity_factor": 0.0})
        assert r.successful, r.reason
        assert "acting on the current run now" in r.reason
        assert sim.step_until(lambda s: s.phase == "held", max_s=10.0)
        sim.run_for(0.1)
        assert sim.applied_actions() == 1
        path = sim.status()["real-time"]["mcap_file"]
    rec = read_run(path)
    [action] = rec.actions
    assert action["type"] == "BrakeFault" and action["source"] == "parameter"
    assert action["brake"] == "brake4" and action["capacity_factor"] == 0.0
    t_stop = 0.1
    assert rec.stop_time_s == pytest.approx(t_stop, abs=1e-12)
    assert action["t_s"] == pytest.approx(t_stop + 0.35, abs=1e-12)
    cfg = load_config(SCENARIO_B)
    tel, _ = _batch(cfg, [(t_stop, "stop"), (action["t_s"], BrakeFault("brake4",
                                                                        capacity_factor=0.0))],
                    float(rec.time_s[-1]))
    k = np.rint(rec.time_s * RATE_HZ).astype(int)
    assert np.max(np.abs(rec.shaft_torque_Nm - tel.shaft_torque_Nm[k])) < 1e-6
    # a stop between "both brakes" and "brake 4 failed from the start"
    both, _ = _batch(cfg, [(t_stop, "stop")], 4.0)
    failed, _ = _batch(cfg.with_overrides({"brakes.brake4.failed": True}), [(t_stop, "stop")],
                       6.0)
    times = [_braking_time(x, t_stop) for x in (both, tel, failed)]
    assert times[0] < times[1] < times[2], times
    res = _replay(path)
    assert res.returncode == 0, res.stdout + res.stderr


def test_brake_release_output_drops_one_brake_while_the_drive_holds(tmp_path):
    """A brake test as a controller runs it: the drive brings the hook to rest and holds it,
    one brake is dropped, then the emergency stop removes the drive and the brakes carry."""
    from crane_brake_sim.model.actions import SpeedCommand

    with CraneSim(tmp_path, {"rope_length_m": 10.0}, step_s=0.005) as sim:
        sim.run_for(0.1)
        sim.speed_command(0.0)
        sim.run_for(1.5)
        sim.release_brake("brake4", False)
        assert sim.step_until(lambda s: s.phase == "held", max_s=5.0)
        assert sim.status()["mechanism"].get("stop_time_s", "") in ("", "nan", "None")
        sim.stop()            # drive off, the other brake drops too
        assert sim.step_until(lambda s: s.phase == "held", max_s=5.0)
        sim.run_for(0.5)
        held = sim.latest("brake_torques")
        assert sim.applied_actions() == 2
        path = sim.status()["real-time"]["mcap_file"]
    # both brakes carry the load once the drive is off
    assert held.effort[0] > 0 and held.effort[1] > 0
    rec = read_run(path)
    assert [a["type"] for a in rec.actions] == ["SpeedCommand", "BrakeRelease"]
    release = rec.actions[1]
    assert release == {"t_s": pytest.approx(1.6, abs=1e-12), "source": "topic",
                       "type": "BrakeRelease", "brake": "brake4", "released": False}
    cfg = load_config(overrides={"rope_length_m": 10.0})
    tel, _ = _batch(cfg, [(0.1, SpeedCommand(0.0)), (1.6, BrakeRelease("brake4", False)),
                          (rec.stop_time_s, "stop")], float(rec.time_s[-1]))
    k = np.rint(rec.time_s * RATE_HZ).astype(int)
    assert np.max(np.abs(rec.brake_torque_Nm - tel.brake_torque_Nm[k])) < 1e-6
    assert np.max(np.abs(rec.shaft_torque_Nm - tel.shaft_torque_Nm[k])) < 1e-6
    assert _replay(path).returncode == 0


def test_fault_schedule_from_yaml_runs_in_the_node_as_in_the_cli(tmp_path):
    scenario = tmp_path / "b_faults.yaml"
    scenario.write_text(yaml.safe_dump({
        "extends": str(SCENARIO_B),
        "simulation": {"pre_stop_s": 0.1},
        "faults": [{"at_s": 0.35, "brake": "brake4", "capacity_factor": 0.0},
                   {"at_s": -0.05, "sensor": "load_cell", "mode": "stuck"}]}))
    with CraneSim(tmp_path / "node", scenario=scenario, step_s=0.005) as sim:
        sim.run_for(0.1)
        sim.stop()
        assert sim.step_until(lambda s: s.phase == "held", max_s=10.0)
        sim.run_for(0.1)
        assert sim.applied_actions() == 2
        path = sim.status()["real-time"]["mcap_file"]
        loads = [(m.header.stamp.sec * 10**9 + m.header.stamp.nanosec, m)
                 for _, m in sim.peer.decoded("sensors/load_cell")]
    rec = read_run(path)
    assert [(a["type"], a["source"]) for a in rec.actions] == [("SensorFault", "schedule"),
                                                               ("BrakeFault", "schedule")]
    assert rec.actions[0]["t_s"] == pytest.approx(0.05, abs=1e-12)
    assert rec.actions[1]["t_s"] == pytest.approx(0.45, abs=1e-12)
    # the load cell reads the same from 0.05 s on, although the rope force changes a lot
    after = [m.wrench.force.z for ns, m in loads if ns >= 50_000_000]
    assert len(set(after)) == 1 and np.ptp(rec.rope_force_N) > 1e4
    # the CLI's batch run of the same scenario: the same torques
    cfg = load_config(scenario)
    batch = simulate(cfg, duration_s=float(rec.time_s[-1]) - 0.1, sample_rate_hz=RATE_HZ)
    k = np.rint(rec.time_s * RATE_HZ).astype(int)
    assert np.max(np.abs(rec.shaft_torque_Nm - batch.telemetry.shaft_torque_Nm[k])) < 1e-6
    assert _replay(path).returncode == 0


def test_wall_clock_fault_during_braking_recomputes_the_look_ahead(tmp_path):
    """Whenever the fault arrives (the machine may be loaded), the recorded run is the model's
    run with the fault at the recorded instant, every sample once."""
    domain = reserve_domain()
    try:
        with running_node(tmp_path, domain.domain_id, {"rope_length_m": 10.0}) as node:
            with matched_peer(node) as peer:
                res = peer.trigger("trigger_emergency_stop", timeout=WAIT_S)
                assert res.success, res.message
                time.sleep(0.15)
                r = peer.set_parameter("brakes.brake6.failed", True)
                assert r.successful, r.reason
                peer.wait_status(lambda s: s["real-time"].get("applied_actions") == "1",
                                 WAIT_S, "the fault applied")
                peer.wait_status(lambda s: s["mechanism"].get("phase") == "held", WAIT_S,
                                 "held")
                time.sleep(0.3)
            rc = node.stop()
        assert rc == 0, node.log()
    finally:
        domain.release()
    path = node.mcap_files()[0]
    rec = read_run(path)
    [action] = rec.actions
    assert action["brake"] == "brake6" and action["failed"] is True
    assert action["t_s"] > rec.stop_time_s
    k = np.rint(rec.time_s * RATE_HZ).astype(np.int64)
    assert np.array_equal(np.diff(k), np.ones(len(k) - 1, dtype=np.int64)), "a sample twice/lost"
    res = _replay(path)
    assert res.returncode == 0, res.stdout + res.stderr


def test_speed_command_and_a_category_1_stop_through_the_node(tmp_path):
    from crane_brake_sim.model.actions import SpeedCommand

    params = {"rope_length_m": 10.0, "stop_category": 1}
    with CraneSim(tmp_path, params, step_s=0.005) as sim:
        sim.run_for(0.1)
        sim.speed_command(356.0)
        sim.run_for(2.0)
        j2 = sim.latest("joint_states")
        rpm = j2.velocity[list(j2.name).index("J2")] * 60 / (2 * np.pi)
        sim.stop()
        assert sim.step_until(lambda s: s.phase == "held", max_s=10.0)
        sim.run_for(0.1)
        path = sim.status()["real-time"]["mcap_file"]
        outcome = sim.outcome()
    rec = read_run(path)
    [action] = rec.actions
    assert action["type"] == "SpeedCommand" and action["rpm"] == 356.0
    assert action["t_s"] == pytest.approx(0.1, abs=1e-12)
    cfg = load_config(overrides=params)
    tel, _ = _batch(cfg, [(0.1, SpeedCommand(356.0)), (rec.stop_time_s, "stop")],
                        float(rec.time_s[-1]))
    k = np.rint(rec.time_s * RATE_HZ).astype(int)
    assert np.max(np.abs(rec.shaft_torque_Nm - tel.shaft_torque_Nm[k])) < 1e-6
    # the drive followed the command (J2 is on the motor shaft)
    assert rpm == pytest.approx(356.0, abs=1.0)
    assert outcome.summary.get("stop_category") == "1", outcome.summary
    assert _replay(path).returncode == 0


def test_a_runaway_is_a_named_outcome_and_the_node_goes_on(tmp_path):
    params = {"motor_speed_rpm": -712.0, "rope_length_m": 10.0,
              "crane.rope.lower_limit_rope_length_m": 12.0, "safety.max_rope_length_m": 13.0,
              "brakes.brake4.failed": True, "brakes.brake6.failed": True}
    with CraneSim(tmp_path, params, step_s=0.01) as sim:
        sim.run_for(0.1)
        sim.stop()
        assert sim.step_until(lambda s: s.status.get("real-time", {}).get("outcome") != "",
                              max_s=5.0)
        assert sim.outcome().outcome == "runaway"
        t_end = sim.run_for(3.0)   # the rope is paid out meanwhile: the node goes on
        rt = sim.status()["real-time"]
        assert "model failed" not in rt.get("message", "")
        msg = sim.latest("rope_force")
        # every sample up to the end of the last step has come, with a finite value
        assert msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec == round(t_end * 1e9)
        assert np.isfinite(msg.wrench.force.z)
        path = rt["mcap_file"]
    meta = read_run(path).metadata
    assert meta.run_extra.get("outcome") == "runaway"


def test_drive_takeover_through_the_node_is_refused_applied_recorded_and_replayed(tmp_path):
    """Both brakes failed while lowering: the takeover is refused before the stop, applied
    after it (outcome drive_holding, final), refused as a repeat, a set-point beyond the creep
    speed refused; the recorded run is the batch model's and ``simulate --from`` re-runs it."""
    from crane_brake_sim.model.actions import DriveTakeover

    params = {"motor_speed_rpm": -712.0, "brakes.brake4.failed": True,
              "brakes.brake6.failed": True}
    with CraneSim(tmp_path, params, step_s=0.005) as sim:
        sim.run_for(0.05)
        sim.drive_takeover()
        sim.step()
        assert sim.refused_actions() == 1
        assert "the drive is on (running)" in sim.status()["real-time"]["last_refused"]
        sim.stop()
        sim.run_for(0.1)
        sim.drive_takeover()
        sim.step()
        assert sim.applied_actions() == 1
        assert "DriveTakeover" in sim.status()["real-time"]["last_action"]
        sim.drive_takeover()
        sim.speed_command(-500.0)
        sim.step()
        assert sim.refused_actions() == 3
        out = sim.wait_final(max_s=6.0)
        assert out.final and out.outcome == "drive_holding", out.final_reason
        path = sim.status()["real-time"]["mcap_file"]
    rec = read_run(path)
    [action] = rec.actions
    assert action["type"] == "DriveTakeover" and action["source"] == "topic"
    cfg = load_config(overrides=params)
    tel, model = _batch(cfg, [(rec.stop_time_s, "stop"), (action["t_s"], DriveTakeover())],
                        float(rec.time_s[-1]))
    assert model.outcome == "drive_holding"
    k = np.rint(rec.time_s * RATE_HZ).astype(int)
    assert np.max(np.abs(rec.shaft_torque_Nm - tel.shaft_torque_Nm[k])) < 1e-6
    res = _replay(path)
    assert res.returncode == 0, res.stdout + res.stderr
