"""Kernels of the closed-form evaluation: a segment's program on a grid (eval_grid, with
the blocked exponentials), a chunk of the event grid and its first upward crossing
(scan_chunk, first_crossing), the program's coefficients (bind_stacked) and the segment's
projection onto the modes (project_segment), one event function's root (column_root), the
solution at one instant (modal_point, point_values)."""
from __future__ import annotations

import cmath

import numpy as np

from ..events import newton_bisect_step, secant_start
from ..tolerances import EXPONENT_FLOOR
from .jit import compiled


@compiled
def floored(s):
    if s.real < EXPONENT_FLOOR:
        return complex(EXPONENT_FLOOR, s.imag)
    return s


@compiled
def _fill_powers(B, tau):
    """B[0:5, k] = tau_k^j / j! (the product's polynomial basis rows)."""
    for k in range(tau.size):
        t = tau[k]
        t2 = t * t / 2.0
        t3 = t2 * t / 3.0
        B[0, k] = 1.0
        B[1, k] = t
        B[2, k] = t2
        B[3, k] = t3
        B[4, k] = t3 * t / 4.0


@compiled
def _fill_exponentials(B, first, lam, nr, lr, lc, tau, n, offsets, block):
    """Rows first + i of B: Re e^{lam tau} of the live modes i (the first ``lr`` real and
    ``lc`` complex ones of lam, stored real first), then Im of the complex ones; on the
    uniform prefix tau[:n] block starts times ``offsets`` (e^{lam j h}, (m, block)), as
    modal._exp_rows."""
    K = tau.size
    n_blocks = (n + block - 1) // block
    for i in range(lr + lc):
        mode = i if i < lr else nr + (i - lr)
        lm = lam[mode]
        for b in range(n_blocks):
            start = cmath.exp(floored(lm * tau[b * block]))
            for j in range(block):
                k = b * block + j
                if k >= n:
                    break
                e = start * offsets[mode, j]
                B[first + i, k] = e.real
                if i >= lr:
                    B[first + lc + i, k] = e.imag
        for k in range(n, K):
            e = cmath.exp(floored(lm * tau[k]))
            B[first + i, k] = e.real
            if i >= lr:
                B[first + lc + i, k] = e.imag


@compiled
def _live_row(S, f, r, lr, lc, nr, m_all):
    """Row r of the exponential part of column f of S, for the live modes (as eval_grid
    orders them: Re of the lr real and lc complex ones, then Im of the complex ones)."""
    if r < lr:
        return S[5 + r, f]
    if r < lr + lc:
        return S[5 + nr + (r - lr), f]
    return S[5 + m_all + (r - lr - lc), f]


@compiled
def _padded(rows, K, width):
    """An array (rows, width) whose columns from K on are zeros (the product's padding: the
    fills write every row of the first K columns; zeroing those too cost a memset)."""
    out = np.empty((rows, width))
    for r in range(rows):
        for k in range(K, width):
            out[r, k] = 0.0
    return out


