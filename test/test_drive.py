"""The hoist drive (PI speed loop with a torque limit), SpeedCommand and stop categories 0/1/2
(issue 9, item 3) against the model's own physics: the drive in equilibrium is the paper's
quasi-steady motion, the loop follows a new command, the torque limit is an exactly located
switching event, a controlled stop loads the crane less than the emergency stop."""
from __future__ import annotations

import json
import sys
from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]
if str(REPO_ROOT) not in sys.path:
    sys.path.insert(0, str(REPO_ROOT))

from crane_brake_sim.model.actions import SpeedCommand  # noqa: E402
from crane_brake_sim.model.crane import CraneModel  # noqa: E402
from crane_brake_sim.model.parameters import (ConfigError, config_dir, drive_settings,  # noqa: E402
                                              load_config, parse_overrides)
from crane_brake_sim.model.telemetry import BRAKE_OPEN  # noqa: E402
from crane_brake_sim.numerics.batch import simulate  # noqa: E402
from crane_brake_sim.numerics.simulator import BrakingSimulator  # noqa: E402

SCEN = config_dir() / "scenarios"
RATE = 1000.0


def kinds(events, kind):
    return [e for e in events if e.kind == kind]


@lru_cache(maxsize=None)
def stop_run(scenario: str, category: int):
    cfg = load_config(SCEN / f"{scenario}.yaml", overrides={"stop_category": category})
    return simulate(cfg, until_held=True)


# ------------------------------------------------------------------ equilibrium and commands

def test_constant_command_through_the_pi_path_is_the_analytic_steady_motion():
    """The PI loop with its integrator at the steady torque is an equilibrium: run through
    the modal solution it gives the analytic steady motion to round-off."""
    cfg = load_config()
    steady = BrakingSimulator(cfg, RATE, 0.0)
    driven = BrakingSimulator(cfg, RATE, 0.0)
    steady.advance_to(0.5)
    driven.advance_to(0.5)
    driven._enter_dynamic(0.5)  # leave the analytic path with the command unchanged
    a, b = driven.advance_to(4.0), steady.advance_to(4.0)
    assert np.array_equal(a.time_s, b.time_s)
    for name, scale in (("shaft_torque_Nm", 600.0), ("rope_force_N", 3.3e5),
                        ("girder_moment_Nm", 1e6), ("motor_speed_rpm", 712.0),
                        ("hook_position_m", 1.0), ("rope_length_m", 10.0)):
        err = np.max(np.abs(getattr(a, name) - getattr(b, name)))
        assert err <= 1e-9 * scale, (name, err)
    assert driven.motor_torque_Nm == pytest.approx(steady.motor_torque_Nm, rel=1e-9)
    assert driven.drive_mode == "pi" and not driven.pop_events()


def test_an_unchanged_command_keeps_the_analytic_steady_path():
    cfg = load_config()
    sim = BrakingSimulator(cfg, RATE, 0.0)
    sim.apply(SpeedCommand(cfg.motor_speed_rpm), 0.3)
    sim.advance_to(1.0)
    assert not sim._dynamic
    (ev,) = kinds(sim.pop_events(), "speed_command")
    assert ev.time_s == 0.3 and "unchanged" in ev.detail


def test_speed_step_response_settles_to_the_new_command():
    cfg = load_config()
    sim = BrakingSimulator(cfg, RATE, 0.0)
    sim.apply(SpeedCommand(400.0), 1.0)
    tel = sim.advance_to(5.0)
    events = sim.pop_events()
    # the reference ramps down at drive.decel_rpm_per_s: reached (712 - 400) / 712 s later
    decel = drive_settings(cfg).decel_rpm_per_s
    (reached,) = kinds(events, "speed_reference")
    assert reached.time_s == pytest.approx(1.0 + 312.0 / decel, abs=1e-12)
    t, n = tel.time_s, tel.motor_speed_rpm
    assert np.ptp(n[t <= 1.0]) == 0.0  # the analytic steady motion up to the command
    late = t >= 3.0
    assert np.max(np.abs(n[late] - 400.0)) < 0.2
    assert sim.speed_reference_rpm == pytest.approx(400.0)
    # the same load at a lower speed: the same steady torque (efficiency rule, hoisting)
    mdl = CraneModel(cfg)
    steady = (2 - mdl.eta) * mdl.r * mdl.m_Q * mdl.g / mdl.i_g
    assert sim.motor_torque_Nm == pytest.approx(steady, rel=2e-3)


