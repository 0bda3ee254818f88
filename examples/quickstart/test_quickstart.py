import pytest


@pytest.mark.crane_sim(step_s=0.01)
def test_the_brakes_hold_the_rated_load(crane_sim):
    crane_sim.run_for(0.5)                  # hoisting the rated load at rated speed
    crane_sim.stop()                        # the emergency stop, as a controller sends it
    assert crane_sim.step_until(lambda s: s.phase == "held", max_s=5.0)
    out = crane_sim.outcome()
    assert out.outcome == "held" and out.stop_time_s == pytest.approx(0.5)
    assert out.braking_distance_m < 0.05