@compiled
def eval_grid(S, lam, nr, lr, lc, tau, n, offsets, block, shared):
    """modal.Program.__call__'s product: the stacked coefficients S (5 + m + nc, F) of the
    live modes (the first ``lr`` real and ``lc`` complex ones of lam, stored real first)
    times the rows [tau^j / j!; Re e^{lam tau}; Im e^{lam tau}] at times tau (K,): (F, K).
    On the uniform prefix tau[:n] the exponentials are block starts times ``offsets``
    (e^{lam j h}, (m, block)), as modal._exp_rows.

    ``shared`` (modal.ProgramTemplate.shared_columns, int (2, F); no columns: none): per
    column the first column whose exponential part is this one's times a real factor
    (its own index where it is the first; -1 where it has none, a polynomial), and that
    first column's row in the product of the distinct exponential parts. Many outputs
    are others times a constant (shaft torques and twists, brake and drum speeds, event
    functions of speeds): only the distinct exponential parts are multiplied out, and
    each column's polynomial part is its own. The factor is taken from S, at the first
    column's largest live coefficient (the segment's scale and signs are in S)."""
    K = tau.size
    F = S.shape[1]
    m_all = lam.size
    rows = 5 + lr + 2 * lc
    E = rows - 5
    # the product's columns padded to whole blocks (zeros; modal._PRODUCT_COLUMNS): a
    # sample's value must not depend on where its chunk ends
    width = -(-K // 16) * 16
    if shared.shape[1] == 0:
        B = _padded(rows, K, width)
        _fill_powers(B, tau)
        _fill_exponentials(B, 5, lam, nr, lr, lc, tau, n, offsets, block)
        Sub = np.empty((F, rows))
        for f in range(F):
            for j in range(5):
                Sub[f, j] = S[j, f]
            for r in range(E):
                Sub[f, 5 + r] = _live_row(S, f, r, lr, lc, nr, m_all)
        return (Sub @ B)[:, :K]
    powers = _padded(5, K, width)
    _fill_powers(powers, tau)
    expo = _padded(E, K, width)
    _fill_exponentials(expo, 0, lam, nr, lr, lc, tau, n, offsets, block)
    U = 0
    for f in range(F):
        U = max(U, shared[1, f] + 1)
    S_pow = np.empty((F, 5))
    S_exp = np.zeros((U, E))
    pivot = np.zeros(U, dtype=np.int64)  # each first column's largest live coefficient
    for f in range(F):
        for j in range(5):
            S_pow[f, j] = S[j, f]
        if shared[0, f] == f:
            u = shared[1, f]
            big = -1.0
            for r in range(E):
                v = _live_row(S, f, r, lr, lc, nr, m_all)
                S_exp[u, r] = v
                if abs(v) > big:
                    big, pivot[u] = abs(v), r
    out = S_pow @ powers
    if U == 0 or E == 0:
        return out[:, :K]
    X = S_exp @ expo
    for f in range(F):
        g = shared[0, f]
        if g < 0:
            continue
        u = shared[1, f]
        if g == f:
            for k in range(K):
                out[f, k] += X[u, k]
            continue
        ref = S_exp[u, pivot[u]]
        factor = _live_row(S, f, pivot[u], lr, lc, nr, m_all) / ref if ref != 0.0 else 0.0
        for k in range(K):
            out[f, k] += factor * X[u, k]
    return out[:, :K]


@compiled
def shared_columns(T, tol):
    """modal.ProgramTemplate.shared_columns of its modal coefficients T (M, F): int (2, F),
    per column the first column whose multiple by a real factor it is, to ``tol`` of each
    column's largest entry (its own index where it is the first, -1 where the column is
    zero: an output without exponentials), and that first column's row among the
    distinct ones (eval_grid's ``shared``); (2, 0) where every column is distinct."""
    M, F = T.shape
    out = np.full((2, F), -1, dtype=np.int64)
    lead = np.zeros(F, dtype=np.complex128)
    pivot = np.zeros(F, dtype=np.int64)
    for f in range(F):
        for r in range(M):
            if abs(T[r, f]) > abs(lead[f]):
                lead[f], pivot[f] = T[r, f], r
    distinct, shared = 0, False
    for f in range(F):
        if lead[f] == 0:
            shared = True
            continue
        for g in range(f):
            # (only against the first columns: no chains; a multiple has its largest
            # entry in the same row, but for ties)
            if out[0, g] != g or pivot[g] != pivot[f]:
                continue
            ratio = lead[f] / lead[g]
            if abs(ratio.imag) > tol * abs(ratio):
                continue
            same = True
            for r in range(M):
                if abs(T[r, f] / lead[f] - T[r, g] / lead[g]) > tol:
                    same = False
                    break
            if same:
                out[0, f], out[1, f] = g, out[1, g]
                shared = True
                break
        if out[0, f] < 0:
            out[0, f], out[1, f] = f, distinct
            distinct += 1
    if not shared:
        return np.zeros((2, 0), dtype=np.int64)
    return out


@compiled
def first_crossing(prev, G):
    """events.first_crossing of the rows [prev; G]: the first row i >= 1 where some column
    goes from <= 0 to > 0 (-1 if none) and which columns do there."""
    K, F = G.shape
    cols = np.zeros(F, dtype=np.bool_)
    for k in range(K):
        found = False
        for f in range(F):
            before = prev[f] if k == 0 else G[k - 1, f]
            if before <= 0.0 and G[k, f] > 0.0:
                cols[f] = True
                found = True
        if found:
            return k + 1, cols
    return -1, cols


@compiled
def scan_chunk(S, lam, nr, rates_r, rates_c, offsets, block, start, h, j_seg, t0, t_from,
               t_to, ev_lo, ev_hi, prev, shared):
    """One chunk of a segment's event grid, evaluated and scanned, as grid.EventGrid,
    modal.Program.__call__ (with step h) and first_crossing one after the other: the grid
    points start + h j strictly inside (t_from, t_to) and t_to, as clock times (K,) and as
    tau since the segment start t0; the stacked program S at those times, (F, K); the
    first row i >= 1 of [prev; event rows ev_lo:ev_hi] where an event function crosses
    zero upwards (-1 if none) and which ones do; and the grid index j of the first point.
    ``shared``: the template's columns that share their exponential parts (eval_grid)."""
    j0 = int(np.floor((t_from - start) / h + 1e-9)) + 1
    j1 = int(np.floor((t_to - start) / h + 1e-9))
    while j0 <= j1 and start + h * j0 <= t_from:
        j0 += 1
    while j1 >= j0 and start + h * j1 >= t_to:
        j1 -= 1
    n_in = max(j1 - j0 + 1, 0)
    K = n_in + 1
    grid = np.empty(K)
    tau = np.empty(K)
    c0 = (start + h * j_seg) - t0
    for i in range(n_in):
        j = j0 + i
        grid[i] = start + h * j
        tau[i] = h * float(j - j_seg) + c0
    grid[n_in] = t_to
    # (grid.end_tau: on the grid as the grid's other points)
    x = (t_to - start) / h
    j_end = np.round(x)
    tau[n_in] = (h * float(int(j_end) - j_seg) + c0) if abs(x - j_end) <= 1e-9 else t_to - t0
    # the evenly spaced prefix (modal._uniform_grid_prefix) and the live modes (Program._live)
    # (blocked from two points on: also where a chunk is cut short, so that a point's
    # value does not depend on the chunk's length; the last point is in the prefix only
    # a grid step h after the one before it: with two points, the only step is that one)
    n = 0
    if K >= 2:
        n = K if abs((tau[K - 1] - tau[K - 2]) - h) <= 1e-9 * h else K - 1
        if n < 2:
            n = 0
    lr, lc = rates_r.size, rates_c.size
    if tau[0] > 0.0:
        limit = 80.0 / tau[0]
        lr = 0
        while lr < rates_r.size and rates_r[lr] < limit:
            lr += 1
        lc = 0
        while lc < rates_c.size and rates_c[lc] < limit:
            lc += 1
    out = eval_grid(S, lam, nr, lr, lc, tau, n, offsets, block, shared)
    first, cols = first_crossing(prev, out[ev_lo:ev_hi].T) if ev_hi > ev_lo else (
        -1, np.zeros(0, dtype=np.bool_))
    return grid, tau, out, first, cols, j0


@compiled
def bind_stacked(A, poly, T, order, nr, c, p0, p1, inv, zero, z0, beta0, beta1, scale, extra):
    """modal.Program.__init__'s stacked coefficients (5 + m + nc, F) of one segment: the
    polynomial rows from the requests' rows A (3 F, M) and the per-mode columns (p0, p1,
    c / lam, c / lam^2; z0, beta0, beta1 at the zero modes) through poly (5, 3, 7), then
    Re / -Im of c_m T_mf (T: (m, F), the modes in template order), times ``scale`` (F,)
    plus ``extra`` (F, 3) on 1, tau, tau^2."""
    M = c.size
    F = A.shape[0] // 3
    m = order.size
    vec = np.zeros((M, 7), dtype=np.complex128)
    for i in range(M):
        ci = c[i] * inv[i]
        vec[i, 0], vec[i, 1], vec[i, 2], vec[i, 3] = p0[i], p1[i], ci, ci * inv[i]
        if zero[i]:
            vec[i, 4], vec[i, 5], vec[i, 6] = z0[i], beta0[i], beta1[i]
    U = np.dot(A, vec)  # (3 F, 7)
    S = np.zeros((5 + m + (m - nr), F))
    for j in range(5):
        for level in range(3):
            for col in range(7):
                w = poly[j, level, col]
                if w != 0.0:
                    for f in range(F):
                        S[j, f] += w * U[level * F + f, col].real
    for r in range(m):
        cr = c[order[r]]
        for f in range(F):
            cc = cr * T[r, f]
            S[5 + r, f] = cc.real
            if r >= nr:
                S[5 + m + r - nr, f] = -cc.imag
    for f in range(F):
        sc = scale[f]
        for r in range(S.shape[0]):
            S[r, f] *= sc
        S[0, f] += extra[f, 0]
        S[1, f] += extra[f, 1]
        S[2, f] += 2.0 * extra[f, 2]  # basis tau^2 / 2
    return S


@compiled
def project_segment(Vinv, inv, x0, b0, b1):
    """modal.Segment: the start state and the forcing b0 + b1 tau in modal coordinates
    (z = Vinv x) and the particular solution p0 + p1 tau: z0, beta0, beta1, p0, p1 and
    c = z0 - p0, (M,) each."""
    M, N = Vinv.shape
    z0 = np.zeros(M, dtype=np.complex128)
    beta0 = np.zeros(M, dtype=np.complex128)
    beta1 = np.zeros(M, dtype=np.complex128)
    for i in range(M):
        a, b, c = 0j, 0j, 0j
        for j in range(N):
            v = Vinv[i, j]
            a += v * x0[j]
            b += v * b0[j]
            c += v * b1[j]
        z0[i], beta0[i], beta1[i] = a, b, c
    p1 = -beta1 * inv  # (inv is 0 at the zero modes: p0, p1 vanish there)
    p0 = (p1 - beta0) * inv
    return z0, beta0, beta1, p0, p1, z0 - p0


@compiled
def _column_at(S, lam, nr, tau):
    """(value, time derivative) at tau of one stacked column S (5 + m + nc,)."""
    m = lam.size
    t2 = tau * tau / 2.0
    t3 = t2 * tau / 3.0
    value = S[0] + tau * S[1] + t2 * S[2] + t3 * S[3] + t3 * tau / 4.0 * S[4]
    slope = S[1] + tau * S[2] + t2 * S[3] + t3 * S[4]
    for i in range(m):
        e = cmath.exp(lam[i] * tau)
        le = lam[i] * e
        value += e.real * S[5 + i]
        slope += le.real * S[5 + i]
        if i >= nr:
            value += e.imag * S[5 + m + i - nr]
            slope += le.imag * S[5 + m + i - nr]
    return value, slope


_secant_start = compiled(secant_start)  # (events.py's, compiled: written once)
_newton_bisect_step = compiled(newton_bisect_step)


@compiled
def column_root(S, lam, nr, a, b, fa, fb, xtol):
    """events.locate_root of one stacked column S (the event function): Newton steps kept
    inside [a, b] with f(a) <= 0 < f(b), bisection where a step would leave it, the first
    guess the secant's root from the grid values fa, fb (events.secant_start and
    events.newton_bisect_step, compiled)."""
    if fa > 0:
        return a
    x = _secant_start(a, b, fa, fb)
    for _ in range(200):
        fx, dfx = _column_at(S, lam, nr, x)
        a, b, x, done = _newton_bisect_step(a, b, x, fx, dfx, xtol)
        if done:
            return x
    return 0.5 * (a + b)


@compiled
def modal_point(lam, c, p0, p1, inv, zero_index, z0, beta0, beta1, tau):
    """modal.Segment.modal_point(tau, 2): z(tau) and its first two time integrals, (3, M)."""
    M = lam.size
    out = np.empty((3, M), dtype=np.complex128)
    t2 = tau * tau / 2.0
    t3 = t2 * tau / 3.0
    for i in range(M):
        s = lam[i] * tau
        # expm1 of a complex s: e^a (cos b + i sin b) - 1 without cancellation
        a, bb = s.real, s.imag
        half = np.sin(0.5 * bb)
        em1 = complex(np.expm1(a) * np.cos(bb) - 2.0 * half * half, np.exp(a) * np.sin(bb))
        ii = inv[i]
        out[0, i] = (em1 + 1.0) * c[i] + p0[i] + p1[i] * tau
        out[1, i] = c[i] * em1 * ii + p0[i] * tau + p1[i] * t2
        out[2, i] = c[i] * (em1 - s) * (ii * ii) + p0[i] * t2 + p1[i] * t3
    powers = np.array([1.0, tau, t2, t3, t2 * t2 / 6.0])
    for i in zero_index:  # lam = 0 to round-off: a polynomial
        for k in range(3):
            out[k, i] = z0[i] * powers[k] + beta0[i] * powers[k + 1] + beta1[i] * powers[k + 2]
    return out


@compiled
def _real_product(W, z):
    out = np.empty(W.shape[0])
    for r in range(W.shape[0]):
        acc = 0.0
        for i in range(W.shape[1]):
            acc += W[r, i].real * z[i].real - W[r, i].imag * z[i].imag
        out[r] = acc
    return out


@compiled
def point_values(lam, c, p0, p1, inv, zero_index, z0, beta0, beta1, tau, W0, W1, W2):
    """segment.SegmentPlan.evaluate_point: Re(W0 z), Re(W1 int z), Re(W2 int int z) at
    tau (modal_point)."""
    z = modal_point(lam, c, p0, p1, inv, zero_index, z0, beta0, beta1, tau)
    return _real_product(W0, z[0]), _real_product(W1, z[1]), _real_product(W2, z[2])

