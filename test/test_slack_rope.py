"""Slack rope episodes: light payloads under strong, fast brakes (issue 11, item 1).

Checked against physics computed here: free flight of the payload while the rope is slack
(a parabola under gravity alone, energy conserved), the rope becoming taut where its
elongation returns to zero, and the energy balance of the whole run including the landings.
"""
import numpy as np
import pytest
from scipy.integrate import trapezoid

from crane_brake_sim.model.parameters import load_config
from crane_brake_sim.numerics.batch import simulate
from crane_brake_sim.numerics.simulator import BrakingSimulator

from test_braking import _energy_and_dissipation


def _light_payload(payload_kg=500.0, capacity_Nm=7000.0, **extra):
    """The issue's reproduction: hoisting a light payload at n_e from 2 m, brakes 11x the
    default capacity rising in 10 ms: the drum stops so fast that the payload flies on."""
    return load_config(overrides={
        "rope_length_m": 2.0, "motor_speed_rpm": 712.0, "payload_mass_kg": payload_kg,
        "brakes.brake4.capacity_Nm": capacity_Nm, "brakes.brake6.capacity_Nm": capacity_Nm,
        "brakes.brake4.ramp_s": 0.01, "brakes.brake6.ramp_s": 0.01, **extra})


def _logged_run(cfg, duration_s, rate_hz=50000.0):
    sim = BrakingSimulator(cfg, sample_rate_hz=rate_hz)
    sim.state_log = []
    sim.trigger_emergency_stop(0.0, "test")
    tel = sim.advance_to(duration_s)
    tel = tel.take(tel.time_s > 0.0)  # the sample at the stop belongs to the steady run
    log = sim.state_log
    times = np.concatenate([t for t, *_ in log])
    X = np.concatenate([x for _, x, *_ in log])
    taut = np.concatenate([np.full(t.size, tt) for t, _, _, tt, _ in log])
    L_e = np.concatenate([np.full(t.size, L) for t, _, _, _, L in log])
    assert np.array_equal(times, tel.time_s)
    return sim, tel, X, taut, L_e


@pytest.mark.parametrize("payload_kg, capacity_Nm", [(500.0, 7000.0), (1000.0, 7000.0),
                                                     (1000.0, 12000.0)])
def test_light_payload_under_strong_brakes_goes_slack_and_is_held(payload_kg, capacity_Nm):
    r = simulate(_light_payload(payload_kg, capacity_Nm), until_held=True)
    kinds = [e.kind for e in r.events]
    assert "chatter" not in kinds
    assert kinds.count("slack") >= 1 and kinds.count("taut") >= 1
    # each slack episode ends taut again: slack and taut alternate, starting with slack
    rope = [e.kind for e in r.events if e.kind in ("slack", "taut")]
    assert rope[0] == "slack"
    assert all(a != b for a, b in zip(rope, rope[1:]))
    assert r.summary["final_phase"] == "held"
    tel = r.telemetry
    slack = (tel.phase != 0) & (tel.rope_force_N == 0.0)
    assert slack.any() and (tel.rope_force_N >= 0.0).all()  # tension only


def test_free_flight_is_a_parabola_and_conserves_the_payload_energy():
    cfg = _light_payload()
    sim, tel, X, taut, L_e = _logged_run(cfg, 0.6)
    mdl = sim.model
    ev = [e for e in sim.events if e.kind in ("slack", "taut")]
    t_slack, t_taut = ev[0].time_s, ev[1].time_s
    assert ev[0].kind == "slack" and ev[1].kind == "taut" and t_taut - t_slack > 1e-3
    inside = (tel.time_s > t_slack) & (tel.time_s < t_taut)
    t, z, v = tel.time_s[inside], tel.hook_position_m[inside], tel.hook_velocity_m_s[inside]
    assert (tel.rope_force_N[inside] == 0.0).all()
    # z(t) = z0 + v0 (t - t0) - g (t - t0)^2 / 2 from the first sample of the flight
    t0, z0, v0 = t[0], z[0], v[0]
    g = cfg.gravity_m_s2
    assert np.allclose(v, v0 - g * (t - t0), rtol=0, atol=1e-9)
    assert np.allclose(z, z0 + v0 * (t - t0) - g * (t - t0) ** 2 / 2, rtol=0, atol=1e-9)
    e_payload = 0.5 * mdl.m_Q * v ** 2 + mdl.m_Q * g * z
    assert np.ptp(e_payload) < 1e-9 * mdl.m_Q * g
    # the rope straightens where its elongation comes back to zero from below; the
    # elastic tension starts from zero there (the landing's viscous part c_w eps' >= 0)
    k = int(np.searchsorted(tel.time_s, t_taut))
    delta_before = X[k - 1, mdl.idelta]
    assert delta_before <= 0.0 and X[k, mdl.idelta] > 0.0


def test_energy_is_accounted_for_through_the_landings():
    cfg = _light_payload()
    sim, tel, X, taut, L_e = _logged_run(cfg, 0.6)
    assert (~taut).any() and taut.any()
    E, P = _energy_and_dissipation(sim.model, tel.time_s, X, tel.hook_position_m, L_e, taut, tel)
    dissipated = trapezoid(P, tel.time_s)
    friction = tel.friction_work_J[-1].sum() - tel.friction_work_J[0].sum()
    lost = E[0] - E[-1]
    assert lost > 1e3
    assert friction + dissipated == pytest.approx(lost, rel=5e-3)


def test_slack_rope_goes_loose_then_straightens_without_chattering():
    """The rope goes slack where its tension k_w eps + c_w eps' reaches zero, the damping
    part pulling it there while the rope is still stretched (eps > 0, eps' < 0); it is loose
    where eps reaches zero and taut again only where eps rises through zero. (The issue's
    false chattering: taut was tried, and refused, each time k_w eps + c_w eps' turned
    positive while eps was still negative.)"""
    cfg = _light_payload()
    sim, tel, X, taut, L_e = _logged_run(cfg, 0.6)
    mdl = sim.model
    rope = [e for e in sim.events if e.subject == "rope"]
    assert [e.kind for e in rope][:3] == ["slack", "loose", "taut"]
    for e in rope:
        k = int(np.searchsorted(tel.time_s, e.time_s))  # first sample after the event
        d_before, d_after = X[k - 1, mdl.idelta], X[k, mdl.idelta]
        if e.kind == "slack":
            assert d_before > 0.0  # stretched when the tension reaches zero
        elif e.kind == "loose":
            assert d_before > 0.0 >= d_after
        else:
            assert d_before <= 0.0 < d_after
    assert len([e for e in sim.events if e.kind in ("slack", "loose", "taut")]) < 50