def test_a_command_before_the_model_time_acts_at_the_model_time():
    sim = BrakingSimulator(load_config(), RATE, 0.0)
    sim.advance_to(1.0)
    sim.apply(SpeedCommand(500.0), 0.9)
    sim.advance_to(1.5)
    (ev,) = kinds(sim.pop_events(), "speed_command")
    assert ev.time_s == 1.0 and "100.000 ms late" in ev.detail


def test_a_command_at_the_model_time_acts_at_once_and_returns_its_event():
    sim = BrakingSimulator(load_config(), RATE, 0.0)
    sim.advance_to(0.25)
    ev = sim.apply(SpeedCommand(600.0), 0.25)
    assert ev in sim.events and ev.time_s == 0.25 and "reached at" in ev.detail
    assert sim._dynamic and sim.speed_reference_rpm == pytest.approx(712.0)
    later = sim.apply(SpeedCommand(500.0), 0.5)  # a later instant: scheduled
    assert later not in sim.events and "scheduled" in later.detail
    sim.advance_to(0.6)
    assert [e.time_s for e in kinds(sim.events, "speed_command")] == [0.25, 0.5]


def test_at_the_limit_switch_the_stop_comes_before_a_command():
    cfg = load_config(SCEN / "scenario_a.yaml")  # starts at the upper limit, hoisting
    sim = BrakingSimulator(cfg, RATE, 0.0)
    sim.apply(SpeedCommand(300.0), 0.0)
    sim.advance_to(0.5)
    (stop,) = kinds(sim.events, "limit_switch")
    (cmd,) = kinds(sim.events, "speed_command")
    assert stop.time_s == cmd.time_s == 0.0 and "ignored" in cmd.detail


def test_speed_command_after_a_category_0_stop_is_ignored_with_an_event():
    sim = BrakingSimulator(load_config(), RATE, 0.0)
    sim.trigger_emergency_stop(0.5, "test")
    sim.advance_to(0.6)
    sim.apply(SpeedCommand(100.0), 0.7)
    sim.advance_to(1.0)
    (ev,) = kinds(sim.pop_events(), "speed_command")
    assert ev.time_s == 0.7 and "ignored" in ev.detail and "category 0" in ev.detail
    assert sim.drive_mode == "off"


def test_limit_switch_stops_a_commanded_motion_where_the_rope_reaches_it():
    cfg = load_config(overrides={"rope_length_m": 2.2})
    sim = BrakingSimulator(cfg, RATE, 0.0)
    sim.apply(SpeedCommand(300.0), 0.0)  # slower than n_e: the analytic limit time is wrong
    sim.advance_to(6.0)
    (ev,) = kinds(sim.events, "limit_switch")
    assert ev.data["rope_length_m"] == pytest.approx(cfg.rope.upper_limit_rope_length_m, abs=1e-9)
    assert sim.stop_time_s == ev.time_s


# ------------------------------------------------------------------ torque limit

def _hard_deceleration_lowering():
    cfg = load_config(overrides={"motor_speed_rpm": -712.0, "rope_length_m": 5.0,
                                 "drive.decel_rpm_per_s": 5000.0})
    sim = BrakingSimulator(cfg, RATE, 0.0)
    sim.apply(SpeedCommand(-100.0), 0.5)
    return cfg, sim


def test_torque_limit_engages_exactly_and_holds_the_torque_at_the_limit():
    cfg, sim = _hard_deceleration_lowering()
    limit = drive_settings(cfg).torque_limit_Nm
    log = []
    for k in range(1, 2001):
        sim.advance_to(k * 1e-3)
        integrator = sim._x[sim.model.iint] if sim._dynamic else np.nan
        log.append((sim.time_s, sim.motor_torque_Nm, sim.drive_mode, integrator))
    events = sim.pop_events()
    (on,) = kinds(events, "torque_limit")
    (off,) = kinds(events, "torque_limit_end")
    assert 0.5 < on.time_s < off.time_s
    t = np.array([r[0] for r in log])
    torque = np.array([r[1] for r in log])
    mode = np.array([r[2] for r in log])
    integrator = np.array([r[3] for r in log])
    inside = (t > on.time_s) & (t < off.time_s)
    assert np.all(mode[inside] == "limit+") and np.all(torque[inside] == limit)
    assert np.ptp(integrator[inside]) == 0.0  # anti-windup: the integrator holds
    assert np.all(mode[t > off.time_s] == "pi") and np.all(np.abs(torque[t > off.time_s]) < limit)
    # at both instants the PI output is exactly at the limit (the event located, not sampled)
    for ev, mode_after in ((on, "limit+"), (off, "pi")):
        _, probe = _hard_deceleration_lowering()
        probe.advance_to(ev.time_s)
        w_ref = probe.drive.reference.at(probe.time_s)[0]
        u = probe.drive.loop.output(w_ref, probe._x) / probe.model.i_g
        assert u == pytest.approx(limit, rel=1e-9)
        # at the root itself the event function is zero to round-off, of either sign by
        # the platform's BLAS: the switch is applied there or at the next instant
        probe.advance_to(ev.time_s + 1e-6)
        assert probe.drive_mode == mode_after


