"""Brake commands and faults applied at an instant (issue 9 items 2 and 4, the model side):
BrakingSimulator.apply against the model's own physics."""
import copy
import pickle

import numpy as np
import pytest

from crane_brake_sim.model.actions import BrakeFault, BrakeRelease, SensorFault, SpeedCommand
from crane_brake_sim.model.parameters import config_dir, load_config
from crane_brake_sim.model.telemetry import PHASE_BRAKING, PHASE_HELD, PHASE_RUNNING, Telemetry
from crane_brake_sim.numerics.batch import simulate
from crane_brake_sim.numerics.simulator import BrakingSimulator

SCEN = config_dir() / "scenarios"


def brake_column(tel, name):
    return list(tel.brake_names).index(name)


def at(tel, t):
    """Index of the sample at time t."""
    k = int(np.argmin(np.abs(tel.time_s - t)))
    assert abs(tel.time_s[k] - t) < 1e-9
    return k


def test_a_brake_dropped_alone_rises_from_its_own_drop_while_the_motor_runs():
    # hoisting at n_e from 3 m; brake4 dropped at 0.5 s, the stop at 1.5 s
    cfg = load_config(SCEN / "node_hoist_to_upper_limit.yaml")
    b4 = next(b for b in cfg.brakes if b.name == "brake4")
    t_bs, t_ba, cap = b4.delay_s, b4.ramp_s, b4.capacity_Nm
    sim = BrakingSimulator(cfg, 1000.0)
    ev = sim.apply(BrakeRelease("brake4", released=False), 0.5)
    assert (ev.kind, ev.subject, ev.time_s) == ("brake_release", "brake4", 0.5)
    tel = sim.advance_to(1.2)
    i4, i6 = brake_column(tel, "brake4"), brake_column(tel, "brake6")
    c4 = tel.brake_capacity_Nm[:, i4]
    # capacity 0 until 0.5 + t_bs, linear over t_ba, full after: from the drop, not the stop
    for t in (0.5, 0.6, 0.5 + t_bs):
        assert c4[at(tel, t)] == 0.0
    for frac in (0.25, 0.5, 0.75):
        assert c4[at(tel, 0.5 + t_bs + frac * t_ba)] == pytest.approx(frac * cap, rel=1e-9)
    assert c4[at(tel, 0.5 + t_bs + t_ba)] == pytest.approx(cap, rel=1e-12)
    assert (tel.brake_capacity_Nm[:, i6] == 0.0).all()   # the other brake stays open
    # the motor runs, no stop yet: the phase is braking from the drop (held once the
    # dropped brake holds its drum against the motor)
    assert (tel.phase[tel.time_s <= 0.5] == PHASE_RUNNING).all()
    assert (tel.phase[tel.time_s > 0.5] == PHASE_BRAKING).all() and sim.stop_time_s is None
    # until the lining grips the drive keeps its steady speed, then its speed loop fights
    # the brake at its torque limit and the brake decelerates the drive
    k = at(tel, 0.5 + t_bs)
    assert tel.motor_speed_rpm[:k + 1] == pytest.approx(cfg.motor_speed_rpm, rel=1e-6)
    assert tel.motor_speed_rpm[at(tel, 1.2)] < cfg.motor_speed_rpm - 10.0
    assert sim.drive_mode == "limit+"
    # the stop later drops brake6 from the stop; brake4 keeps its origin
    sim.trigger_emergency_stop(1.5)
    tel2 = sim.advance_to(2.0)
    c6 = tel2.brake_capacity_Nm[:, i6]
    assert c6[at(tel2, 1.5 + t_bs)] == 0.0
    assert c6[at(tel2, 1.5 + t_bs + 0.5 * t_ba)] == pytest.approx(0.5 * cap, rel=1e-9)
    assert tel2.brake_capacity_Nm[at(tel2, 1.6), i4] == pytest.approx(cap, rel=1e-12)
    kinds = [e.kind for e in sim.events]
    assert kinds.index("brake_release") < kinds.index("stop")
    assert tel2.phase[-1] == PHASE_HELD and sim.outcome == "held"


