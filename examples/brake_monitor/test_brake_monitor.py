"""The brake monitor's tests on the crane_sim fixture (the crane_brake_sim pytest plugin).

The monitor runs in this process as a real rclpy node, attached to the fixture's client
(:meth:`CraneSim.attach`): each step of 10 ms returns once the monitor has taken the step's
samples, and what it published is acknowledged by the node before the next step, so a stop it
trips on a sample is applied at the start of the next step. The verdicts and the crane's
outcomes are the same on any machine under any load. Each test steps until the outcome is
*final* (:meth:`CraneSim.wait_final`), not merely held.

Not here yet: the drive taking over when the brakes fail (the model has no drive re-enable
after a category-0 stop yet): the monitor's "hold" command is refused by the node, and the
tests say so.
"""
import pytest

from brake_monitor import BrakeMonitor

STEP_S = 0.01
LOWERING = {"motor_speed_rpm": -712.0}


def monitored(sim, **settings) -> BrakeMonitor:
    monitor = BrakeMonitor(context=sim.context, **settings)
    sim.attach(monitor)
    return monitor


def run_until_tripped(sim, monitor, max_s: float = 1.0) -> None:
    """Step until the monitor trips, and once more: its stop acts at that step's start."""
    while not monitor.tripped_by and sim.time_s < max_s:
        sim.step()
    assert monitor.tripped_by, "the monitor did not trip"
    sim.step()


def run_until_verdict(sim, monitor, max_s: float = 3.0) -> None:
    end = sim.time_s + max_s
    while not monitor.verdict and sim.time_s < end:
        sim.step()
    assert monitor.verdict, f"no verdict by t = {sim.time_s:.2f} s"


def stopped_after_the_trip(sim, monitor) -> float:
    """The stop is applied at the start of the step after the one the monitor tripped in (the
    instant of the step's last sample: the very instant it tripped on, if that was the last;
    one step later, if it was the first step's first sample, at 0)."""
    out = sim.outcome()
    assert out.stop_source == "topic"
    assert monitor.stop_ns / 1e9 <= out.stop_time_s <= monitor.stop_ns / 1e9 + STEP_S + 1e-9
    return out.stop_time_s


@pytest.mark.crane_sim(step_s=STEP_S)
def test_normal_stop_is_held_within_the_budgets_and_final(crane_sim):
    monitor = monitored(crane_sim)
    crane_sim.run_for(0.1)
    monitor.request_stop()
    run_until_tripped(crane_sim, monitor)
    stopped_after_the_trip(crane_sim, monitor)
    run_until_verdict(crane_sim, monitor)
    assert monitor.verdict == "held"
    out = crane_sim.wait_final(max_s=5.0)
    assert out.final and out.outcome == "held", out.final_reason
    # the monitor's hook travel from the drum encoder against the model's exact positions
    # (hook travel = r x drum rotation, r = drum radius / reeving)
    true_travel = (abs(out.held_drum_angle_rad - out.stop_drum_angle_rad)
                   * out.hook_travel_per_drum_rad_m)
    assert out.hook_travel_per_drum_rad_m == pytest.approx(out.drum_radius_m / out.reeving)
    assert monitor.distance_m == pytest.approx(true_travel, abs=0.01)
    assert monitor.distance_m < monitor.p["distance_budget_m"]
    assert out.refused_actions == 0


@pytest.mark.crane_sim(params={"brakes.brake4.failed": True}, step_s=STEP_S)
def test_brake_4_failed_one_brake_still_holds(crane_sim):
    monitor = monitored(crane_sim)
    crane_sim.run_for(0.1)
    monitor.request_stop()
    run_until_tripped(crane_sim, monitor)
    run_until_verdict(crane_sim, monitor)
    out = crane_sim.wait_final(max_s=5.0)
    assert out.final, out.final_reason
    assert monitor.verdict == "held" and out.outcome == "held"
    assert out.final_brake_torque_Nm["brake4"] == 0.0


def brake4_fails_after_the_stop(sim, monitor, live: bool) -> tuple:
    sim.run_for(0.1)
    monitor.request_stop()
    run_until_tripped(sim, monitor)
    stop_s = stopped_after_the_trip(sim, monitor)
    sim.run_for(stop_s + 0.05 - sim.time_s)   # to 50 ms after the stop
    if live:
        result = sim.set_parameters({"brakes.brake4.failed": True})
        assert result.successful, result.reason
    run_until_verdict(sim, monitor)
    out = sim.wait_final(max_s=5.0)
    faults = [a for a in sim.actions() if a["type"] == "BrakeFault"]
    return stop_s, out, faults


