"""brake_sim_node parameters, limit switch and SIGTERM, with real rclpy peers over DDS.

The node runs in lockstep as a subprocess on a ROS domain of its own (localhost discovery),
started with a parameter override; this test process talks to its parameter services like
``ros2 param`` does, and steps it. Covered: every config key is a parameter with a descriptor (unit, range, when it
applies); invalid values are rejected with a reason while the node keeps running; an accepted
change that cannot apply mid-run is held until the reset; the limit switch stops the crane by
itself; SIGTERM finishes the recording.
"""
from __future__ import annotations

import json
import math
import signal

import pytest
from rcl_interfaces.msg import ParameterType

from crane_brake_sim.model.parameters import load_config
from crane_brake_sim.numerics.simulator import BrakingSimulator
from crane_brake_sim.recording import run_metadata as RM
from crane_brake_sim.testing.sim import module_fixtures


# the first step publishes t = 0 and the step: from then on one sample per step
sim, node, peer = module_fixtures("node_params", {"rope_length_m": 20.0,
                                                  "status_rate_hz": 10.0}, first_step=True)


@pytest.fixture
def still_publishing(sim, peer):
    def check(n=50):
        before = peer.count("rope_force")
        sim.step(n)
        assert peer.count("rope_force") == before + n
    return check


def test_every_config_key_is_a_described_parameter(peer):
    cfg = load_config()
    keys = sorted(cfg.values)
    got = peer.get_parameters(["rope_length_m", "motor_speed_rpm", "girder_modes", "record"])
    assert got["rope_length_m"] == 20.0  # the start-up override
    assert got["motor_speed_rpm"] == cfg.motor_speed_rpm
    assert got["girder_modes"] == cfg.girder_modes and got["record"] is True
    desc = peer.describe_parameters(keys + ["config_file"])
    assert set(keys) <= set(desc)
    d = desc["motor_speed_rpm"]
    assert d.type == ParameterType.PARAMETER_DOUBLE
    assert "rpm" in d.description and "applies at next reset" in d.description
    assert (d.floating_point_range[0].from_value, d.floating_point_range[0].to_value) == (-3000,
                                                                                          3000)
    d = desc["girder_modes"]
    assert d.type == ParameterType.PARAMETER_INTEGER
    assert (d.integer_range[0].from_value, d.integer_range[0].to_value) == (1, 40)
    d = desc["brakes.brake4.capacity_Nm"]
    assert "N m" in d.description and d.floating_point_range[0].to_value > 0
    assert desc["brakes.brake6.failed"].type == ParameterType.PARAMETER_BOOL
    assert "J4" in desc["brakes.brake4.body"].additional_constraints
    assert "applies at once" in desc["status_rate_hz"].description
    assert desc["config_file"].read_only


def test_invalid_values_are_rejected_with_a_reason(peer, still_publishing):
    # out of the descriptor's range: rclpy's own check
    r = peer.set_parameter("motor_speed_rpm", 5000.0)
    assert not r.successful and "out of range" in r.reason.lower()
    # within range but against the rest of the configuration: the schema's cross-check
    r = peer.set_parameter("rope_length_m", 50.0)
    assert not r.successful
    assert "rope_length_m = 50: must be <= lower limit switch length 43 m" in r.reason
    # exclusive minimum, checked by the schema
    r = peer.set_parameter("crane.girder.span_m", 0.0)
    assert not r.successful and "crane.girder.span_m" in r.reason and "> 0" in r.reason
    r = peer.set_parameter("brakes.brake4.body", "J2")
    assert not r.successful and "one of J1, J3, J4, J6" in r.reason
    # wrong type
    r = peer.set_parameter("payload_mass_kg", "heavy")
    assert not r.successful
    # an atomic set with one bad value changes nothing
    r = peer.set_parameters({"payload_mass_kg": 20000.0, "trolley_position_m": 26.0})
    assert not r.successful and "trolley_position_m" in r.reason
    assert peer.get_parameters(["payload_mass_kg"])["payload_mass_kg"] == 32816.0
    still_publishing()
    assert peer.last_status()["real-time"]["pending_until_reset"] == ""


