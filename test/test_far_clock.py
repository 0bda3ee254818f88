"""A run far out on the clock (a node that has run for minutes or hours) is the run at t = 0:
the same events, once each, at the same instants relative to the stop. Instants are the
same where they are within time_tolerance of each other, relative to the clock value
(numerics/tolerances.py); an absolute 1e-15 s is below the float spacing from t = 16 s on,
where it made a category 1 or 2 stop record its speed reference reaching zero twice."""
import numpy as np
import pytest

from crane_brake_sim.model.actions import SpeedCommand
from crane_brake_sim.model.parameters import config_dir, load_config
from crane_brake_sim.numerics.simulator import BrakingSimulator
from crane_brake_sim.numerics.tolerances import time_tolerance

SCEN = config_dir() / "scenarios"
CASES = {
    "category_1_from_the_upper_limit": (SCEN / "scenario_a.yaml",
                                        {"stop_category": 1, "rope_length_m": 8.0}, []),
    "category_2_lowering": (SCEN / "scenario_b.yaml",
                            {"stop_category": 2, "rope_length_m": 20.0}, []),
    "category_1_after_a_speed_command": (SCEN / "scenario_b.yaml",
                                         {"stop_category": 1, "rope_length_m": 20.0},
                                         [(0.3, SpeedCommand(-300.0))]),
}


def _run(path, overrides, actions, offset_s, stop_s=1.0, until_s=3.0, step_s=0.05):
    """A simulator started at ``offset_s``, advanced in node-sized steps as a node's timer
    does (each tick the last plus its period)."""
    sim = BrakingSimulator(load_config(path, overrides=overrides), 1000.0,
                           start_time_s=offset_s)
    for t, action in actions:
        sim.apply(action, offset_s + t)
    sim.trigger_emergency_stop(offset_s + stop_s, "test")
    t = offset_s
    while t < offset_s + until_s:  # (a clock that adds its period: off the sample grid)
        t += step_s
        sim.advance_to(t)
    return sim


@pytest.mark.parametrize("name", list(CASES))
@pytest.mark.parametrize("offset_s", [150.0, 1000.0])
def test_a_run_far_out_on_the_clock_has_the_events_of_the_run_at_zero(name, offset_s):
    path, overrides, actions = CASES[name]
    near = _run(path, overrides, actions, 0.0)
    far = _run(path, overrides, actions, offset_s)
    assert [(e.kind, e.subject) for e in far.events] == [(e.kind, e.subject) for e in near.events]
    assert "speed_reference" in [e.kind for e in far.events]
    # the instants relative to the run's start: within the round-off of the far clock
    # (~1e-13 s at 1000 s; the event roots themselves are located to 1e-12 s)
    lag = np.array([e.time_s - offset_s for e in far.events]) - [e.time_s for e in near.events]
    assert np.abs(lag).max() <= 1e-9
    assert far.outcome == near.outcome


def test_the_time_tolerance_grows_with_the_clock_value():
    assert time_tolerance(0.0) == 1e-12
    for t in (16.0, 100.0, 3600.0, 86400.0):
        # several float spacings of t, so that two roundings of one instant are the same
        assert time_tolerance(t) >= 4 * np.spacing(t) and time_tolerance(-t) == time_tolerance(t)
