"""The braking simulation against physics checked independently and the paper's findings."""
from functools import lru_cache

import numpy as np
import pytest
from scipy.integrate import solve_ivp, trapezoid

from crane_brake_sim.model.crane import CraneModel
from crane_brake_sim.model.parameters import config_dir, load_config
from crane_brake_sim.model.telemetry import BRAKE_STUCK, PHASE_HELD, Telemetry
from crane_brake_sim.numerics.batch import simulate
from crane_brake_sim.numerics.simulator import BrakingSimulator

SCEN = config_dir() / "scenarios"


@lru_cache(maxsize=None)
def run(name: str, **overrides):
    return simulate(load_config(SCEN / f"{name}.yaml", overrides=overrides))


# ------------------------------------------------------------------ static equilibrium

@pytest.mark.parametrize("name", ["scenario_a", "scenario_b"])
def test_static_equilibrium_after_the_stop(name):
    r = simulate(load_config(SCEN / f"{name}.yaml"), duration_s=4.0)  # let the vibration decay
    cfg, tel, s = r.config, r.telemetry, r.summary
    mdl = CraneModel(cfg)
    assert s["final_phase"] == "held"
    W = cfg.payload_mass_kg * cfg.gravity_m_s2
    ts = dict(zip(tel.shaft_names, tel.shaft_torque_Nm[-1]))
    # the rope carries the payload weight (the payload still bobs on the lightly damped
    # rope: average the last second), the floating shaft carries nothing
    assert tel.rope_force_N[tel.time_s > tel.time_s[-1] - 1.0].mean() == pytest.approx(W, rel=2e-3)
    assert abs(ts["ts3"]) < 0.01 * s["peak_shaft_torque_Nm"]["ts3"]
    assert abs(ts["ts2"]) < 0.01 * s["peak_shaft_torque_Nm"]["ts2"]
    # J5: T_s5 - T_s4 = -(payload drum torque - resistance torque), the resistance within
    # what the mechanism's friction can hold, (1 - eta) r T
    drum = mdl.r * tel.rope_force_N[-1]
    R = tel.resistance_torque_Nm[-1]
    assert (ts["ts5"] - ts["ts4"]) * cfg.drivetrain.gear_ratio == pytest.approx(-(drum - R), rel=1e-3)
    assert abs(R) <= (1 - cfg.drivetrain.efficiency) * drum * (1 + 1e-9)
    eta = cfg.drivetrain.efficiency
    hs = abs(ts["ts5"] - ts["ts4"]) * cfg.drivetrain.gear_ratio
    assert eta * drum * 0.999 <= hs <= (2 - eta) * drum * 1.001
    # both brakes hold their drums: brake torque balances the shafts on each drum
    assert (tel.brake_state[-1] == BRAKE_STUCK).all()
    b4, b6 = tel.brake_torque_Nm[-1]
    assert b4 == pytest.approx(-(ts["ts3"] - ts["ts4"]), abs=0.5)
    assert b6 == pytest.approx(-ts["ts5"], abs=0.5)


# ------------------------------------------------------------------ rigid-body limit

def _rigid_braking(cfg):
    """Braking time and distance of the rigid mechanism (independent 1-DOF model)."""
    m = CraneModel(cfg)
    J, r, mq, g, eta = m.J.sum(), m.r, m.m_Q, m.g, m.eta
    w0 = m.omega_0
    s = np.sign(w0)

    def rhs(t, y):  # drum: J w' = -s M_b - c r T,  payload: T = m (g + r w'),  c = 1 + s (1 - eta)
        c = 1 + s * (1 - eta)
        Mb = sum(b.capacity(t) for b in m.brakes)
        return [(-s * Mb - c * r * mq * g) / (J + c * mq * r * r), y[0]]

    stop = lambda t, y: y[0]
    stop.terminal = True
    sol = solve_ivp(rhs, (0, 30), [w0, 0.0], events=stop, rtol=1e-11, atol=1e-13, max_step=0.01)
    return sol.t_events[0][0], abs(r * sol.y_events[0][0][1])


STIFF = {**{f"crane.drivetrain.stiffness_Nm_per_rad.k{i}": v * 1e3
            for i, v in zip(range(2, 6), [5.038e9, 6.454e8, 1.606e9, 2.6e9])},
         "crane.rope.axial_stiffness_N": 1.566e11, "crane.girder.youngs_modulus_Pa": 2.06e14}


