"""The exact LTI solution against an independent tight ODE solution and quadrature."""
import numpy as np
import pytest
from scipy.integrate import quad, solve_ivp

from crane_brake_sim.numerics.modal import DefectiveSystemError, ModalSystem, Segment


@pytest.fixture
def system():
    rng = np.random.default_rng(1)
    N = 7
    A = rng.normal(size=(N, N)) - 3 * np.eye(N)
    A[:, 0] = 0.0  # a zero eigenvalue, like the drivetrain's rigid-body mode
    x0, b0, b1 = rng.normal(size=(3, N))
    sol = solve_ivp(lambda t, x: A @ x + b0 + b1 * t, (0, 2), x0, rtol=1e-12, atol=1e-12,
                    dense_output=True)
    return A, x0, b0, b1, sol, rng.normal(size=(1, N))


def test_state_on_uniform_and_irregular_grids(system):
    A, x0, b0, b1, sol, _ = system
    seg = Segment(ModalSystem(A), x0, b0, b1)
    uniform_then_odd = np.append(np.linspace(0.1, 1.9, 500), 1.9 + 1e-3 * np.pi)  # an event grid
    for tau in (np.linspace(0, 2, 401), np.sort(np.random.default_rng(2).uniform(0, 2, 50)),
                uniform_then_odd):
        assert np.abs(seg.state(tau) - sol.sol(tau).T).max() < 1e-10


def test_first_and_second_integrals(system):
    A, x0, b0, b1, sol, u = system
    sys_ = ModalSystem(A)
    seg = Segment(sys_, x0, b0, b1)
    W = sys_.rows(u)
    f = lambda t: (u @ sol.sol(t))[0]
    tau = np.array([1e-7, 0.3, 1.0, 2.0])
    I1 = [quad(f, 0, t, epsabs=1e-14)[0] for t in tau]
    I2 = [quad(lambda s: quad(f, 0, s, epsabs=1e-14)[0], 0, t, epsabs=1e-13)[0] for t in tau]
    assert np.allclose(seg.evaluate(tau, W, 1)[:, 0], I1, rtol=1e-9, atol=1e-12)
    assert np.allclose(seg.evaluate(tau, W, 2)[:, 0], I2, rtol=1e-9, atol=1e-12)
    # the single-point fast path agrees with the grid evaluation, derivative included
    prog = seg.program([(W, 0), (W, 1), (W, 2)])
    t, h = 1.3, 1e-6
    on_grid = prog(np.array([t - h, t, t + h]))
    for level in range(3):
        g, dg = prog.point_function(level)(t)
        assert g[0] == pytest.approx(on_grid[level][1, 0], rel=1e-12)
        num = (on_grid[level][2, 0] - on_grid[level][0, 0]) / (2 * h)
        assert dg[0] == pytest.approx(num, rel=1e-6)
        if level:  # d/dtau of an integral is the integrand
            assert dg[0] == pytest.approx(on_grid[level - 1][1, 0], rel=1e-12)


def test_stiff_modes_do_not_lose_accuracy():
    # eigenvalues from -1e5 to -1: the overdamped girder modes next to slow ones
    lam = -np.logspace(0, 5, 6)
    Q = np.linalg.qr(np.random.default_rng(4).normal(size=(6, 6)))[0]
    A = Q @ np.diag(lam) @ Q.T
    x0 = np.ones(6)
    b0 = np.arange(6.0)
    seg = Segment(ModalSystem(A), x0, b0, np.zeros(6))
    tau = np.linspace(0, 0.5, 1001)
    exact = np.array([Q @ (np.exp(lam * t) * (Q.T @ x0) + (np.exp(lam * t) - 1) / lam * (Q.T @ b0))
                      for t in tau])
    assert np.abs(seg.state(tau) - exact).max() < 1e-12


def test_defective_matrix_is_refused():
    with pytest.raises(DefectiveSystemError):
        ModalSystem(np.array([[0.0, 1.0], [0.0, 0.0]]))


