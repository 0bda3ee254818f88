"""The hoist guard's test on the crane_sim fixture (the crane_brake_sim pytest plugin).

The guard runs in this process as a real rclpy node beside the fixture's client; the crane
node runs in lockstep in its own process. ``attach`` waits until the guard's subscription and
publisher are matched with the crane node on both sides (before that, the node's first samples
could miss the guard: the known failure of this example under load), and from then on each step
of 10 ms (the guard's cycle) returns once the guard has taken the step's samples, so the result
is the same on any machine under any load.
"""
import pytest

from hoist_guard import HoistGuard

HEIGHT_LIMIT_M = 0.5


def run_guarded(sim, guard, max_s: float) -> None:
    sim.attach(guard)      # matched both ways; spun by the client's executor
    while not guard.tripped_by and sim.time_s < max_s:
        sim.step()         # returns once the guard has taken the step's samples
        assert guard.last_stamp_ns == sim.time_ns
    assert sim.wait_final(max_s=10.0).final


@pytest.mark.crane_sim(params={"rope_length_m": 30.0}, step_s=0.01)
def test_guard_stops_the_hoist_at_the_height_limit_and_the_load_is_held(crane_sim):
    guard = HoistGuard(context=crane_sim.context, height_limit_m=HEIGHT_LIMIT_M)
    run_guarded(crane_sim, guard, max_s=30.0)
    assert guard.tripped_by.startswith("height limit")
    out = crane_sim.outcome()
    assert out.held and out.stop_source == "topic"
    # applied at the start of the step after the one in which the guard saw the limit
    assert out.stop_time_s == pytest.approx(guard.tripped_at_ns / 1e9 + 0.01, abs=0.01)
    hook_m = crane_sim.latest("joint_states").position[-1]
    assert HEIGHT_LIMIT_M < hook_m < HEIGHT_LIMIT_M + 0.05, "held within 5 cm of the limit"
    assert out.braking_distance_m < 0.05


@pytest.mark.crane_sim(params={"rope_length_m": 30.0, "motor_speed_rpm": 900.0},
                       step_s=0.01)
def test_guard_trips_on_overspeed(crane_sim):
    guard = HoistGuard(context=crane_sim.context, height_limit_m=10.0, overspeed_rpm=850.0)
    run_guarded(crane_sim, guard, max_s=1.0)
    assert guard.tripped_by.startswith("overspeed")
    assert crane_sim.outcome().held