# ------------------------------------------------------------------ stop categories

@pytest.mark.parametrize("scenario", ["scenario_a", "scenario_b"])
def test_category_1_stop_is_gentler_and_longer_than_category_0(scenario):
    s0, s1 = stop_run(scenario, 0).summary, stop_run(scenario, 1).summary
    assert s0["final_phase"] == s1["final_phase"] == "held"
    assert s1["braking_time_s"] > s0["braking_time_s"] + 0.3
    assert s1["peak_rope_force_N"] < s0["peak_rope_force_N"]
    rng0, rng1 = s0["shaft_torque_range_Nm"], s1["shaft_torque_range_Nm"]
    for shaft in ("ts3", "ts4"):
        assert rng1[shaft] < rng0[shaft], shaft
    if scenario == "scenario_a":  # hoisting: every shaft peak lower (gravity decelerates)
        for shaft in ("ts3", "ts4"):
            assert s1["peak_shaft_torque_Nm"][shaft] < s0["peak_shaft_torque_Nm"][shaft]
    else:
        # lowering: the drive's deceleration torque passes through ts2..ts4 (in category 0
        # the brakes next to the drum take it), so their peaks exceed the steady torque
        # by up to J alpha; the drum-side shaft ts5 and the torque reversals are far lower
        mag = lambda s, k: max(s["peak_shaft_torque_Nm"][k], -s["min_shaft_torque_Nm"][k])
        assert mag(s1, "ts5") < 0.5 * mag(s0, "ts5")
        for shaft in ("ts2", "ts3"):
            assert s1["min_shaft_torque_Nm"][shaft] > 0.2 * s0["min_shaft_torque_Nm"][shaft]
        assert max(s1["peak_shaft_torque_Nm"].values()) < drive_settings(
            stop_run(scenario, 1).config).torque_limit_Nm


@pytest.mark.parametrize("scenario", ["scenario_a", "scenario_b"])
def test_category_1_sequence_brakes_drop_at_the_brake_speed_then_power_goes(scenario):
    r = stop_run(scenario, 1)
    d = drive_settings(r.config)
    (drop,) = kinds(r.events, "brakes_dropped")
    (ramp,) = kinds(r.events, "torque_ramp_down")
    (off,) = kinds(r.events, "power_off")
    assert f"motor speed {np.sign(r.config.motor_speed_rpm) * d.brake_speed_rpm:.3f} rpm" \
        in drop.detail
    set_time = max(b.delay_s + b.ramp_s for b in r.config.brakes)
    assert ramp.time_s == pytest.approx(drop.time_s + set_time, abs=1e-12)
    assert off.time_s == pytest.approx(ramp.time_s + d.torque_ramp_down_s, abs=1e-12)
    s = r.summary
    assert s["stop_category"] == 1
    assert s["brakes_dropped_s"] == pytest.approx(drop.time_s - s["stop_time_s"])
    assert s["power_removed_s"] == pytest.approx(off.time_s - s["stop_time_s"])
    # no brake torque before its delay after the drop
    tel = r.telemetry
    early = tel.time_s < drop.time_s + min(b.delay_s for b in r.config.brakes)
    assert np.all(tel.brake_capacity_Nm[early] == 0.0)
    # after the stop T_s3 -> 0: the brakes hold the load, the motor carries nothing
    assert abs(s["final_shaft_torque_Nm"]["ts3"]) < 5.0


def test_category_0_summary_keys():
    s = stop_run("scenario_b", 0).summary
    assert (s["stop_category"], s["brakes_dropped_s"], s["power_removed_s"]) == (0, 0.0, 0.0)


