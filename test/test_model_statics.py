"""The crane model against statics and structural mechanics worked out independently."""
import numpy as np
import pytest

from crane_brake_sim.model.crane import CraneModel
from crane_brake_sim.model.parameters import load_config
from crane_brake_sim.numerics.modal import ModalSystem, Segment


def _simply_supported_deflection(P, a, x, L, EI):
    """Deflection (down positive) at x of a simply supported beam, point load P at a."""
    b = L - a
    if x <= a:
        return P * b * x * (L ** 2 - b ** 2 - x ** 2) / (6 * L * EI)
    return P * a * (L - x) * (L ** 2 - a ** 2 - (L - x) ** 2) / (6 * L * EI)


def test_static_girder_deflection_matches_beam_theory():
    # 40 sine modes converge on the closed-form deflection of two girders sharing the load
    cfg = load_config(overrides={"girder_modes": 40})
    mdl = CraneModel(cfg)
    a = mdl.static_girder_deflection()
    L, EI = cfg.girder.span_m, cfg.girder.youngs_modulus_Pa * cfg.girder.second_moment_m4
    y3, b = cfg.trolley_position_m, cfg.trolley.wheelbase_m
    g = cfg.gravity_m_s2
    chi_T, chi_d = cfg.trolley.cog_offset_m, cfg.trolley.drum_offset_m
    # wheel loads of the rigid trolley (lever rule), shared by the two girders
    W = cfg.trolley.mass_kg * g, cfg.payload_mass_kg * g
    P4 = (W[0] * chi_T + W[1] * chi_d) / b / 2
    P3 = (W[0] + W[1]) / 2 - P4
    for x in (5.0, y3, y3 + b, 20.0):
        expected = -(_simply_supported_deflection(P3, y3, x, L, EI)
                     + _simply_supported_deflection(P4, y3 + b, x, L, EI))
        k = np.arange(1, 41)
        w = np.sin(k * np.pi * x / L) @ a
        assert w == pytest.approx(expected, rel=2e-3)
    # the paper: a loaded girder deflects about L/800
    assert 1 / 1500 < -np.sin(np.arange(1, 41) * np.pi * (y3 + b / 2) / L) @ a / L < 1 / 600


def test_first_girder_frequency_and_damping():
    mdl = CraneModel(load_config())
    assert mdl.omega_1 == pytest.approx(16.0, rel=0.05)  # docs/model.md, section 8
    assert mdl.c_g == pytest.approx(2 * 0.04 / mdl.omega_1)


@pytest.mark.parametrize("rpm", [712.0, -712.0, 178.0])
def test_steady_motion_is_an_equilibrium_of_the_equations(rpm):
    cfg = load_config(overrides={"motor_speed_rpm": rpm})
    mdl = CraneModel(cfg)
    x, motor, T = mdl.steady_state(cfg.rope_length_m)
    sign = int(np.sign(rpm))
    A, c = mdl.system(True, frozenset(), sign, mdl.elastic_length(cfg.rope_length_m))
    xdot = A @ x + c
    xdot[mdl.w_index(mdl.motor)] += motor / mdl.J[mdl.motor]
    # positions move with the uniform speed, nothing accelerates
    assert np.allclose(xdot[mdl.iw], 0.0, atol=1e-9)
    assert np.allclose(xdot[mdl.iad], 0.0, atol=1e-9)
    assert abs(xdot[mdl.ivq]) < 1e-9
    assert np.allclose(xdot[mdl.iq], 0.0) and abs(xdot[mdl.idelta]) < 1e-12
    # the rope carries the payload; the motor balances load and resistance (efficiency rule)
    assert mdl.tension_row(mdl.elastic_length(cfg.rope_length_m)) @ x == pytest.approx(T)
    eta = cfg.drivetrain.efficiency
    expected = mdl.r * T * ((2 - eta) if rpm > 0 else eta)
    assert motor == pytest.approx(expected)
    # the shafts between motor and drum carry the motor torque, the one beyond the drum none
    ts = x[mdl.iq] * mdl.k
    assert ts[:3] == pytest.approx([motor] * 3)
    assert ts[3] == 0.0


def test_drivetrain_frequencies_as_the_notes_state():
    mdl = CraneModel(load_config())
    n = mdl.n
    A, _ = mdl.system(True, frozenset(), 1, mdl.elastic_length(2.0))
    lam = np.linalg.eigvals(A)
    osc = np.abs(lam.imag[lam.imag > 1])
    assert osc.max() == pytest.approx(1480, rel=0.1)  # drivetrain, up to ~235 Hz
    assert np.min(lam.real) < -5e4                     # overdamped top girder modes
    assert np.max(lam.real) < 1e-6                     # nothing grows
    assert n == 10


def test_modal_solution_matches_a_tight_ode_solution():
    from scipy.integrate import solve_ivp

    mdl = CraneModel(load_config())
    A, c = mdl.system(True, frozenset({mdl.brakes[0].body}), -1, mdl.elastic_length(2.0))
    keep = np.array([i for i in range(mdl.size) if i != mdl.w_index(mdl.brakes[0].body)])
    A = A[np.ix_(keep, keep)]
    rng = np.random.default_rng(3)
    x0, _, _ = mdl.steady_state(2.0, omega_drum=-0.9)
    x0 = x0[keep] * (1 + 0.01 * rng.standard_normal(keep.size))
    b1 = np.zeros(keep.size)
    b1[-3] = 50.0  # a ramping torque on a body
    seg = Segment(ModalSystem(A), x0, c[keep], b1)
    tau = np.linspace(0, 0.05, 11)
    ref = solve_ivp(lambda t, x: A @ x + c[keep] + b1 * t, (0, 0.05), x0, method="Radau",
                    t_eval=tau, rtol=1e-11, atol=1e-14)
    scale = np.maximum(np.abs(ref.y.T).max(axis=0), 1e-12)
    assert np.max(np.abs(seg.state(tau) - ref.y.T) / scale) < 1e-6
