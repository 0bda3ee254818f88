"""The brake monitor's tests on the crane_sim fixture (the crane_brake_sim pytest plugin).

The monitor runs in this process as a real rclpy node, attached to the fixture's client
(:meth:`CraneSim.attach`): each step of 10 ms returns once the monitor has taken the step's
samples, and what it published is acknowledged by the node before the next step, so a stop it
trips on a sample is applied at the start of the next step. The verdicts and the crane's
outcomes are the same on any machine under any load. Each test steps until the outcome is
*final* (:meth:`CraneSim.wait_final`), not merely held.

Both brakes failed: the monitor declares brake failure and has the drive take over
(``motor/drive_takeover``): the outcome is ``drive_holding``, final once the motor has stood
still for the settle time, and the hook stops within the drive's ramp from the speed then.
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


BOTH_FAILED_LOWERING = {**LOWERING, "brakes.brake4.failed": True, "brakes.brake6.failed": True}


def takeover_after_brake_failure(sim, monitor):
    """Both brakes failed: the monitor declares brake failure and has the drive take over."""
    sim.run_for(0.1)
    monitor.request_stop()
    run_until_tripped(sim, monitor)
    run_until_verdict(sim, monitor)
    assert monitor.verdict == "brake_failed"
    # the load drives the motor beyond overspeed_rpm before the hook has travelled the budget
    assert monitor.verdict_reason.startswith("overspeed after the stop")
    assert monitor.distance_m < monitor.p["distance_budget_m"]
    sim.step()   # the monitor's takeover acts at the start of this step
    takeovers = [a for a in sim.actions() if a["type"] == "DriveTakeover"]
    assert [a["source"] for a in takeovers] == ["topic"]
    verdict_s = monitor.verdict_ns / 1e9
    assert verdict_s <= takeovers[0]["t_s"] <= verdict_s + STEP_S + 1e-9
    assert sim.refused_actions() == 0
    return takeovers[0]


@pytest.mark.crane_sim(params=BOTH_FAILED_LOWERING, step_s=STEP_S)
def test_both_brakes_failed_while_lowering_the_drive_takes_over_and_holds(crane_sim):
    monitor = monitored(crane_sim)
    takeover_after_brake_failure(crane_sim, monitor)
    # the motor speed when the drive took over (the monitor's last motor-encoder reading)
    motor_rad_s = abs(monitor._motor_speed)
    declared_m = monitor.distance_m
    out = crane_sim.wait_final(max_s=5.0)
    assert out.final and out.outcome == "drive_holding", out.final_reason
    assert "the drive holding the load at zero speed" in out.final_reason
    end = crane_sim.time_s + 2.0
    while monitor.drive_held_ns < 0 and crane_sim.time_s < end:
        crane_sim.step()
    assert monitor.drive_held_ns >= 0, "the monitor did not see the drive hold the drum"
    # hook travel after the declaration: one step at the speed then, and the drive's ramp
    # from it to zero at drive.decel_rpm_per_s (712 rpm/s), v^2 / (2 a), with 30 % for the
    # loop's lag
    r, gear = monitor.r, monitor.p["gear_ratio"]
    v = motor_rad_s / gear * r
    a = 712.0 * 2 * 3.141592653589793 / 60.0 / gear * r
    assert declared_m < monitor.distance_m < declared_m + v * STEP_S + 1.3 * v * v / (2 * a)
    assert abs(crane_sim.latest("sensors/motor_encoder").velocity[0]) < 0.1   # rad/s


@pytest.mark.crane_sim(params=BOTH_FAILED_LOWERING, step_s=STEP_S)
def test_after_the_takeover_the_load_is_lowered_at_creep_speed_and_a_fast_command_refused(
        crane_sim):
    monitor = monitored(crane_sim)
    takeover_after_brake_failure(crane_sim, monitor)
    crane_sim.wait_final(max_s=5.0)
    monitor.lower_at_creep(-500.0)   # beyond drive.creep_speed_rpm (70 by default)
    crane_sim.step()
    assert crane_sim.refused_actions() == 1
    assert "creep speed" in crane_sim.status()["real-time"]["last_refused"]
    monitor.lower_at_creep(-50.0)
    crane_sim.step()
    assert [a["rpm"] for a in crane_sim.actions() if a["type"] == "SpeedCommand"] == [-50.0]
    crane_sim.run_for(1.0)
    assert crane_sim.latest("sensors/motor_encoder").velocity[0] * 60 / (2 * 3.141592653589793) \
        == pytest.approx(-50.0, abs=2.0)
    out = crane_sim.outcome()
    assert out.outcome == "drive_creeping" and not out.final   # moving: never final


@pytest.mark.crane_sim(params={"motor_speed_rpm": 900.0}, step_s=STEP_S)
def test_overspeed_trips_the_stop(crane_sim):
    monitor = monitored(crane_sim, overspeed_rpm=850.0)
    run_until_tripped(crane_sim, monitor, max_s=0.1)
    assert monitor.tripped_by.startswith("overspeed")
    stopped_after_the_trip(crane_sim, monitor)
    out = crane_sim.wait_final(max_s=5.0)
    assert out.final and out.outcome == "held"
    # slowing down from the overspeed it tripped on is no brake failure: no takeover
    assert monitor.verdict == "held" and not crane_sim.actions()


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