def test_a_dropped_brake_holds_the_load_against_the_running_motor():
    """The phase and outcome are held once every dropped brake holds (the drive still
    running, no stop): what a controller staging its brakes sees. (A drive whose torque
    limit is below load + one brake's capacity: the brake wins.)"""
    cfg = load_config(overrides={"rope_length_m": 10.0, "drive.torque_limit_Nm": 700.0})
    sim = BrakingSimulator(cfg, 1000.0)
    sim.advance_to(0.1)
    sim.apply(BrakeRelease("brake4", False), 0.1)
    tel = sim.advance_to(3.0)
    assert sim.phase == "held" and sim.outcome == "held" and sim.stop_time_s is None
    i4, i6 = brake_column(tel, "brake4"), brake_column(tel, "brake6")
    assert abs(tel.brake_torque_Nm[-1, i4]) > 0 and tel.brake_torque_Nm[-1, i6] == 0.0
    assert abs(tel.motor_speed_rpm[-1]) < 0.1   # (the motor vibrates on its shaft)
    assert sim.drive_mode == "limit+"          # the drive pushes at its limit, held
    # held against the motor: the brake takes the motor torque, the load hangs still
    assert tel.rope_force_N[-1] == pytest.approx(cfg.payload_mass_kg * cfg.gravity_m_s2, rel=0.05)


def test_a_lifted_brake_keeps_its_capacity_for_t_bs_then_ramps_down():
    cfg = load_config(SCEN / "node_hoist_to_upper_limit.yaml")
    sim = BrakingSimulator(cfg, 1000.0)
    sim.apply(BrakeRelease("brake4", False), 0.2)
    sim.apply(BrakeRelease("brake4", True), 0.7)  # fully closed since 0.5
    tel = sim.advance_to(1.3)
    c4 = tel.brake_capacity_Nm[:, brake_column(tel, "brake4")]
    assert c4[at(tel, 0.9)] == pytest.approx(630.0, rel=1e-12)        # 0.7 + t_bs
    assert c4[at(tel, 0.95)] == pytest.approx(315.0, rel=1e-9)        # halfway down
    assert c4[tel.time_s >= 1.0 - 1e-9] == pytest.approx(0.0, abs=1e-9)  # (round-off at 1.0)


def test_scenario_b_brake_failing_at_035s_stops_between_both_brakes_and_failed_from_start():
    both = simulate(load_config(SCEN / "scenario_b.yaml"), until_held=True).summary
    failed = simulate(load_config(SCEN / "scenario_b.yaml",
                                  overrides={"brakes.brake4.failed": True}), until_held=True).summary
    mid = simulate(load_config(SCEN / "scenario_b.yaml"), until_held=True,
                   actions=[(0.35, BrakeFault("brake4", failed=True))])
    s = mid.summary
    assert both["braking_time_s"] < s["braking_time_s"] < failed["braking_time_s"]
    assert both["braking_distance_rope_m"] < s["braking_distance_rope_m"] \
        < failed["braking_distance_rope_m"]
    assert both["braking_distance_payload_m"] < s["braking_distance_payload_m"] \
        < failed["braking_distance_payload_m"]
    assert s["outcome"] == "held"
    tel = mid.telemetry
    i4 = brake_column(tel, "brake4")
    after = tel.time_s > 0.35 + 1e-9
    assert (tel.brake_capacity_Nm[after, i4] == 0.0).all()
    assert (tel.brake_torque_Nm[after, i4] == 0.0).all()
    assert tel.brake_capacity_Nm[at(tel, 0.35), i4] == pytest.approx(630.0)
    # until the fault the run is the intact one
    ref = simulate(load_config(SCEN / "scenario_b.yaml"), until_held=True).telemetry
    k = at(tel, 0.35)
    assert np.array_equal(tel.shaft_torque_Nm[:k + 1], ref.shaft_torque_Nm[:k + 1])