@pytest.mark.crane_sim(step_s=STEP_S)
def test_a_live_brake_fault_after_the_stop(crane_sim):
    monitor = monitored(crane_sim)
    stop_s, out, faults = brake4_fails_after_the_stop(crane_sim, monitor, live=True)
    assert [(f["brake"], f["source"]) for f in faults] == [("brake4", "parameter")]
    assert faults[0]["t_s"] == pytest.approx(stop_s + 0.05, abs=1e-9)
    assert out.final and monitor.verdict == "held"


def test_the_same_fault_from_a_faults_schedule(crane_sim_factory, tmp_path):
    scenario = tmp_path / "brake4_fails.yaml"
    scenario.write_text("faults:\n  - at_s: 0.05\n    brake: brake4\n    failed: true\n")
    sim = crane_sim_factory(scenario=scenario, step_s=STEP_S)
    monitor = monitored(sim)
    stop_s, out, faults = brake4_fails_after_the_stop(sim, monitor, live=False)
    assert [(f["brake"], f["source"]) for f in faults] == [("brake4", "schedule")]
    assert faults[0]["t_s"] == pytest.approx(stop_s + 0.05, abs=1e-9)
    assert out.final and monitor.verdict == "held"


@pytest.mark.crane_sim(params={**LOWERING, "brakes.brake4.failed": True,
                               "brakes.brake6.failed": True}, step_s=STEP_S)
def test_both_brakes_failed_while_lowering_is_declared_and_the_hold_refused(crane_sim):
    monitor = monitored(crane_sim)
    crane_sim.run_for(0.1)
    monitor.request_stop()
    run_until_tripped(crane_sim, monitor)
    run_until_verdict(crane_sim, monitor)
    assert monitor.verdict == "brake_failed"
    crane_sim.step()   # the monitor's hold command acts (or not) at the start of this step
    rt = crane_sim.status()["real-time"]
    # the drive is off after a category-0 stop: the command is refused, not listed as applied
    assert crane_sim.refused_actions() == 1
    assert "no speed command after the category 0 stop" in rt["last_refused"]
    assert not [a for a in crane_sim.actions() if a["type"] == "SpeedCommand"]
    out = crane_sim.wait_final(max_s=5.0)
    assert out.final and out.outcome in ("runaway", "load_dropped")


@pytest.mark.crane_sim(params={"motor_speed_rpm": 900.0}, step_s=STEP_S)
def test_overspeed_trips_the_stop(crane_sim):
    monitor = monitored(crane_sim, overspeed_rpm=850.0)
    run_until_tripped(crane_sim, monitor, max_s=0.1)
    assert monitor.tripped_by.startswith("overspeed")
    stopped_after_the_trip(crane_sim, monitor)
    assert crane_sim.wait_final(max_s=5.0).final


@pytest.mark.crane_sim(step_s=STEP_S)
def test_a_stuck_drum_encoder_trips_the_stop(crane_sim):
    monitor = monitored(crane_sim)
    crane_sim.run_for(0.1)
    crane_sim.sensor_fault("drum_encoder", "stuck")
    run_until_tripped(crane_sim, monitor)
    assert monitor.tripped_by.startswith("drum encoder stuck")
    # the fault acted from the step after the command; the monitor needs mismatch_s of it
    fault_s = next(a["t_s"] for a in crane_sim.actions() if a["type"] == "SensorFault")
    assert fault_s == pytest.approx(0.1, abs=1e-9)
    assert monitor.stop_ns / 1e9 == pytest.approx(fault_s + monitor.p["mismatch_s"], abs=0.002)
    stopped_after_the_trip(crane_sim, monitor)
    assert crane_sim.wait_final(max_s=5.0).final


@pytest.mark.crane_sim(step_s=STEP_S)
def test_a_dropped_out_drum_encoder_trips_the_stop_and_steps_go_on(crane_sim):
    monitor = monitored(crane_sim)
    crane_sim.run_for(0.1)
    crane_sim.sensor_fault("drum_encoder", "dropout")
    run_until_tripped(crane_sim, monitor)   # (each step returns: the topic publishes nothing)
    assert monitor.tripped_by.startswith("drum encoder lost")
    # its last reading: the sample at 0.1 s, published before the fault acted (from 0.1 s on)
    assert crane_sim.latest("sensors/drum_encoder").header.stamp.nanosec == 100_000_000
    stopped_after_the_trip(crane_sim, monitor)
    out = crane_sim.wait_final(max_s=5.0)
    assert out.final and out.outcome == "held"