@pytest.mark.parametrize("name", ["scenario_a", "scenario_b", "one_brake_failed_lowering"])
def test_rigid_body_limit(name):
    cfg = load_config(SCEN / f"{name}.yaml", overrides=STIFF)
    s = simulate(cfg).summary
    t_rigid, d_rigid = _rigid_braking(cfg)
    assert s["braking_time_s"] == pytest.approx(t_rigid, rel=3e-3)
    assert s["braking_distance_m"] == pytest.approx(d_rigid, rel=3e-3)


# ------------------------------------------------------------------ energy balance

def _energy_and_dissipation(mdl, times, X, hook, L_e, taut, tel):
    a, ad = X[:, mdl.ia], X[:, mdl.iad]
    q, w = X[:, mdl.iq], X[:, mdl.iw]
    d, v = X[:, mdl.idelta], X[:, mdl.ivq]
    kin = (0.5 * np.einsum("ki,ij,kj->k", ad, mdl.M_gt, ad) + 0.5 * (w ** 2) @ mdl.J
           + 0.5 * mdl.m_Q * v ** 2)
    rope = np.where(taut & (d > 0), 0.5 * mdl.k_w / L_e * d ** 2, 0.0)
    pot = (0.5 * (a ** 2) @ mdl.K_g + 0.5 * (q ** 2) @ mdl.k + rope
           + mdl.m_T * mdl.g * a @ mdl.N_T + mdl.m_Q * mdl.g * hook)
    dw = w[:, :-1] - w[:, 1:]
    rate = ad @ mdl.N_d + mdl.r * w[:, mdl.drum] - v
    p_damp = (mdl.c_s * (dw ** 2) @ mdl.k + mdl.c_g * (ad ** 2) @ mdl.K_g
              + np.where(taut, mdl.c_w / L_e * rate ** 2, 0.0))
    p_res = np.abs(tel.resistance_torque_Nm * w[:, mdl.drum])
    return kin + pot, p_damp + p_res


@pytest.mark.parametrize("name", ["scenario_a", "scenario_b", "one_brake_failed_lowering"])
def test_energy_lost_equals_friction_work_plus_dissipation(name):
    cfg = load_config(SCEN / f"{name}.yaml")
    sim = BrakingSimulator(cfg, sample_rate_hz=50000.0)
    sim.state_log = []
    sim.trigger_emergency_stop(0.0, "test")
    tel = sim.advance_to(cfg.simulation.duration_s)
    tel = tel.take(tel.time_s > 0.0)  # the sample at the stop instant belongs to the steady run
    mdl = sim.model
    times = np.concatenate([t for t, *_ in sim.state_log])
    X = np.concatenate([x for _, x, *_ in sim.state_log])
    taut = np.concatenate([np.full(t.size, tt) for t, _, _, tt, _ in sim.state_log])
    L_e = np.concatenate([np.full(t.size, L) for t, _, _, _, L in sim.state_log])
    assert np.array_equal(times, tel.time_s)
    E, P = _energy_and_dissipation(mdl, times, X, tel.hook_position_m, L_e, taut, tel)
    dissipated = trapezoid(P, times)
    friction = tel.friction_work_J[-1].sum() - tel.friction_work_J[0].sum()
    lost = E[0] - E[-1]
    assert lost > 5e3
    assert friction + dissipated == pytest.approx(lost, rel=2e-3)
    # and the friction work is the integral of the friction power
    assert trapezoid(tel.friction_power_W.sum(axis=1), times) == pytest.approx(friction, rel=1e-4)


# ------------------------------------------------------------------ numerical convergence

@pytest.mark.parametrize("name", ["scenario_a", "scenario_b"])
def test_peaks_converge_with_grid_and_rope_tolerance(name):
    def peaks(**ov):
        tel = simulate(load_config(SCEN / f"{name}.yaml", overrides=ov), duration_s=1.0).telemetry
        ts = tel.shaft_torque_Nm
        return np.array([ts[:, 1].max(), -ts[:, 1].min(), ts[:, 2].max(), -ts[:, 3].min(),
                         tel.rope_force_N.max()])
    coarse = peaks()
    fine = peaks(**{"simulation.sample_rate_hz": 40000.0, "simulation.event_step_s": 2.5e-5,
                    "simulation.rope_length_tolerance": 1e-4})
    assert np.allclose(coarse, fine, rtol=2e-3)