def test_live_parameter_applies_at_once(peer, still_publishing):
    r = peer.set_parameter("status_rate_hz", 20.0)
    assert r.successful and "applied now: status_rate_hz" in r.reason
    n = len(peer.statuses)
    still_publishing(200)  # 0.2 s at 20 Hz: 4 periodic status messages
    assert len(peer.statuses) - n == 4


def test_non_live_change_waits_for_reset_then_lowering_hits_lower_limit(sim, peer, node,
                                                                       still_publishing):
    cfg = load_config()
    r = peer.set_parameters({"motor_speed_rpm": -712.0, "rope_length_m": 42.8})
    assert r.successful
    assert "applies at next reset" in r.reason and "motor_speed_rpm" in r.reason
    # the running run is untouched: still hoisting
    still_publishing(100)  # (a periodic status comes with it)
    assert "rope_length_m" in sim.status()["real-time"]["pending_until_reset"]
    assert "motor_speed_rpm" in sim.status()["real-time"]["pending_until_reset"]
    assert sim.latest("joint_states").velocity[0] > 0
    res = peer.trigger("reset")
    assert res.success and "motor_speed_rpm = -712" in res.message, res.message
    sim.reset_client_view()
    sim.step(51)
    st = sim.status()
    assert st["real-time"]["run"] == "2"
    assert st["real-time"]["pending_until_reset"] == ""
    origin = int(st["real-time"]["run_origin_ns"])
    js = sim.latest("joint_states")
    assert js.velocity[0] == pytest.approx(-712.0 * 2 * math.pi / 60, rel=1e-6)
    assert js.velocity[-1] < 0  # lowering
    # the limit switch at 43 m fires by itself, about 2 s later, and the crane is held
    assert sim.step_until(lambda s: s.phase == "held", max_s=10.0, steps_per_check=10)
    rt = sim.status()["real-time"]
    assert rt["stop.source"] == "limit_switch" and "lower" in rt["stop.detail"]
    assert rt["stop_requests"] == "0"
    expected = BrakingSimulator(cfg.with_overrides(
        {"motor_speed_rpm": -712.0, "rope_length_m": 42.8}), sample_rate_hz=1000.0)
    t_limit = expected.limit_switch_time_s
    assert float(rt["stop.model_time_s"]) == pytest.approx(t_limit, abs=1e-9)
    assert int(rt["stop.stamp_ns"]) == origin + round(t_limit * 1e9)
    phases = peer.phases(run=2)
    assert phases[0] == "running" and "braking" in phases and phases[-1] == "held"
    # a stop after the limit switch changes nothing
    res = peer.trigger("trigger_emergency_stop")
    assert res.success and "limit_switch" in res.message and "changed nothing" in res.message


def test_sigterm_finishes_the_recording(sim, node, peer):
    from mcap.reader import make_reader

    current = peer.status_value("real-time", "mcap_file")
    peer.close()
    rc = node.stop(signal.SIGTERM)
    sim.close()
    assert rc == 0, node.log()
    files = node.mcap_files()
    assert len(files) == 2 and str(files[-1]) == current
    for path in files:
        with open(path, "rb") as f:
            reader = make_reader(f)
            summary = reader.get_summary()
            assert summary is not None and summary.statistics.message_count > 100
            meta = {m.name: m.metadata for m in reader.iter_metadata()}
        assert {RM.PARAMETERS_RECORD, "braking_summary", RM.RUN_RECORD} <= set(meta)
    assert meta[RM.RUN_RECORD]["finished_by"] == "shutdown"
    assert json.loads(meta[RM.PARAMETERS_RECORD]["parameters"])["motor_speed_rpm"] == -712.0
    # run 2 was stopped by the lower limit switch: so says its run record
    run2 = RM.read_run_metadata(files[-1])
    assert run2.stop_source == "limit_switch" and run2.stopped_by_limit_switch
    assert run2.run_extra["stop_detail"] and "lower" in run2.run_extra["stop_detail"]
    assert meta["braking_summary"]["stop_source"]
