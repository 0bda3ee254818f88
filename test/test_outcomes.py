"""Named outcomes of a run (issue 9 item 5): held, rope_slack, overload, runaway, load_dropped."""
import json
import time

import numpy as np
import pytest

from crane_brake_sim.cli.main import main
from crane_brake_sim.model.actions import BrakeRelease
from crane_brake_sim.model.parameters import ConfigError, config_dir, load_config
from crane_brake_sim.numerics.outcomes import OutcomeTracker
from crane_brake_sim.numerics.batch import simulate
from crane_brake_sim.numerics.simulator import BrakingSimulator

SCEN = config_dir() / "scenarios"
BOTH_FAILED = {"brakes.brake4.failed": True, "brakes.brake6.failed": True}


@pytest.mark.parametrize("name", ["scenario_a", "scenario_b"])
def test_the_papers_scenarios_are_held(name):
    r = simulate(load_config(SCEN / f"{name}.yaml"), until_held=True)
    s = r.summary
    assert s["outcome"] == "held"
    # held at the (last) instant every working brake became stuck: the braking time
    assert s["outcome_time_s"] == pytest.approx(s["stop_time_s"] + s["braking_time_s"], abs=1e-12)
    outcomes = [e for e in r.events if e.kind == "outcome"]
    assert outcomes[-1].subject == "held"


@pytest.mark.parametrize("name", ["scenario_a", "scenario_b"])
def test_both_brakes_failed_is_a_runaway_within_a_bounded_time(name):
    cfg = load_config(SCEN / f"{name}.yaml", overrides=BOTH_FAILED)
    wall = time.perf_counter()
    r = simulate(cfg, until_held=True)  # the CLI's default: it must end without "held"
    wall = time.perf_counter() - wall
    s = r.summary
    assert s["outcome"] == "runaway"
    assert 0.0 <= s["outcome_time_s"] - s["stop_time_s"] < 1.5
    # the load runs away until the rope is paid out (45 m, about 25 s): the model ends
    # there, before the 30 s maximum, with no numeric blow-up
    drop = next(e for e in r.events if e.kind == "load_dropped")
    assert 20.0 < drop.time_s < 30.0 and "fully paid out" in drop.detail
    assert drop.time_s <= r.telemetry.time_s[-1] <= drop.time_s + 0.05 + 1e-9  # (its 50 ms step)
    assert r.telemetry.rope_length_m.max() == pytest.approx(45.0, abs=1e-9)
    assert wall < 20.0
    tel = r.telemetry
    drum = tel.body_names.index("J5")
    # lowering: the drum turns downwards faster and faster from the stop; hoisting: it
    # stops, reverses and then runs away
    w = tel.body_speed_rad_s[:, drum]
    assert w[-1] < 0.0 and np.isfinite(tel.shaft_torque_Nm).all()
    if name == "scenario_a":
        k = int(np.argmax(tel.time_s >= s["outcome_time_s"]))
        assert abs(w[k]) < 0.01 and w[0] > 0  # at the reversal
    # the runaway goes on, in a bounded time, until the load reaches the ground
    r2 = simulate(cfg.with_overrides({"safety.ground_rope_length_m": 2.5}), duration_s=10.0)
    s2 = r2.summary
    assert s2["outcome"] == "runaway"   # the cause; the drop is an event
    t_drop = next(e.time_s for e in r2.events if e.kind == "load_dropped")
    k = int(np.searchsorted(r2.telemetry.time_s, t_drop))
    assert r2.telemetry.rope_length_m[k - 1] <= 2.5 + 1e-9
    assert r2.telemetry.rope_length_m[-1] == pytest.approx(2.5, abs=1e-9)  # the model ended there
    assert r2.telemetry.time_s[-1] == pytest.approx(10.0)
    assert [e.subject for e in r2.events if e.kind == "outcome"] == ["runaway"]


def test_overspeed_is_a_runaway_even_with_working_brakes():
    # lowering with both brakes late: the drum passes 1.2 n_e before they act
    cfg = load_config(SCEN / "scenario_b.yaml", overrides={"safety.overspeed_factor": 1.1})
    s = simulate(cfg, until_held=True).summary
    assert s["outcome"] == "runaway" and "n_e" in next(
        e.detail for e in simulate(cfg, duration_s=0.5).events if e.kind == "outcome")
    assert simulate(load_config(SCEN / "scenario_b.yaml"), until_held=True).summary["outcome"] == "held"