def test_samples_do_not_depend_on_how_time_is_advanced():
    """The node advances 1 ms at a time; a batch run in one go: same samples."""
    cfg = load_config(SCEN / "scenario_a.yaml")
    whole = BrakingSimulator(cfg, sample_rate_hz=1000.0)
    whole.trigger_emergency_stop(0.0)
    a = whole.advance_to(0.8)
    ticks = BrakingSimulator(cfg, sample_rate_hz=1000.0)
    ticks.trigger_emergency_stop(0.0)
    b = Telemetry.concatenate([ticks.advance_to(k * 1e-3) for k in range(0, 801)])
    assert np.array_equal(a.time_s, b.time_s)
    assert np.allclose(a.shaft_torque_Nm, b.shaft_torque_Nm, rtol=1e-9, atol=1e-6)
    assert np.allclose(a.rope_force_N, b.rope_force_N, rtol=1e-12, atol=1e-6)


@pytest.mark.parametrize("clock_at_stop_s", [3600.0, 86400.0])
def test_a_stop_after_hours_of_running_brakes_the_same(clock_at_stop_s):
    """The node's clock starts at its launch: a stop after a day must give the same run.
    (At 86400 s a clock reading is only good to ~1e-11 s: capacity breakpoints must still
    be recognised as such.)"""
    cfg = load_config(overrides={"rope_length_m": 10.0})

    def braking(t_stop):
        # what matters is the clock's magnitude; starting at the stop keeps the samples
        # on the same instants relative to it (t_stop - 0.01 + k dt may round either way)
        sim = BrakingSimulator(cfg, start_time_s=t_stop)
        sim.trigger_emergency_stop(t_stop, "test")
        sim.advance_to(t_stop)
        tel = sim.advance_to(t_stop + 1.0)
        return tel, [(e.time_s - t_stop, e.kind, e.subject) for e in sim.events]

    ref, ref_events = braking(0.0)
    late, late_events = braking(clock_at_stop_s)
    assert [e[1:] for e in late_events] == [e[1:] for e in ref_events]
    assert np.allclose([e[0] for e in late_events], [e[0] for e in ref_events], rtol=0, atol=1e-9)
    assert len(late) == len(ref)
    for name in ("shaft_torque_Nm", "rope_force_N", "brake_torque_Nm", "girder_moment_Nm"):
        a, b = getattr(late, name), getattr(ref, name)
        assert np.abs(a - b).max() <= 1e-6 * np.abs(b).max(), name


def test_stop_applied_at_its_instant_between_samples():
    cfg = load_config(overrides={"rope_length_m": 10.0})
    sim = BrakingSimulator(cfg, sample_rate_hz=1000.0)
    sim.advance_to(0.0203)
    assert sim.phase == "running"
    ev = sim.trigger_emergency_stop(0.02047, "test")
    assert ev is not None and sim.trigger_emergency_stop(0.0206) is None  # repeated: ignored
    sim.advance_to(0.5)
    assert sim.stop_time_s == pytest.approx(0.02047)
    brake_start = [e.time_s for e in sim.events if e.kind == "capacity"]
    assert brake_start[0] == pytest.approx(0.02047 + cfg.brakes[0].delay_s)


def test_stopped_is_true_from_the_moment_a_stop_is_accepted():
    """``stopped`` covers the pending stop (stop_time_s is still None until advance_to
    reaches it), also in a pickled copy made in between (the node's look-ahead hand-over)."""
    import pickle

    cfg = load_config(overrides={"rope_length_m": 10.0})
    sim = BrakingSimulator(cfg, sample_rate_hz=1000.0)
    sim.advance_to(0.01)
    assert not sim.stopped
    assert sim.trigger_emergency_stop(0.0105, "test") is not None
    assert sim.stop_time_s is None and sim.stopped
    copy = pickle.loads(pickle.dumps(sim))
    assert copy.stopped and copy.stop_time_s is None
    sim.advance_to(0.02)
    assert sim.stopped and sim.stop_time_s == pytest.approx(0.0105)
    limit = BrakingSimulator(load_config(overrides={"rope_length_m": 2.5}), sample_rate_hz=1000.0)
    limit.advance_to(10.0)
    assert limit.stopped and limit.stop_source == "limit_switch"