def test_category_2_decelerates_to_zero_and_holds_with_the_brakes_open():
    cfg = load_config(SCEN / "scenario_b.yaml", overrides={"stop_category": 2})
    sim = BrakingSimulator(cfg, RATE, 0.0)
    sim.trigger_emergency_stop(0.0, "test")
    tel = sim.advance_to(4.0)
    events = sim.events
    assert not kinds(events, "brakes_dropped") and not kinds(events, "power_off")
    assert np.all(tel.brake_state == BRAKE_OPEN) and np.all(tel.brake_capacity_Nm == 0.0)
    assert np.max(np.abs(tel.motor_speed_rpm[tel.time_s > 3.0])) < 1e-3
    assert sim.drive_mode == "pi" and sim.speed_reference_rpm == 0.0
    # the drive holds the load; J5 at rest is held by the resistance as well, which can
    # take up to (1 - eta) r T either way: the motor torque is anywhere in [eta, 2 - eta] r T
    mdl = sim.model
    hold = sim.motor_torque_Nm * mdl.i_g / (mdl.r * mdl.m_Q * mdl.g)
    assert mdl.eta - 1e-3 <= hold <= 2 - mdl.eta + 1e-3
    s = simulate(cfg, duration_s=3.0).summary
    assert s["brakes_dropped_s"] is None and s["power_removed_s"] is None
    assert s["braking_time_s"] is None


def test_category_1_from_the_limit_switch_in_scenario_a():
    (ev,) = kinds(stop_run("scenario_a", 1).events, "limit_switch")
    assert ev.time_s == 0.0  # scenario A starts at the upper limit: the stop's category applies


# ------------------------------------------------------------------ config and determinism

@pytest.mark.parametrize("key, value, allowed", [
    ("stop_category", 3, "an integer >= 0 and <= 2"),
    ("stop_category", 1.5, "an integer"),
    ("drive.torque_limit_Nm", 0.0, "a number > 0"),
    ("drive.speed_loop_bandwidth_rad_s", -5.0, "a number > 0"),
    ("drive.speed_loop_damping", "fast", "a number > 0"),
    ("drive.decel_rpm_per_s", 0.0, "a number > 0"),
    ("drive.accel_rpm_per_s", -1.0, "a number > 0"),
    ("drive.brake_speed_rpm", -1.0, "a number >= 0"),
    ("drive.torque_ramp_down_s", 11.0, "<= 10"),
])
def test_drive_keys_are_validated(key, value, allowed):
    with pytest.raises(ConfigError) as exc:
        load_config(overrides={key: value})
    msg = str(exc.value)
    assert msg.startswith(f"{key} = {value!r}") and allowed in msg


def test_stop_category_through_set_and_the_cli(tmp_path, capsys):
    assert parse_overrides(["stop_category=1"]) == {"stop_category": 1}
    from crane_brake_sim.cli.main import main

    out = tmp_path / "s.json"
    rc = main(["simulate", str(SCEN / "scenario_a.yaml"), "--set", "stop_category=1",
               "--json", str(out), "-q"])
    capsys.readouterr()
    assert rc == 0
    data = json.loads(out.read_text())
    model = stop_run("scenario_a", 1).summary
    for key in ("braking_time_s", "peak_rope_force_N", "brakes_dropped_s", "power_removed_s"):
        assert data[key] == pytest.approx(model[key], rel=1e-9, abs=1e-12), key


def test_drive_runs_are_deterministic_and_do_not_depend_on_the_step():
    def run(steps):
        cfg = load_config(SCEN / "scenario_b.yaml", overrides={"stop_category": 1,
                                                               "rope_length_m": 6.0})
        sim = BrakingSimulator(cfg, RATE, 0.0)
        sim.apply(SpeedCommand(-300.0), 0.2345)
        sim.trigger_emergency_stop(1.5, "test")
        tels = [sim.advance_to(t) for t in np.linspace(0, 4.0, steps + 1)[1:]]
        return np.concatenate([t.shaft_torque_Nm for t in tels]), sim.events

    a, ev_a = run(1)
    b, ev_b = run(1)
    assert np.array_equal(a, b) and ev_a == ev_b
    c, ev_c = run(400)
    assert np.max(np.abs(a - c)) < 1e-6 * np.max(np.abs(a))
    assert [e.kind for e in ev_c] == [e.kind for e in ev_a]
    assert np.allclose([e.time_s for e in ev_c], [e.time_s for e in ev_a], atol=1e-9)
    assert kinds(ev_a, "speed_command")[0].time_s == 0.2345