def test_overload_with_a_low_design_limit():
    cfg = load_config(SCEN / "scenario_a.yaml")
    ref = simulate(cfg, until_held=True).summary
    peak = max(ref["peak_shaft_torque_Nm"].values())
    r = simulate(cfg.with_overrides({"safety.design_limits.shaft_torque_Nm": 0.95 * peak}),
                 until_held=True)
    s = r.summary
    assert s["outcome"] == "overload" and s["final_phase"] == "held"  # held, but overloaded
    shaft = max(ref["peak_shaft_torque_Nm"], key=ref["peak_shaft_torque_Nm"].get)
    assert s["outcome_time_s"] <= ref["peak_shaft_torque_time_s"][shaft]
    tel = r.telemetry
    j = tel.shaft_names.index(shaft)
    k = int(np.searchsorted(tel.time_s, s["outcome_time_s"]))
    assert abs(tel.shaft_torque_Nm[k - 1, j]) <= 0.95 * peak + 1.0  # first crossing, to a grid step
    ev = next(e for e in r.events if e.kind == "outcome" and e.subject == "overload")
    assert shaft in ev.detail and "safety.design_limits.shaft_torque_Nm" in ev.detail
    # the rope force likewise
    r = simulate(cfg.with_overrides({"safety.design_limits.rope_force_N":
                                     0.98 * ref["peak_rope_force_N"]}), until_held=True)
    assert r.summary["outcome"] == "overload"
    assert "rope force" in next(e.detail for e in r.events
                                if e.kind == "outcome" and e.subject == "overload")


def test_outcome_precedence_loss_of_load_then_limits_then_held():
    o = OutcomeTracker()
    assert o.outcome == "" and o.time_s is None
    assert o.note("held", 1.0) and o.outcome == "held"
    assert o.unheld() and o.outcome == ""
    o.note("held", 2.0)
    assert o.note("rope_slack", 0.5) and (o.outcome, o.time_s) == ("rope_slack", 0.5)
    assert not o.note("overload", 0.7) and o.outcome == "rope_slack"  # the first limit wins
    assert not o.unheld() and o.outcome == "rope_slack"
    assert o.note("runaway", 3.0) and (o.outcome, o.time_s) == ("runaway", 3.0)
    assert not o.note("load_dropped", 5.0) and o.outcome == "runaway"  # the first loss wins
    drop = OutcomeTracker()
    drop.note("overload", 1.0)
    assert drop.note("load_dropped", 2.0) and drop.outcome == "load_dropped"


def test_lifting_both_brakes_after_the_stop_lets_the_load_run_away():
    cfg = load_config(SCEN / "scenario_b.yaml")
    sim = BrakingSimulator(cfg, 1000.0)
    sim.trigger_emergency_stop(0.0)
    sim.advance_to(1.5)
    assert sim.outcome == "held"
    sim.apply(BrakeRelease("brake4", True), 1.5)
    sim.apply(BrakeRelease("brake6", True), 1.5)
    sim.advance_to(3.0)
    assert sim.outcome == "runaway" and 1.5 < sim.outcome_time_s < 2.5


def test_safety_keys_are_validated():
    with pytest.raises(ConfigError, match=r"safety.overspeed_factor = 0.9: must be a number > 1"):
        load_config(overrides={"safety.overspeed_factor": 0.9})
    with pytest.raises(ConfigError, match=r"safety.max_rope_length_m = 40: must be > "
                                          r"crane.rope.lower_limit_rope_length_m = 43"):
        load_config(overrides={"safety.max_rope_length_m": 40.0})
    with pytest.raises(ConfigError, match="safety.design_limits.rope_force_N"):
        load_config(overrides={"safety.design_limits.rope_force_N": -1})


def test_cli_json_and_text_carry_the_outcome(tmp_path, capsys):
    out = tmp_path / "s.json"
    rc = main(["simulate", str(SCEN / "scenario_b.yaml"), "--set", "brakes.brake4.failed=true",
               "--set", "brakes.brake6.failed=true", "--json", str(out)])
    stdout, err = capsys.readouterr()
    assert rc == 0, err
    data = json.loads(out.read_text())
    assert data["outcome"] == "runaway" and data["outcome_time_s"] == pytest.approx(0.0)
    line = next(ln for ln in stdout.splitlines() if ln.startswith("outcome"))
    assert "runaway" in line