def test_limit_switch_stops_at_the_upper_limit():
    cfg = load_config(overrides={"rope_length_m": 2.5})
    sim = BrakingSimulator(cfg, sample_rate_hz=1000.0)
    tel = sim.advance_to(10.0)
    v = CraneModel(cfg).r * CraneModel(cfg).omega_0
    assert sim.stop_source == "limit_switch"
    assert sim.stop_time_s == pytest.approx(0.5 / v)
    assert [e.kind for e in sim.events][0] == "limit_switch"
    assert tel.rope_length_m[tel.time_s <= sim.stop_time_s].min() >= 2.0 - 1e-9


# ------------------------------------------------------------------ the paper's findings

def _phase_means(tel, column, spans):
    return [tel.shaft_torque_Nm[(tel.time_s >= a) & (tel.time_s < b), column].mean() for a, b in spans]


@pytest.mark.parametrize("name", ["scenario_a", "scenario_b"])
def test_three_phases_with_piecewise_constant_means(name):
    r = run(name)
    tel, s = r.telemetry, r.summary
    held = s["braking_time_s"]
    # phase 1 (no brake): the mean shaft torque is the same early and late in the phase
    m1 = _phase_means(tel, 2, [(0.02, 0.1), (0.1, 0.18)])
    assert m1[0] == pytest.approx(m1[1], rel=0.05)
    # phase 3 (held): constant mean again, different from phase 1
    m3 = _phase_means(tel, 2, [(held + 0.3, held + 0.6), (held + 0.6, held + 0.9)])
    assert m3[0] == pytest.approx(m3[1], abs=0.02 * abs(m1[0]))
    assert abs(m3[0] - m1[0]) > 0.1 * abs(m1[0])
    # phase 2 follows the brake capacity ramp: the mean moves between the two levels
    m2 = _phase_means(tel, 3, [(0.2, 0.25), (0.25, 0.3)])
    assert m2[0] != pytest.approx(m2[1], rel=0.2)


@pytest.mark.parametrize("name", ["scenario_a", "scenario_b"])
def test_shaft_torques_reverse_during_braking(name):
    s = run(name).summary
    assert s["min_shaft_torque_Nm"]["ts3"] < -0.2 * s["peak_shaft_torque_Nm"]["ts3"] < 0
    assert s["min_shaft_torque_Nm"]["ts5"] < 0 < s["peak_shaft_torque_Nm"]["ts5"]


@pytest.mark.parametrize("name", ["scenario_a", "scenario_b"])
def test_identical_brakes_hold_unequally(name):
    b4, b6 = run(name).summary["final_brake_torque_Nm"].values()
    w = run(name).summary["friction_work_J"]
    assert abs(abs(b4) - abs(b6)) > 0.3 * max(abs(b4), abs(b6))
    assert w["brake4"] == pytest.approx(w["brake6"], rel=0.02)  # almost equal friction work


def test_stick_slip_of_the_brake_drums_in_scenario_a():
    r = run("scenario_a")
    kinds = [(e.kind, e.subject) for e in r.events if e.subject in ("J4", "J6")]
    first_stick = kinds.index(next(k for k in kinds if k[0] == "stick"))
    assert ("slip", "J4") in kinds[first_stick:] or ("slip", "J6") in kinds[first_stick:]
    assert sum(r.summary["stick_slip_transitions"].values()) >= 3


def test_peak_rope_force_after_braking_ends_hoisting_and_starts_lowering():
    a, b = run("scenario_a"), run("scenario_b")
    t_peak_a = a.telemetry.time_s[np.argmax(a.telemetry.rope_force_N)]
    t_peak_b = b.telemetry.time_s[np.argmax(b.telemetry.rope_force_N)]
    assert t_peak_a > a.summary["braking_time_s"]
    t_bs = b.config.brakes[0].delay_s
    assert t_bs < t_peak_b < b.summary["braking_time_s"]
    for r in (a, b):  # the girder moment peaks at about the same time as the rope force
        t_m = r.telemetry.time_s[np.argmax(r.telemetry.girder_moment_Nm)]
        t_f = r.telemetry.time_s[np.argmax(r.telemetry.rope_force_N)]
        assert abs(t_m - t_f) < 0.05