def test_capacity_factor_during_the_ramp_scales_the_capacity_from_then_on():
    cfg = load_config(SCEN / "scenario_b.yaml")
    r = simulate(cfg, until_held=True, actions=[(0.25, BrakeFault("brake6", capacity_factor=0.5))])
    tel = r.telemetry
    i6 = brake_column(tel, "brake6")
    c6 = tel.brake_capacity_Nm[:, i6]
    assert c6[at(tel, 0.24)] == pytest.approx(0.4 * 630.0, rel=1e-9)   # intact before
    assert c6[at(tel, 0.26)] == pytest.approx(0.5 * 0.6 * 630.0, rel=1e-9)
    assert c6[at(tel, 0.4)] == pytest.approx(0.5 * 630.0, rel=1e-12)
    intact = simulate(cfg, until_held=True).summary
    assert r.summary["braking_time_s"] > intact["braking_time_s"]
    assert r.summary["outcome"] == "held"
    ev = next(e for e in r.events if e.kind == "brake_fault")
    assert (ev.time_s, ev.subject) == (0.25, "brake6") and "capacity_factor=0.5" in ev.detail


def test_delay_change_before_the_rise_moves_it_after_it_does_not():
    cfg = load_config(SCEN / "scenario_b.yaml")
    r = simulate(cfg, duration_s=0.6, actions=[(0.1, BrakeFault("brake4", delay_s=0.3)),
                                               (0.25, BrakeFault("brake6", delay_s=0.4))])
    tel = r.telemetry
    c4, c6 = (tel.brake_capacity_Nm[:, brake_column(tel, n)] for n in ("brake4", "brake6"))
    assert c4[at(tel, 0.3)] == 0.0 and c4[at(tel, 0.35)] == pytest.approx(315.0, rel=1e-9)
    assert c6[at(tel, 0.25)] == pytest.approx(315.0, rel=1e-9)       # rising already: kept
    effect = [e.data["effect"] for e in r.events if e.kind == "brake_fault"]
    assert "this engagement" in effect[0] and "next drop" in effect[1]


