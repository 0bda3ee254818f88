"""The paper's findings 8 and 9 (docs/model.md, section 9) with the default drum radius
R_d = 0.411 m, and why the former 0.336 m was replaced (issue 13)."""
from functools import lru_cache

import numpy as np
import pytest

from crane_brake_sim.model.crane import CraneModel
from crane_brake_sim.model.parameters import config_dir, load_config
from crane_brake_sim.numerics.batch import simulate

SCEN = config_dir() / "scenarios"
RATED_LOAD_KG = 32816.0


@lru_cache(maxsize=None)
def summary(name: str, **overrides):
    return simulate(load_config(SCEN / f"{name}.yaml", overrides=overrides), until_held=True).summary


def test_default_drum_radius_is_the_calibrated_one():
    cfg = load_config()
    assert cfg.rope.drum_radius_m == 0.411
    mdl = CraneModel(cfg)
    # rated hoisting speed 7.5 m/min with m_s = 3 and i_g = 81.7
    assert mdl.r * mdl.omega_0 * 60 * (cfg.drivetrain.rated_speed_rpm / cfg.motor_speed_rpm) \
        == pytest.approx(7.5, rel=5e-3)
    # each brake holds about 1.31x the full-load torque at the drum, eta r m_Q g (the
    # resistance helping, as at rest and when lowering)
    per_brake = cfg.brakes[0].capacity_Nm * cfg.drivetrain.gear_ratio
    load = mdl.eta * mdl.r * RATED_LOAD_KG * cfg.gravity_m_s2
    assert per_brake / load == pytest.approx(1.31, abs=0.01)


# ------------------------------------------------------------------ finding 8 (Fig. 12)

def test_quarter_speed_full_load_reverses_the_drum_before_the_brakes_act():
    full = summary("low_speed_hoisting_025")
    assert full["drum_reversed_before_brakes_act"] is True
    three_quarters = summary("low_speed_hoisting_025", payload_mass_kg=0.75 * RATED_LOAD_KG)
    assert three_quarters["drum_reversed_before_brakes_act"] is False
    assert summary("low_speed_hoisting_010")["drum_reversed_before_brakes_act"] is True
    # at full speed the drum is still turning forward when the brakes start to act
    assert summary("scenario_a")["drum_reversed_before_brakes_act"] is False


def _rigid_stop_before_reversal_s(cfg) -> float:
    """Rigid mechanism, hoisting, no brake: the load and the resistance stop the drum at
    t0 = J_eff w0 / ((2 - eta) r m_Q g)."""
    m = CraneModel(cfg)
    J_eff = m.J.sum() + m.m_Q * m.r ** 2
    return J_eff * m.omega_0 / ((2 - m.eta) * m.r * m.m_Q * m.g)


@pytest.mark.parametrize("name", ["low_speed_hoisting_025", "low_speed_hoisting_010"])
def test_drum_stops_when_the_rigid_body_estimate_says(name):
    """The reversal instant of the elastic model is that of the rigid mechanism (the shafts
    and rope add vibration, not delay), so the rigid estimate below is the right tool."""
    r = simulate(load_config(SCEN / f"{name}.yaml"), until_held=True)
    first_back = next(e.time_s for e in r.events if e.kind == "backward")
    assert first_back == pytest.approx(_rigid_stop_before_reversal_s(r.config), rel=0.05)


def test_finding_8_second_half_cannot_hold_with_table_1():
    """Section 5.2: at 0.25 and 0.1 n_e 'the braking torque has not reached full capacity
    when braking ends'. Rigid-body bound: the drum reverses at t0 < t_bs and is driven
    backwards by the lowering load torque L = eta r m_Q g until the brakes act; during the
    capacity ramp the brakes can take out at most (M/2 - L) t_ba of angular momentum before
    the capacity is full (M = both brakes' M_blim). Stopping within the ramp needs
    L (t_bs - t0) <= (M/2 - L) t_ba: with Table 1 at 0.1 n_e it fails by a factor of ~4,
    and the elastic model indeed holds only after the capacity is full."""
    cfg = load_config(SCEN / "low_speed_hoisting_010.yaml")
    m = CraneModel(cfg)
    bk = m.brakes[0]
    M = sum(b.capacity_Nm for b in m.brakes)
    L = m.eta * m.r * m.m_Q * m.g
    t0 = _rigid_stop_before_reversal_s(cfg)
    assert t0 < bk.delay_s  # the reversal before the brakes act (the first half)
    momentum_to_stop = L * (bk.delay_s - t0)
    removable_in_ramp = (M / 2 - L) * bk.ramp_s
    assert momentum_to_stop > 3 * removable_in_ramp
    # the largest drum radius for which both halves could hold at 0.25 n_e and 0.1 n_e:
    # t0(0.1 n_e) = 0.4 t0(0.25 n_e) < 0.4 t_bs, so t_bs - t0 > 0.6 t_bs needs
    # M / (2 L) - 1 > 0.6 t_bs / t_ba, i.e. r < M / (2 (1 + 0.6 t_bs / t_ba) eta m_Q g)
    r_max = M / (2 * (1 + 0.6 * bk.delay_s / bk.ramp_s) * m.eta * m.m_Q * m.g)
    assert r_max == pytest.approx(0.082, abs=0.001) and m.r > r_max
    s = summary("low_speed_hoisting_010")
    assert s["braking_time_s"] > bk.delay_s + bk.ramp_s


# ------------------------------------------------------------------ finding 9 (Fig. 10)

@pytest.mark.parametrize("n0", [712.0, -712.0])
def test_shorter_brake_ramp_gives_higher_torque_ranges(n0):
    fast = summary("scenario_a", motor_speed_rpm=n0)            # t_ba = 0.1 s
    slow = summary("slow_brake_ramp", motor_speed_rpm=n0)       # t_ba = 0.3 s
    for shaft in ("ts3", "ts4", "ts5"):
        assert fast["shaft_torque_range_Nm"][shaft] > 1.01 * slow["shaft_torque_range_Nm"][shaft], shaft
        assert fast["peak_shaft_torque_Nm"][shaft] >= slow["peak_shaft_torque_Nm"][shaft] - 1e-9, shaft


@pytest.mark.parametrize("n0", [712.0, -712.0])
def test_larger_brake_capacity_gives_higher_torque_ranges(n0):
    weak = summary("scenario_a", motor_speed_rpm=n0)             # M_blim = 51,471 N m
    strong = summary("strong_brakes", motor_speed_rpm=n0)        # M_blim = 102,125 N m
    for shaft in ("ts3", "ts4", "ts5"):
        assert strong["shaft_torque_range_Nm"][shaft] > 1.1 * weak["shaft_torque_range_Nm"][shaft], shaft
        assert strong["peak_shaft_torque_Nm"][shaft] >= weak["peak_shaft_torque_Nm"][shaft] - 1e-9, shaft


def test_former_drum_radius_reproduces_neither_finding():
    """R_d = 0.336 m (scenarios/drum_radius_0336.yaml): the drum still turns forward when
    the brakes start at 0.25 n_e, and the hoisting range of T_s4 is smaller for the
    shorter ramp."""
    old = {"crane.rope.drum_radius_m": 0.336}
    assert summary("drum_radius_0336", motor_speed_rpm=178.0)["drum_reversed_before_brakes_act"] is False
    fast = summary("scenario_a", **old)
    slow = summary("slow_brake_ramp", **old)
    assert fast["shaft_torque_range_Nm"]["ts4"] < slow["shaft_torque_range_Nm"]["ts4"]