def test_one_brake_failing_while_lowering_multiplies_work_and_distance():
    both, one = run("scenario_b"), run("one_brake_failed_lowering")
    assert one.summary["braking_distance_m"] > 2.0 * both.summary["braking_distance_m"]
    assert one.summary["friction_work_J"]["brake6"] > 3.0 * both.summary["friction_work_J"]["brake6"]
    assert one.summary["friction_work_J"]["brake4"] == 0.0
    assert one.summary["final_phase"] == "held"


def test_brake_4_failing_while_hoisting_raises_the_reducer_shaft_peaks():
    both, one = run("scenario_a"), run("one_brake_failed_hoisting")
    for shaft in ("ts4", "ts5"):
        rng_both = both.summary["shaft_torque_range_Nm"][shaft]
        assert one.summary["shaft_torque_range_Nm"][shaft] > 1.2 * rng_both


def test_low_speed_hoisting_reverses_before_the_brakes_grip():
    low = run("low_speed_hoisting_010")
    assert low.summary["reversed_before_stop"] is True
    assert run("scenario_a").summary["reversed_before_stop"] is False
    tel = low.telemetry
    # the load drives the drum backwards: the hook ends below where it was at the stop
    assert tel.hook_position_m[-1] < tel.hook_position_m[0]
    # the drum stopped and turned back before the brakes had any capacity (t_bs)
    first_zero = next(e.time_s for e in low.events if e.kind in ("reverse", "stick") and e.subject == "J5")
    assert first_zero < low.config.brakes[0].delay_s


def test_a_failed_brake_is_reported_failed_and_never_acts():
    tel = run("one_brake_failed_lowering").telemetry
    assert (tel.brake_state[:, 0] == 3).all()
    assert (tel.brake_torque_Nm[:, 0] == 0).all()
    assert (tel.phase[-100:] == PHASE_HELD).all()


def test_published_angles_speeds_and_torques_are_consistent():
    r = run("scenario_a")
    tel, mdl = r.telemetry, CraneModel(r.config)
    ig = mdl.i_g
    drum = tel.body_angle_rad[:, mdl.drum]
    on_drum = tel.body_angle_rad / np.where(np.arange(mdl.m) == mdl.drum, 1.0, ig)
    # shaft torque = k (theta_i - theta_i+1), drum-referred angles, reported / i_g
    assert np.allclose(np.diff(-on_drum, axis=1) * mdl.k / ig, tel.shaft_torque_Nm, atol=1e-6)
    # brake drums are the bodies J4 and J6; the drum angle gives the rope paid out
    assert np.array_equal(tel.brake_angle_rad, tel.body_angle_rad[:, [2, 4]])
    assert np.allclose(tel.rope_length_m, r.config.rope_length_m - mdl.r * drum)
    # speeds: J5 on the drum axis, the motor's rpm from J2
    assert np.allclose(tel.motor_speed_rpm, tel.body_speed_rad_s[:, 0] * 60 / (2 * np.pi))
    # friction power is |brake torque x slip speed|, both on the high-speed shaft
    assert np.allclose(tel.friction_power_W, np.abs(tel.brake_torque_Nm * tel.brake_speed_rad_s))


def test_summary_names_the_stop_source():
    assert run("scenario_b").summary["stop_source"] == "batch"
    assert run("scenario_a").summary["stop_source"] == "limit_switch"  # at l0b = 2 m


# ------------------------------------------------------------------ run length and inputs

def test_rope_damping_uses_the_rope_length_at_the_stop():
    """c_w = 2 xi_w sqrt(k_w m_Q (l + 2 l_d)) with l at the stop (the paper's reading): a
    stop at the upper limit switch (2 m) brakes the same after hoisting from 10 m as in
    scenario A, which starts there."""
    a = run("scenario_a")
    cfg = load_config(overrides={"rope_length_m": 10.0, "simulation.pre_stop_s": 0.0})
    sim = BrakingSimulator(cfg, start_time_s=0.0)
    limit = sim.limit_switch_time_s
    sim.advance_to(limit + 2.0)
    mdl = sim.model
    l_d = mdl.l_d
    expected = 2 * cfg.rope.damping_ratio * np.sqrt(mdl.k_w * mdl.m_Q * (2.0 + 2 * l_d))
    assert mdl.c_w == pytest.approx(expected, rel=1e-12)
    assert mdl.c_w != pytest.approx(mdl.rope_damping_coefficient(10.0), rel=1e-3)
    hoisted = simulate(cfg, stop_time_s=limit + 10.0, duration_s=2.0)  # the limit switch stops it
    assert hoisted.summary["stop_source"] == "limit_switch"
    for key in ("peak_rope_force_N", "braking_time_s", "peak_girder_moment_Nm"):
        assert hoisted.summary[key] == pytest.approx(a.summary[key], rel=1e-6), key