def _same(a: Telemetry, b: Telemetry) -> None:
    for name in ("time_s", "shaft_torque_Nm", "brake_torque_Nm", "brake_capacity_Nm",
                 "rope_force_N", "body_speed_rad_s", "hook_position_m", "brake_state", "phase"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name


def _run_with_actions(sim):
    sim.apply(BrakeRelease("brake4", False), 0.3)
    tel = [sim.advance_to(0.8)]
    sim.trigger_emergency_stop(1.0)
    sim.apply(BrakeFault("brake6", capacity_factor=0.7), 1.25)
    tel.append(sim.advance_to(2.5))
    return Telemetry.concatenate(tel)


def test_the_same_actions_at_the_same_instants_give_identical_runs():
    cfg = load_config(SCEN / "node_lower_from_upper_limit.yaml")
    a = BrakingSimulator(cfg, 1000.0)
    b = BrakingSimulator(cfg, 1000.0)
    ta, tb = _run_with_actions(a), _run_with_actions(b)
    _same(ta, tb)
    assert a.events == b.events and a.outcome == b.outcome


def test_apply_after_pickling_or_deepcopy_gives_the_same_run():
    cfg = load_config(SCEN / "node_lower_from_upper_limit.yaml")
    sim = BrakingSimulator(cfg, 1000.0)
    sim.apply(BrakeRelease("brake4", False), 0.3)
    sim.advance_to(0.45)   # dropped, not yet acting: the look-ahead copies from here
    copies = [pickle.loads(pickle.dumps(sim)), copy.deepcopy(sim), sim]
    out = []
    for c in copies:
        c.apply(BrakeFault("brake4", capacity_factor=0.5), 0.55)
        c.trigger_emergency_stop(0.9)
        out.append(c.advance_to(2.0))
    _same(out[0], out[2])
    _same(out[1], out[2])
    assert copies[0].events == copies[2].events == copies[1].events


def test_late_actions_act_at_the_model_time_and_bad_ones_are_refused():
    cfg = load_config(SCEN / "scenario_b.yaml")
    sim = BrakingSimulator(cfg, 1000.0)
    sim.trigger_emergency_stop(0.0)
    sim.advance_to(0.5)
    ev = sim.apply(BrakeFault("brake4", failed=True), 0.45)
    assert ev.time_s == 0.5 and "50.000 ms late" in ev.detail
    sim.advance_to(0.6)
    assert [e for e in sim.events if e.kind == "brake_fault"] == [ev]
    with pytest.raises(ValueError, match=r"unknown brake 'brake9'.*brake4, brake6"):
        sim.apply(BrakeRelease("brake9", False), 1.0)
    with pytest.raises(ValueError, match="capacity_factor"):
        sim.apply(BrakeFault("brake4", capacity_factor=1.5), 1.0)
    with pytest.raises(TypeError, match="SensorSet"):
        sim.apply(SensorFault("load_cell", "stuck"), 1.0)
    # (a speed command is the drive's, drive.py: at the model time, after the stop, it is
    # recorded and ignored)
    assert "ignored" in sim.apply(SpeedCommand(100.0), sim.time_s).detail


def test_runs_without_actions_are_unchanged_by_the_chunking_of_the_schedule():
    # simulate() with an empty action list takes the single-advance path: the same numbers
    cfg = load_config(SCEN / "scenario_a.yaml")
    a = simulate(cfg, until_held=True)
    b = simulate(cfg, until_held=True, actions=[])
    _same(a.telemetry, b.telemetry)
    assert a.summary == b.summary


def test_the_limit_switch_is_found_on_the_motion_a_dropped_brake_slowed():
    # a drive with little torque reserve (its limit just above the hoisting torque, 599 N m)
    cfg = load_config(SCEN / "node_hoist_to_upper_limit.yaml",
                      overrides={"drive.torque_limit_Nm": 620.0})
    sim = BrakingSimulator(cfg, 1000.0)
    t_steady = sim.limit_switch_time_s
    sim.apply(BrakeFault("brake4", capacity_factor=0.1), 0.0)    # a weak brake drags ...
    sim.apply(BrakeRelease("brake4", False), t_steady - 1.0)     # ... from 1 s before the limit
    sim.advance_to(t_steady + 1.0)
    stop = next(e for e in sim.events if e.kind == "limit_switch")
    assert stop.time_s > t_steady + 1e-3                          # reached later, still reached
    assert stop.data["rope_length_m"] == pytest.approx(cfg.rope.upper_limit_rope_length_m,
                                                        abs=1e-9)
    assert sim.stop_time_s == stop.time_s and sim.outcome == "held"


def test_a_brake_failed_in_the_config_can_be_restored_during_braking():
    cfg = load_config(SCEN / "one_brake_failed_lowering.yaml")
    failed = simulate(cfg, until_held=True).summary
    r = simulate(cfg, until_held=True, actions=[(0.5, BrakeFault("brake4", failed=False))])
    assert r.summary["outcome"] == "held"
    assert r.summary["braking_time_s"] < failed["braking_time_s"]
    tel = r.telemetry
    i4 = brake_column(tel, "brake4")
    assert tel.brake_capacity_Nm[at(tel, 0.49), i4] == 0.0
    assert tel.brake_capacity_Nm[at(tel, 0.51), i4] == pytest.approx(630.0)  # as dropped at the stop


def test_lifting_and_dropping_again_during_braking():
    r = simulate(load_config(SCEN / "scenario_b.yaml"), until_held=True,
                 actions=[(0.25, BrakeRelease("brake4", True)), (0.5, BrakeRelease("brake4", False))])
    tel = r.telemetry
    c4 = tel.brake_capacity_Nm[:, brake_column(tel, "brake4")]
    expect = {0.3: 630.0, 0.45: 630.0, 0.5: 315.0, 0.6: 0.0, 0.7: 0.0, 0.75: 315.0, 0.8: 630.0}
    for t, v in expect.items():
        assert c4[at(tel, t)] == pytest.approx(v, abs=1e-9)
    assert r.summary["outcome"] == "held"