def test_growing_mode_on_a_grid_starting_before_zero():
    # a grid may start at negative tau: a mode is left out only if it is negligible on
    # the whole grid, not just at its first point
    from scipy.linalg import expm
    A = np.array([[100.0, 0.0], [1.0, -2.0]])
    x0 = np.array([1.0, 0.5])
    seg = Segment(ModalSystem(A), x0, np.zeros(2), np.zeros(2))
    tau = np.array([-1.0, 0.0, 0.1])
    exact = np.array([expm(A * t) @ x0 for t in tau])
    assert np.allclose(seg.state(tau), exact, rtol=1e-10, atol=1e-12)


def test_outputs_that_are_multiples_share_their_exponentials(system):
    """Outputs that are other outputs times a constant (a shaft torque and its twist) are
    found in the template and evaluated from one row of the product (kernels.eval_grid),
    with each output's own polynomial part: the same values as each evaluated alone, and
    as the independent ODE solution."""
    from crane_brake_sim.numerics import kernels
    A, x0, b0, b1, sol, u = system
    sys_ = ModalSystem(A)
    seg = Segment(sys_, x0, b0, b1)
    v = np.random.default_rng(5).normal(size=(1, A.shape[0]))
    rigid = np.zeros((1, A.shape[0]))  # an output without exponentials (here zero)
    U = np.vstack([u, -2.5 * u, v, 1e3 * u, 4.0 * v, rigid])
    prog = seg.program([(sys_.rows(U), 0)])
    first, row = prog.template.shared_columns
    assert first.tolist() == [0, 0, 2, 0, 2, -1] and row.tolist() == [0, 0, 1, 0, 1, -1]
    tau = np.append(np.linspace(0.0, 1.9, 300), 1.9 + 1e-3 * np.pi)
    expected = (U @ sol.sol(tau)).T
    got = prog(tau)[0]
    assert np.abs(got - expected).max() <= 1e-9 * np.abs(expected).max()
    # the shared product against the product of every column
    tp = prog.template
    args = (prog._stacked, tp.lam, tp.nr, tp.nr, tp.nc, tau, 0, tp._no_offsets, 64)
    alone = kernels.eval_grid(*args, np.zeros((2, 0), np.int64))
    shared = kernels.eval_grid(*args, tp.shared_columns)
    assert np.abs(shared - alone).max() <= 1e-13 * np.abs(alone).max()
    # and with the blocked exponentials of an evenly spaced grid (its end on the grid)
    grid = 0.0123 + 1e-3 * np.arange(1, 301)
    blocked = kernels.eval_grid(prog._stacked, tp.lam, tp.nr, tp.nr, tp.nc, grid,
                                grid.size, tp.block_offsets(1e-3), 64, tp.shared_columns)
    direct = kernels.eval_grid(*args[:5], grid, 0, tp._no_offsets, 64,
                               np.zeros((2, 0), np.int64))
    assert np.abs(blocked - direct).max() <= 1e-12 * np.abs(direct).max()
    # a multiple to round-off (1e-15 of it another output) shares, and stays within
    # round-off of its own product
    noisy = -3.0 * u + 1e-15 * np.abs(u).max() / np.abs(v).max() * v
    prog2 = seg.program([(sys_.rows(np.vstack([u, noisy, v])), 0)])
    tp2 = prog2.template
    assert tp2.shared_columns[0].tolist() == [0, 0, 2]
    args2 = (prog2._stacked, tp2.lam, tp2.nr, tp2.nr, tp2.nc, tau, 0, tp2._no_offsets, 64)
    alone = kernels.eval_grid(*args2, np.zeros((2, 0), np.int64))
    shared = kernels.eval_grid(*args2, tp2.shared_columns)
    assert np.abs(shared - alone).max() <= 1e-13 * np.abs(alone).max()
    # a complex ratio is not a multiple; nor are columns proportional only to 1e-9
    T = np.array([[1.0 + 1j, 2.0 + 2j, 1j - 1.0, 1.0 + 1j], [0.5, 1.0, 0.5j, 0.5 + 1e-9]])
    assert kernels.shared_columns(T, 1e-12)[0].tolist() == [0, 0, 2, 3]
    assert kernels.shared_columns(T[:, [0, 2]].copy(), 1e-12).shape == (2, 0)