def test_duration_counts_from_the_stop_however_it_came():
    """The limit switch fires during the pre-stop motion: 1.5 s after it, not after t = 0."""
    cfg = load_config(overrides={"rope_length_m": 10.0, "simulation.pre_stop_s": 100.0})
    r = simulate(cfg, duration_s=1.5, sample_rate_hz=1000.0)
    v = CraneModel(cfg).r * CraneModel(cfg).omega_0
    t_limit = -100.0 + 8.0 / v
    assert r.summary["stop_source"] == "limit_switch"
    assert r.summary["stop_time_s"] == pytest.approx(t_limit, abs=1e-9)
    assert r.telemetry.time_s[-1] == pytest.approx(t_limit + 1.5, abs=1e-3)


def test_until_held_runs_past_the_held_instant_by_the_settle_time():
    """One brake failed while lowering takes ~4 s: the run goes on until held + settle,
    whatever the configured duration."""
    cfg = load_config(SCEN / "one_brake_failed_lowering.yaml",
                      overrides={"simulation.duration_s": 1.0, "simulation.sample_rate_hz": 1000.0})
    r = simulate(cfg, until_held=True, settle_s=0.5)
    s = r.summary
    assert s["final_phase"] == "held"
    assert s["braking_time_s"] > 3.0
    assert r.telemetry.time_s[-1] == pytest.approx(s["braking_time_s"] + 0.5, abs=1.5e-3)
    # bounded: a mechanism that is never held (both brakes failed) stops at the maximum
    loose = cfg.with_overrides({"brakes.brake6.failed": True})
    r = simulate(loose, until_held=True, max_duration_s=0.7)
    assert r.summary["final_phase"] == "braking"
    assert r.telemetry.time_s[-1] == pytest.approx(0.7, abs=1.5e-3)


def test_modes_kept_across_runs_change_nothing():
    """The modes of a crane are kept across runs (same crane, same stop length): a run
    with them equals a run from nothing, and a stop at another length builds its own."""
    from crane_brake_sim.numerics.simulator import clear_mode_cache

    def fresh(cfg):
        clear_mode_cache()
        return simulate(cfg, duration_s=1.0)

    a = load_config(SCEN / "scenario_a.yaml")
    ten = load_config(overrides={"rope_length_m": 10.0})  # stopped at t = 0, at 10 m
    ref_a, ref_ten = fresh(a), fresh(ten)
    simulate(a, duration_s=1.0)  # fill the cache with the 2 m stop's modes
    for cfg, ref in ((ten, ref_ten), (a, ref_a)):
        again = simulate(cfg, duration_s=1.0)
        assert np.array_equal(again.telemetry.shaft_torque_Nm, ref.telemetry.shaft_torque_Nm)
        assert np.array_equal(again.telemetry.rope_force_N, ref.telemetry.rope_force_N)
        assert again.summary["peak_rope_force_N"] == ref.summary["peak_rope_force_N"]
    assert ref_ten.summary["peak_rope_force_N"] != ref_a.summary["peak_rope_force_N"]


def test_advancing_to_no_later_time_gives_no_samples():
    """advance_to a time not after the model's (the same time, an earlier one, NaN from a
    broken clock) returns an empty block and leaves the model where it is."""
    sim = BrakingSimulator(load_config(SCEN / "scenario_a.yaml"))
    sim.trigger_emergency_stop(0.0, "test")
    first = sim.advance_to(0.1)
    for t in (0.1, 0.05, float("nan")):
        tel = sim.advance_to(t)
        assert len(tel) == 0 and sim.time_s == pytest.approx(0.1)
    # and then on as if nothing had been asked: the samples in (0.1, 0.2]
    assert len(first) and len(sim.advance_to(0.2)) == round(0.1 * sim.sample_rate_hz)
