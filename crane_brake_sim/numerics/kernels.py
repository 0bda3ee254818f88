"""Compiled kernels (numba) of the segment loop's hottest numerics, where numba is installed.

A braking run is tens of segments of constant mode, and each segment made a few hundred
small numpy calls, so the run's time was mostly call overhead, not arithmetic. Each kernel
here does in one compiled call what was a dozen or more numpy calls: a segment's whole chunk
loop (scan_segment: each chunk of the event grid evaluated in closed form, its first
upward zero crossing and the crossing's roots, the grid quantities and the samples), a
segment's projection onto the modes and its program coefficients, a taut segment's end
(finish_segment: end state, values and slopes at its ends, its extrema), its telemetry
written into the run's arrays (telemetry_into), the outcome limits, and the grid extrema
and the refinement and settling of the extremum candidates of an advance_to
(refine_candidates). Each computes what the numpy code next to its caller computes, to
round-off (test/test_kernels.py runs every shipped scenario both ways).

numba is optional (``pip install numba``, the ``fast`` extra; rosdep has no key for it on
Ubuntu 24.04, Jazzy's platform): without it, or with CRANE_BRAKE_SIM_KERNELS=numpy in the
environment, ``ENABLED`` is False and the callers use their numpy code. Compiled code is
cached on disk (numba's cache=True, next to this file or in the user's cache directory),
so only the first process after an install compiles; :func:`warm_up` loads the kernels
before a time-critical first use (the simulator's constructor and the node's look-ahead
child call it).
"""
from __future__ import annotations

import cmath
import os
import warnings

import numpy as np

try:  # optional dependency
    if os.environ.get("CRANE_BRAKE_SIM_KERNELS", "").lower() == "numpy":
        raise ImportError("numpy path chosen by CRANE_BRAKE_SIM_KERNELS")
    import numba
except ImportError:  # pragma: no cover - depends on the installation
    numba = None

AVAILABLE = numba is not None
ENABLED = AVAILABLE  # the callers' switch (set_enabled: tests compare both paths)

from . import boundary
from .tolerances import EIGHT_EPS, EXPONENT_FLOOR


def set_enabled(on: bool) -> bool:
    """Use the kernels (True, where numba is installed) or the numpy code; returns the
    previous setting."""
    global ENABLED
    previous = ENABLED
    ENABLED = bool(on) and AVAILABLE
    return previous


def _jit(func):
    if numba is None:
        return func
    try:
        return numba.njit(cache=True, nogil=True, error_model="numpy")(func)
    except RuntimeError:  # no writable cache directory at all: compile in each process
        return numba.njit(nogil=True, error_model="numpy")(func)


@_jit
def _floored(s):
    if s.real < EXPONENT_FLOOR:
        return complex(EXPONENT_FLOOR, s.imag)
    return s


@_jit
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


@_jit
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
            start = cmath.exp(_floored(lm * tau[b * block]))
            for j in range(block):
                k = b * block + j
                if k >= n:
                    break
                e = start * offsets[mode, j]
                B[first + i, k] = e.real
                if i >= lr:
                    B[first + lc + i, k] = e.imag
        for k in range(n, K):
            e = cmath.exp(_floored(lm * tau[k]))
            B[first + i, k] = e.real
            if i >= lr:
                B[first + lc + i, k] = e.imag


@_jit
def _live_row(S, f, r, lr, lc, nr, m_all):
    """Row r of the exponential part of column f of S, for the live modes (as eval_grid
    orders them: Re of the lr real and lc complex ones, then Im of the complex ones)."""
    if r < lr:
        return S[5 + r, f]
    if r < lr + lc:
        return S[5 + nr + (r - lr), f]
    return S[5 + m_all + (r - lr - lc), f]


@_jit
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
        B = np.zeros((rows, width))
        _fill_powers(B, tau)
        _fill_exponentials(B, 5, lam, nr, lr, lc, tau, n, offsets, block)
        Sub = np.empty((F, rows))
        for f in range(F):
            for j in range(5):
                Sub[f, j] = S[j, f]
            for r in range(E):
                Sub[f, 5 + r] = _live_row(S, f, r, lr, lc, nr, m_all)
        return (Sub @ B)[:, :K]
    powers = np.zeros((5, width))
    _fill_powers(powers, tau)
    expo = np.zeros((E, width))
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


@_jit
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


@_jit
def scan_chunk(S, lam, nr, rates_r, rates_c, offsets, block, start, h, j_seg, t0, t_from,
               t_to, ev_lo, ev_hi, prev, shared):
    """One chunk of a segment's event grid, evaluated and scanned, as simulator._grid,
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
    # (simulator._end_tau: on the grid as the grid's other points)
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


@_jit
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


@_jit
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


@_jit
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


@_jit
def column_root(S, lam, nr, a, b, fa, fb, xtol):
    """events.locate_root of one stacked column S (the event function): Newton steps kept
    inside [a, b] with f(a) <= 0 < f(b), bisection where a step would leave it, the first
    guess the secant's root from the grid values fa, fb."""
    if fa > 0:
        return a
    x = 0.5 * (a + b)
    if fb > fa:
        x = a + (b - a) * (-fa / (fb - fa))
        if not (a < x < b):
            x = 0.5 * (a + b)
    for _ in range(200):
        fx, dfx = _column_at(S, lam, nr, x)
        if fx > 0:
            b = x
        else:
            a = x
        step = fx / dfx if dfx != 0.0 else np.inf
        if abs(step) <= xtol and a <= x - step <= b:
            return x - step
        x = x - step
        if not (a < x < b):
            x = 0.5 * (a + b)
        if b - a <= xtol:
            break
    return 0.5 * (a + b)


@_jit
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


@_jit
def _real_product(W, z):
    out = np.empty(W.shape[0])
    for r in range(W.shape[0]):
        acc = 0.0
        for i in range(W.shape[1]):
            acc += W[r, i].real * z[i].real - W[r, i].imag * z[i].imag
        out[r] = acc
    return out


@_jit
def point_values(lam, c, p0, p1, inv, zero_index, z0, beta0, beta1, tau, W0, W1, W2):
    """segment.SegmentPlan.evaluate_point: Re(W0 z), Re(W1 int z), Re(W2 int int z) at
    tau (modal_point)."""
    z = modal_point(lam, c, p0, p1, inv, zero_index, z0, beta0, beta1, tau)
    return _real_product(W0, z[0]), _real_product(W1, z[1]), _real_product(W2, z[2])


@_jit
def end_state(lam, c, p0, p1, inv, zero_index, z0, beta0, beta1, tau, W0, W1, W2, keep,
              x_start, i_int, theta5_0, drum_free, work0, terms):
    """segment.SegmentPlan.commit(evaluate_point(tau)) of a taut rope: the full state
    (the kept states from point_values, the drive's held integrator from x_start, the
    others 0), the drum angle and each brake's friction work at tau (``terms`` as in
    telemetry_into)."""
    xk, l1, l2 = point_values(lam, c, p0, p1, inv, zero_index, z0, beta0, beta1, tau, W0, W1,
                              W2)
    x = np.zeros(x_start.size)
    x[i_int] = x_start[i_int]
    for j in range(keep.size):
        x[keep[j]] = xk[j]
    theta5 = theta5_0 + l1[0] if drum_free else theta5_0
    work = work0.copy()
    for t in range(terms.shape[0]):
        ib, sgn, cap, sl = int(terms[t, 0]), terms[t, 1], terms[t, 2], terms[t, 3]
        th = l1[int(terms[t, 4])]
        wk = cap * th
        if sl != 0.0:
            wk = wk + sl * (tau * th - l2[int(terms[t, 5])])
        work[ib] += sgn * wk
    return x, theta5, work


@_jit
def finish_segment(lam, c, p0, p1, inv, zero_index, z0, beta0, beta1, tau, W0, W1, W2, keep,
                   x_start, i_int, theta5_0, drum_free, work0, terms, want_extrema, U, UA,
                   b0, b1, poly, first_power, s, cap0, slope, g_tau, g_Q, k_out, f_out):
    """A taut-rope segment's end in one call: end_state at tau (the end), then, where
    ``want_extrema``, end_values from the start state x_start and that end state, and
    segment_extrema of the grid values g_tau, g_Q with them into k_out, f_out. Returns
    the end state, drum angle and friction work, the quantities' slopes at both ends
    (2, Q) and segment_extrema's n (0 where not wanted)."""
    x, theta5, work = end_state(lam, c, p0, p1, inv, zero_index, z0, beta0, beta1, tau, W0,
                                W1, W2, keep, x_start, i_int, theta5_0, drum_free, work0,
                                terms)
    if not want_extrema:
        return x, theta5, work, np.zeros((2, U.shape[0])), 0
    X = np.empty((2, keep.size))
    for j in range(keep.size):
        X[0, j] = x_start[keep[j]]
        X[1, j] = x[keep[j]]
    q_ends, slopes = end_values(X, U, UA, b0, b1, tau, poly, first_power, s, cap0, slope)
    n = segment_extrema(g_tau, g_Q, q_ends, tau, k_out, f_out)
    return x, theta5, work, slopes, n


@_jit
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


@_jit
def settle_candidates(group, c, sg, tb, fb, margin, hopeful, t_ex, v_ex, t0, hi, lo):
    """simulator._refine_candidates' last step, segment by segment (``group``: each
    candidate's segment, in order): a hopeful candidate whose refined value (t_ex, v_ex)
    can still beat the largest (sg > 0) / smallest value known before its segment counts
    with the refined value, where that is not worse than the grid value; every other one
    with its grid value (tb, fb). Raises hi / lo in place; returns the instants (t0 + tau),
    columns and values, per segment the grid values first, then the refined ones."""
    n = c.size
    out_t = np.empty(n)
    out_c = np.empty(n, dtype=c.dtype)
    out_v = np.empty(n)
    live = np.zeros(n, dtype=np.bool_)
    w = 0
    a = 0
    while a < n:
        b = a
        while b < n and group[b] == group[a]:
            b += 1
        for i in range(a, b):
            best = hi[c[i]] if sg[i] > 0 else -lo[c[i]]
            live[i] = hopeful[i] and sg[i] * fb[i] + margin[i] >= best
            if not live[i]:
                out_t[w], out_c[w], out_v[w] = t0[i] + tb[i], c[i], fb[i]
                w += 1
        for i in range(a, b):
            if not live[i]:
                continue
            if sg[i] * v_ex[i] >= sg[i] * fb[i]:
                t, v = t0[i] + t_ex[i], v_ex[i]
            else:  # (the grid point, should the iteration fail)
                t, v = t0[i] + tb[i], fb[i]
            out_t[w], out_c[w], out_v[w] = t, c[i], v
            w += 1
            if sg[i] > 0:  # a column at most once per direction in a segment
                hi[c[i]] = max(hi[c[i]], v)
            else:
                lo[c[i]] = min(lo[c[i]], v)
        a = b
    return out_t, out_c, out_v


_warm = False


@_jit
def end_values(X, U, UA, b0, b1, tau_end, poly, first_power, s, cap0, slope):
    """segment.SegmentPlan.end_quantities and end_slopes in one call: the quantity columns
    at the segment's start and end (U x plus the polynomial parts; a slipping brake's
    friction power |cap(tau) w|, 0 where s = 0) and their time derivatives, (2, Q) each."""
    Q, N = U.shape
    value = np.empty((2, Q))
    rate = np.empty((2, Q))
    for e in range(2):
        tau = tau_end if e else 0.0
        for q in range(Q):
            v, r = 0.0, 0.0
            for i in range(N):
                v += X[e, i] * U[q, i]
                r += X[e, i] * UA[q, i] + (b0[i] + tau * b1[i]) * U[q, i]
            value[e, q] = v
            rate[e, q] = r + poly[q, 1]
        for ib in range(s.size):
            col = first_power + ib
            cap = cap0[ib] + slope[ib] * tau
            rate[e, col] = s[ib] * (slope[ib] * value[e, col] + cap * rate[e, col])
        for q in range(Q):
            value[e, q] += poly[q, 0] + tau * poly[q, 1]
        for ib in range(s.size):
            col = first_power + ib
            value[e, col] = abs((cap0[ib] + slope[ib] * tau) * value[e, col]) if s[ib] else 0.0
    return value, rate


@_jit
def _bracket_point(lam, coef, M, t, e, is_power, s, cap0, slope, D, out):
    """segment._Brackets.evaluate at one point t of one candidate, with e = e^{lam t}
    (M,): the value and its first D - 1 time derivatives into out (D,)."""
    t2 = t * (t / 2.0)
    t3 = t2 * (t / 3.0)
    basis = (1.0, t, t2, t3, t3 * (t / 4.0))
    for d in range(D):
        acc = 0.0
        for j in range(d, 5):
            acc += basis[j - d] * coef[j]
        for i in range(M):
            ed = e[i]
            for _ in range(d):
                ed = ed * lam[i]
            acc += ed.real * coef[5 + i] + ed.imag * coef[5 + M + i]
        out[d] = acc
    if is_power:  # a friction power p = s cap(t) w(t) from the brake's speed w
        cap = cap0 + slope * t
        w0, w1 = out[0], out[1] if D > 1 else 0.0
        w2 = out[2] if D > 2 else 0.0
        out[0] = s * cap * w0
        if D > 1:
            out[1] = s * (slope * w0 + cap * w1)
        if D > 2:
            out[2] = s * (2.0 * slope * w1 + cap * w2)


@_jit
def _refine_one(lam, coef, M, is_power, s, cap0, slope, lo, hi, ts, sg, points, vals, e, step_e,
                one):
    """segment.refine_extrema of one candidate (lam (M,), coef (5 + 2 M,): its rows, as
    segment._Brackets; vals, e, step_e, one: scratch): the value and two derivatives at
    ``points`` points across its bracket [lo, hi] (exponentials as e^{lam lo} times powers
    of e^{lam step}), one Newton step from the best point, the value there and at ``ts``;
    the best of the three (instant, value)."""
    spacing = (hi - lo) / (points - 1)
    for i in range(M):
        e[i] = cmath.exp(_floored(lo * lam[i]))
        step_e[i] = cmath.exp(_floored(spacing * lam[i]))
    best, j_best = -np.inf, 0
    for p in range(points):
        if p:
            for i in range(M):
                e[i] = e[i] * step_e[i]
        t = lo + spacing * p
        _bracket_point(lam, coef, M, t, e, is_power, s, cap0, slope, 3, vals[p])
        if vals[p, 0] * sg > best:
            best, j_best = vals[p, 0] * sg, p
    t_best, v_best = lo + spacing * j_best, vals[j_best, 0]
    g, h = sg * vals[j_best, 1], sg * vals[j_best, 2]
    step = -g / h if h < 0 else 0.0
    if not abs(step) <= spacing:
        step = 0.0
    t_new = min(max(t_best + step, lo), hi)
    for i in range(M):
        e[i] = cmath.exp(_floored(t_new * lam[i]))
    _bracket_point(lam, coef, M, t_new, e, is_power, s, cap0, slope, 1, one)
    v_at = one[0]
    for i in range(M):
        e[i] = cmath.exp(_floored(ts * lam[i]))
    _bracket_point(lam, coef, M, ts, e, is_power, s, cap0, slope, 1, one)
    v_start = one[0]
    if sg * v_at >= sg * v_best:
        t_best, v_best = t_new, v_at
    if sg * v_best >= sg * v_start:
        return t_best, v_best
    return ts, v_start


@_jit
def pack_brackets(S, lam, nr, n_out, lam_out, coef_out):
    """segment._Brackets' rows of one segment, for every quantity column: its eigenvalues
    into lam_out (M,) (zeros beyond its m modes) and into coef_out (Q, 5 + 2 M) each
    quantity column's coefficients of the program S (5 + m + nc, F; the quantity rows
    from n_out on) on [tau^j / j!; Re e^{lam tau} (M); Im e^{lam tau} (M)]."""
    m = lam.size
    M = lam_out.size
    for i in range(m):
        lam_out[i] = lam[i]
    for q in range(coef_out.shape[0]):
        f = n_out + q
        for j in range(5 + m):
            coef_out[q, j] = S[j, f]
        for j in range(m - nr):
            coef_out[q, 5 + M + nr + j] = S[5 + m + j, f]


@_jit
def refine_candidates(group, c, sg, ta, tb, tc, fa, fb, fc, margin, at_start, at_end, t0,
                      slopes, hi, lo, lam, coef, power, first_power, points):
    """simulator._refine_candidates in one call, from the candidates' segments' rows
    (pack_brackets: lam (S, M), coef (S, Q, 5 + 2 M)), their brakes' slip directions,
    capacities and slopes (power (S, 3, B)) and their quantities' slopes at both ends
    (slopes (S, 2, Q)): which candidates are hopeful (_hopeful_candidates), each one's
    start (the vertex of the parabola through its three grid points, or its bracket's
    middle), its refinement (_refine_one), and settle_candidates with the segments'
    starts t0 (S,). Returns the found (instants, columns, values); raises hi / lo."""
    n = c.size
    M = lam.shape[1]
    B = power.shape[2]
    hopeful = np.zeros(n, dtype=np.bool_)
    t_ex = np.zeros(n)
    v_ex = np.zeros(n)
    vals = np.empty((points, 3))  # (_refine_one's scratch)
    e = np.empty(M, dtype=np.complex128)
    step_e = np.empty(M, dtype=np.complex128)
    one = np.empty(1)
    for i in range(n):
        ci, g = c[i], group[i]
        best = hi[ci] if sg[i] > 0 else -lo[ci]
        live = sg[i] * fb[i] + margin[i] >= best
        if live and (at_start[i] or at_end[i]):  # an end: only if it moves into the segment
            live = (sg[i] * slopes[g, 0, ci] if at_start[i] else -sg[i] * slopes[g, 1, ci]) > 0
        hopeful[i] = live
        if not live:
            continue
        num = (tb[i] - ta[i]) ** 2 * (fb[i] - fc[i]) - (tb[i] - tc[i]) ** 2 * (fb[i] - fa[i])
        den = (tb[i] - ta[i]) * (fb[i] - fc[i]) - (tb[i] - tc[i]) * (fb[i] - fa[i])
        vertex = tb[i] - 0.5 * num / den if den != 0.0 else np.nan
        start = (vertex if np.isfinite(vertex) and ta[i] < vertex < tc[i]
                 else 0.5 * (ta[i] + tc[i]))
        k = ci - first_power
        is_power = 0 <= k < B
        s_, cap0, slope = ((power[g, 0, k], power[g, 1, k], power[g, 2, k]) if is_power
                           else (0.0, 0.0, 0.0))
        t_ex[i], v_ex[i] = _refine_one(lam[g], coef[g, ci], M, is_power, s_, cap0, slope,
                                       ta[i], tc[i], start, sg[i], points, vals, e, step_e,
                                       one)
    starts = np.empty(n)
    for i in range(n):
        starts[i] = t0[group[i]]
    return settle_candidates(group, c, sg, tb, fb, margin, hopeful, t_ex, v_ex, starts, hi, lo)


@_jit
def segment_extrema(g_tau, g_Q, q_ends, tau_end, k_out, f_out):
    """simulator._segment_extrema: each quantity column's first largest and first smallest
    value over a segment's start (q_ends[0] at tau 0), its event grid's points strictly
    inside (0, tau_end - 1e-15) (g_tau, g_Q, in order) and its end (q_ends[1] at tau_end),
    without joining them: the number n of those points; into k_out (2, C) the indices into
    that sequence, into f_out (6, 2, C) the values before / at / after and the three
    instants."""
    a = 0
    while a < g_tau.size and not g_tau[a] > 0.0:
        a += 1
    b = g_tau.size
    while b > a and not g_tau[b - 1] < tau_end - 1e-15:
        b -= 1
    n = b - a + 2
    C = q_ends.shape[1]
    # row by row (the grid's rows are contiguous): index and value of each column's first
    # largest / smallest so far; sequence index i is grid row a + i - 1 inside
    k = k_out
    k[:] = 0
    v_hi = q_ends[0].copy()
    v_lo = q_ends[0].copy()
    for r in range(a, b):
        i = r - a + 1
        for c in range(C):
            v = g_Q[r, c]
            if v > v_hi[c]:
                v_hi[c] = v
                k[0, c] = i
            if v < v_lo[c]:
                v_lo[c] = v
                k[1, c] = i
    for c in range(C):
        v = q_ends[1, c]
        if v > v_hi[c]:
            v_hi[c] = v
            k[0, c] = n - 1
        if v < v_lo[c]:
            v_lo[c] = v
            k[1, c] = n - 1
    fa, fv, fb, ta, tk, tb = f_out[0], f_out[1], f_out[2], f_out[3], f_out[4], f_out[5]
    for d in range(2):
        for c in range(C):
            i = k[d, c]
            for slot, j in ((0, max(i - 1, 0)), (1, i), (2, min(i + 1, n - 1))):
                if j == 0:
                    v, t = q_ends[0, c], 0.0
                elif j == n - 1:
                    v, t = q_ends[1, c], tau_end
                else:
                    v, t = g_Q[a + j - 1, c], g_tau[a + j - 1]
                if slot == 0:
                    fa[d, c], ta[d, c] = v, t
                elif slot == 1:
                    fv[d, c], tk[d, c] = v, t
                else:
                    fb[d, c], tb[d, c] = v, t
    return n


@_jit
def grid_extrema(k, f, n, t0, hi, lo):
    """simulator._grid_extrema over the segments' buffers (k (S, 2, C); f (S, 6, 2, C): the
    values before / at / after the grid extremum and the three instants; n (S,) their
    points; t0 (S,) their starts): a grid extremum that cannot hide a larger one between
    grid points (its margin, a grid step's change, does not reach the value known before
    its segment) is found as it is, the others are candidates. Raises hi / lo in place;
    returns the found (instants, columns, values) and the candidates' segment, column,
    direction, the three instants and values, margin, and whether at the start / end."""
    S, _, C = k.shape
    best_hi, best_lo = hi.copy(), -lo  # the largest / (minus) smallest grid value before
    total = S * 2 * C
    out_t, out_v = np.empty(total), np.empty(total)
    out_c = np.empty(total, dtype=np.intp)
    group, col = np.empty(total, dtype=np.intp), np.empty(total, dtype=np.intp)
    sign = np.empty(total)
    ta, tb, tc, fa, fb, fc, margin = (np.empty(total), np.empty(total), np.empty(total),
                                      np.empty(total), np.empty(total), np.empty(total),
                                      np.empty(total))
    at_start = np.empty(total, dtype=np.bool_)
    at_end = np.empty(total, dtype=np.bool_)
    w_found, w_cand = 0, 0
    for i in range(S):
        for d in range(2):
            sg = 1.0 if d == 0 else -1.0
            for c in range(C):
                a, v, b = f[i, 0, d, c], f[i, 1, d, c], f[i, 2, d, c]
                m = max(abs(b - v), abs(a - v))
                before = best_hi[c] if d == 0 else best_lo[c]
                if sg * v + m >= before and n[i] >= 2:
                    group[w_cand], col[w_cand], sign[w_cand] = i, c, sg
                    ta[w_cand], tb[w_cand], tc[w_cand] = f[i, 3, d, c], f[i, 4, d, c], f[i, 5, d, c]
                    fa[w_cand], fb[w_cand], fc[w_cand], margin[w_cand] = a, v, b, m
                    at_start[w_cand] = k[i, d, c] == 0
                    at_end[w_cand] = k[i, d, c] == n[i] - 1
                    w_cand += 1
                else:
                    out_t[w_found] = t0[i] + f[i, 4, d, c]
                    out_c[w_found], out_v[w_found] = c, v
                    w_found += 1
        for c in range(C):  # (the next segment compares with this one's grid values too)
            best_hi[c] = max(best_hi[c], f[i, 1, 0, c])
            best_lo[c] = max(best_lo[c], -f[i, 1, 1, c])
            hi[c] = max(hi[c], f[i, 1, 0, c])
            lo[c] = min(lo[c], f[i, 1, 1, c])
    w = w_cand
    return (out_t[:w_found], out_c[:w_found], out_v[:w_found], group[:w], col[:w], sign[:w],
            ta[:w], tb[:w], tc[:w], fa[:w], fb[:w], fc[:w], margin[:w], at_start[:w],
            at_end[:w])


@_jit
def quantities_into(Y, n_out, tau, out, first_power, s, cap0, slope):
    """segment.SegmentPlan.grid_quantities into ``out``: the quantity columns of the
    evaluated outputs Y (K, n_out + Q), a slipping brake's speed column made its friction
    power |cap(tau) w| (0 where s = 0)."""
    K, Q = out.shape
    for k in range(K):
        for q in range(Q):
            out[k, q] = Y[k, n_out + q]
        for ib in range(s.size):
            c = first_power + ib
            out[k, c] = abs((cap0[ib] + slope[ib] * tau[k]) * out[k, c]) if s[ib] else 0.0


@_jit
def _grown(a, need):
    """``a`` (n, ...) with room for at least ``need`` rows, the first ones kept."""
    if need <= a.shape[0]:
        return a
    shape = (max(need, 2 * a.shape[0]),) + a.shape[1:]
    b = np.empty(shape, dtype=a.dtype)
    b[:a.shape[0]] = a
    return b


@_jit
def scan_segment(S, lam, nr, rates_r, rates_c, offsets, block, start, h, j_seg, sub, t0,
                 t_seg, event_step, first_points, growth, max_points, ev_lo, ev_hi, R0, x0,
                 sign, P, xtol, simultaneous, sample_start, dt, next_sample, want_q, n_out, n_q,
                 first_power, s, cap0, slope, shared):
    """simulator.BrakingSimulator._scan_chunks' loop in one call: chunks of the
    segment's event grid from t0 (first_points grid steps, growing by ``growth`` up to
    ``max_points``) scanned (scan_chunk) until an event function (sign (R0 x) + P[:, 0]
    at t0 from the kept start state x0, non-positive: the mode is consistent there, as
    SegmentPlan.events_at(0)) crosses zero upwards or
    t_seg is reached; the crossing's root (column_root) of each function that crosses,
    the earliest and those within ``simultaneous`` of it; the samples on the way (sample
    k at sample_start + k dt, from ``next_sample`` on, grid point k sub: a strided slice
    of each chunk) and, where ``want_q``, the ``n_q`` quantity columns (the rows after the
    first n_out) on the grid points before the event (quantities_into).

    Returns (status, tau of the event, which event functions it is, the segment's end,
    the samples' clock times (n,) and their tau (n,), the samples of every output row
    (F, n), the next sample, the grid instants (g,) and their quantities (g, Q)); status 1:
    an event, 0: none,
    -1: a chunk's samples were not the expected grid points (the caller then runs its
    own loop, which handles that case)."""
    F = S.shape[1]
    n_ev = ev_hi - ev_lo
    # room for every grid point and sample up to t_seg (grown if round-off adds one; the
    # heap is kept in the process, crane_brake_sim/heap.py: no mapping per segment)
    room = int((t_seg - t0) / h) + 64
    g_tau = np.empty(room if want_q else 0)
    g_Q = np.empty((room if want_q else 0, n_q))
    n_g = 0
    room = max(int((t_seg - sample_start) / dt + 1e-9) - next_sample + 2, 1)
    s_tau = np.empty(room)
    s_time = np.empty(room)
    s_out = np.empty((F, room))
    n_s = 0
    hit = np.zeros(n_ev, dtype=np.bool_)
    t_cur, n_points, status, tau_e = t0, first_points, 0, 0.0
    prev = np.zeros(n_ev)
    if n_ev:
        r0 = np.dot(R0, x0)
        for i in range(n_ev):
            prev[i] = min(sign[i] * r0[i] + P[i, 0], 0.0)
    while t_cur < t_seg - (1e-12 + EIGHT_EPS * abs(t_seg)) and status == 0:
        t_chunk = min(t_seg, t_cur + n_points * event_step)
        n_points = min(growth * n_points, max_points)
        grid, tau, out, first, cols, j0 = scan_chunk(
            S, lam, nr, rates_r, rates_c, offsets, block, start, h, j_seg, t0, t_cur, t_chunk,
            ev_lo, ev_hi, prev, shared)
        K = tau.size
        if n_ev:
            if first >= 0:
                ta = t_cur - t0 if first == 1 else tau[first - 2]
                tb = tau[first - 1]
                roots = np.full(n_ev, np.inf)
                for col in range(n_ev):
                    if cols[col]:
                        before = prev[col] if first == 1 else out[ev_lo + col, first - 2]
                        roots[col] = column_root(S[:, ev_lo + col].copy(), lam, nr, ta, tb,
                                                 before, out[ev_lo + col, first - 1], xtol)
                tau_e = roots.min()
                for col in range(n_ev):
                    hit[col] = cols[col] and roots[col] - tau_e <= simultaneous
                t_chunk = t0 + tau_e
                status = 1
            for col in range(n_ev):
                prev[col] = out[ev_lo + col, K - 1]
        valid = K
        if status == 1:
            valid = 0
            while valid < K and tau[valid] < t_chunk - t0:
                valid += 1
        if want_q and valid:
            g_tau = _grown(g_tau, n_g + valid)
            g_Q = _grown(g_Q, n_g + valid)
            g_tau[n_g:n_g + valid] = tau[:valid]
            quantities_into(out[:n_out + n_q, :valid].T, n_out, tau[:valid],
                            g_Q[n_g:n_g + valid], first_power, s, cap0, slope)
            n_g += valid
        # (simulator._sample_times and the strided slice of _scan_chunks)
        k_last = int(np.floor((t_chunk - sample_start) / dt + 1e-9))
        if k_last >= next_sample:
            n = k_last - next_sample + 1
            p0 = next_sample * sub - j0
            stop = p0 + (n - 1) * sub + 1
            tol = 1e-12 + EIGHT_EPS * abs(t_chunk)  # (tolerances.time_tolerance)
            t_first = sample_start + float(next_sample) * dt
            t_last = sample_start + float(k_last) * dt
            if not (p0 >= 0 and stop <= K and abs(grid[p0] - t_first) < tol
                    and abs(grid[stop - 1] - t_last) < tol):
                status = -1
                break
            if n_s + n > s_tau.size:
                s_tau, s_time = _grown(s_tau, n_s + n), _grown(s_time, n_s + n)
                wider = np.empty((F, max(n_s + n, 2 * s_out.shape[1])))
                wider[:, :n_s] = s_out[:, :n_s]
                s_out = wider
            for i in range(n):
                s_tau[n_s + i] = tau[p0 + i * sub]
                s_time[n_s + i] = sample_start + float(next_sample + i) * dt
            for f in range(F):
                for i in range(n):
                    s_out[f, n_s + i] = out[f, p0 + i * sub]
            n_s += n
            next_sample = k_last + 1
        t_cur = t_chunk
    return (status, tau_e, hit, t_cur, s_time[:n_s], s_tau[:n_s], s_out[:, :n_s].copy(),
            next_sample, g_tau[:n_g], g_Q[:n_g])


@_jit
def within_limits(Q, S, shaft_limit, rope_limit, speed_limit):
    """simulator._judge_segment's common case: no |shaft torque| (columns :S) above
    shaft_limit, no rope force (column S) above rope_limit, no |drum speed| (column -2)
    above speed_limit on the grid values Q."""
    C = Q.shape[1]
    for k in range(Q.shape[0]):
        for j in range(S):
            if abs(Q[k, j]) > shaft_limit:
                return False
        if Q[k, S] > rope_limit or abs(Q[k, C - 2]) > speed_limit:
            return False
    return True


@_jit
def telemetry_into(times, tau, Yt, L1t, L2t, idx, fpar, work0, terms, cap0, slope, failed,
                   stuck, shaft_q, shaft_w, twist, codes, row0, kk, consts, brake_bodies, motor,
                   own, tel):
    """segment.SegmentPlan.telemetry, telemetry.TelemetryAssembly's raw_block and
    final_fields of a taut-rope block, sample by sample into the rows row0 on of the
    advance_to's arrays ``tel`` (a boundary.TelemetryArrays of telemetry.TelemetryBuffer's),
    from the evaluated outputs Yt (n_y, K) and the level-1 and level-2 rows L1t, L2t (each
    (., K)) at times (K,), tau since the segment's start.
    ``idx``: the output rows (q start / end, w start / end, vq, delta, N_d a, moment), the
    first quantity row, shafts S, brakes B, drum free, drum stuck, phase code; ``fpar``:
    theta5_0, the hook constant, r, i_g, the segment's t0, eta, the drum's slip direction;
    ``terms``: the friction work terms (brake, s, cap, slope, level-1 row, level-2 row or
    -1); ``codes``: the brake state codes open, slipping, stuck, failed; kk (S,) the
    shafts' k / i_g, consts (i_g, m_Q g, rpm per rad/s on the motor shaft, the run's rope
    length, r), the brakes' bodies, the motor's body, own (R,) each body's own-shaft
    factor."""
    K = times.size
    q0, w0, i_vq, i_delta, i_nda, i_moment = idx[0], idx[2], idx[4], idx[5], idx[6], idx[7]
    nq, nw = idx[1] - idx[0], idx[3] - idx[2]
    n_out, S, B, drum_free, drum_stuck, phase_code = idx[8], idx[9], idx[10], idx[11], \
        idx[12], idx[13]
    theta5_0, hook_const, r, ig, t0, eta, sd = fpar[0], fpar[1], fpar[2], fpar[3], fpar[4], \
        fpar[5], fpar[6]
    mqg, rpm, length = consts[1], consts[2], consts[3]
    theta = np.empty(nw)
    for k in range(K):
        i = row0 + k
        theta5 = theta5_0 + L1t[0, k] if drum_free else theta5_0
        T = Yt[n_out + S, k]
        tel.time_s[i] = times[k]
        tel.phase[i] = phase_code
        for j in range(kk.size):
            tel.shaft_torque_Nm[i, j] = Yt[q0 + j, k] * kk[j]
        # body angles: the drum angle and the twists (q_s = theta_s - theta_s+1)
        for b in range(nw):
            theta[b] = theta5
            for j in range(nq):
                tw = twist[j, b]
                if tw != 0.0:
                    theta[b] += Yt[q0 + j, k] * tw
        for b in range(B):
            body = brake_bodies[b]
            torque = Yt[n_out + S + 2 + b, k] * ig  # (drum axis)
            c = cap0[b] + slope[b] * (times[k] - t0)
            speed = Yt[w0 + body, k]
            tel.brake_torque_Nm[i, b] = torque / ig
            tel.brake_capacity_Nm[i, b] = c / ig
            tel.brake_angle_rad[i, b] = theta[body] * ig
            tel.brake_speed_rad_s[i, b] = speed * ig
            if failed[b]:
                tel.brake_state[i, b] = codes[3]
            elif stuck[b]:
                tel.brake_state[i, b] = codes[2]
            else:
                tel.brake_state[i, b] = codes[1] if c > 0.0 else codes[0]
            tel.friction_power_W[i, b] = abs(torque * speed)
            tel.friction_work_J[i, b] = work0[b]
        for t in range(terms.shape[0]):
            ib, sgn, cap, sl = int(terms[t, 0]), terms[t, 1], terms[t, 2], terms[t, 3]
            th = L1t[int(terms[t, 4]), k]
            wk = cap * th
            if sl != 0.0:
                wk = wk + sl * (tau[k] * th - L2t[int(terms[t, 5]), k])
            tel.friction_work_J[i, ib] += sgn * wk
        if drum_stuck:  # held by the resistance: the shafts' torque on J5 less the rope's
            shaft = 0.0
            for j in range(nq):
                shaft += Yt[q0 + j, k] * shaft_q[j]
            for j in range(nw):
                shaft += Yt[w0 + j, k] * shaft_w[j]
            tel.resistance_torque_Nm[i] = -(shaft - r * T)
        else:
            tel.resistance_torque_Nm[i] = -sd * (1.0 - eta) * r * T
        tel.rope_force_N[i] = T
        tel.relative_rope_force[i] = T / mqg
        tel.girder_moment_Nm[i] = Yt[i_moment, k]
        tel.motor_speed_rpm[i] = Yt[w0 + motor, k] * rpm
        tel.hook_position_m[i] = Yt[i_nda, k] + r * theta5 - Yt[i_delta, k] + hook_const
        tel.hook_velocity_m_s[i] = Yt[i_vq, k]
        tel.rope_length_m[i] = length - r * theta5
        for b in range(own.size):
            tel.body_angle_rad[i, b] = theta[b] * own[b]
            tel.body_speed_rad_s[i, b] = Yt[w0 + b, k] * own[b]


# the friction-state changes resolve_friction reports (simulator._resolve_modes records them)
SLIP, STICK, REVERSE = 1, 2, 3


@_jit
def resolve_friction(state, x, rows, resist_row, caps, is_brake, wi, zero, out):
    """simulator.BrakingSimulator._resolve_modes' loop over the friction elements j (their
    states, +1 / -1 slipping or 0 stuck, and the model state x changed in place): each
    one's holding torque rows[j] x against its capacity, caps[j] for a brake, the
    resistance's resist_row x for the drum; ``zero``: those whose speed has just reached
    zero (cleared as they are decided); wi: their speed's index in x. Up to four passes,
    until nothing changes. The changes to record, in order, into out (rows: SLIP / STICK /
    REVERSE, element, torque, capacity); returns their number."""
    n = state.size
    w = 0
    for _ in range(4):
        changed = False
        for j in range(n):
            s = state[j]
            speed = x[wi[j]]
            tq = np.dot(rows[j], x)
            cap = caps[j] if is_brake[j] else np.dot(resist_row, x)
            kind = 0
            if s == 0:
                if abs(tq) > cap:
                    state[j] = 1 if tq > 0 else -1
                    kind = SLIP
            elif zero[j]:
                if abs(tq) <= cap and (cap > 0.0 or tq == 0.0):
                    state[j] = 0
                    x[wi[j]] = 0.0
                    kind = STICK
                else:
                    new = 1 if tq > cap else -1
                    if new != s:
                        kind = REVERSE
                    state[j] = new
                zero[j] = False
            elif speed != 0.0 and (1 if speed > 0 else -1) != s:
                state[j] = 1 if speed > 0 else -1  # a direction change not seen as an event
                changed = True
            if kind:
                out[w, 0], out[w, 1], out[w, 2], out[w, 3] = kind, j, tq, cap
                w += 1
                changed = True
        if not changed:
            break
    return w


@_jit
def run_segment(mode, crane, seg, tel, k_out, f_out):  # (boundary.py's structures)
    """A taut-rope segment in one call, where the simulator's kernels are on, no state is
    logged and no watched rope length lies in the rope's band (simulator.BrakingSimulator.
    _run_fused): the segment's forcing and start state in modal coordinates
    (project_segment), its program (bind_stacked, with the brakes' polynomial parts and
    the event functions' signs and polynomials), its chunk loop (scan_segment), the
    outcome limits on its grid (within_limits, where ``judge``), its samples into the
    advance_to's Telemetry arrays ``tel`` from row ``row0`` (telemetry_into, where they
    fit) and its end (finish_segment, the extrema into k_out, f_out where ``want``).

    ``mode``: the mode's boundary.ModeArrays; ``crane``: the simulator's boundary.
    RunConstants; ``seg``: the segment's boundary.SegmentInputs; ``tel``: the boundary.
    TelemetryArrays (all packed in boundary.py). Returns (status as scan_segment's, tau of the event, which event
    functions, the segment's end, the next sample, whether the samples are written,
    whether the grid is within the limits, the samples' times, tau and outputs, the grid
    instants and quantities, the end state, drum angle and friction work, the quantities'
    slopes at both ends, the number of extremum points, the modal coefficients (6, M):
    z0, beta0, beta1, p0, p1, c, and the program's stacked coefficients); on status -1
    only the last two and the samples' arguments mean anything (the caller's loop goes on
    from there)."""
    next_sample = seg.next_sample  # (the fields by name: boundary.py's structures)
    B = seg.state.size
    Q = mode.U.shape[0]
    # the brakes' columns (SegmentPlan.power_brakes, _brake_columns, _quantity_poly)
    s, c0, c1 = np.zeros(B), np.zeros(B), np.zeros(B)
    bc0, bc1, stuck = np.zeros(B), np.zeros(B), np.zeros(B, dtype=np.bool_)
    qpoly = np.zeros((Q, 3))
    for ib in range(B):
        if not seg.failed[ib]:
            bc0[ib], bc1[ib] = seg.cap[ib], seg.cap_slope[ib]
            stuck[ib] = seg.state[ib] == 0.0
        if seg.failed[ib] or seg.state[ib] == 0.0:
            continue
        s[ib], c0[ib], c1[ib] = seg.state[ib], seg.cap[ib], seg.cap_slope[ib]
        qpoly[crane.n_shafts + 2 + ib, 0] = -seg.state[ib] * seg.cap[ib] / crane.ig
        qpoly[crane.n_shafts + 2 + ib, 1] = -seg.state[ib] * seg.cap_slope[ib] / crane.ig
    terms = np.empty((mode.work_rows.shape[0], 6))  # (SegmentPlan.work_array)
    for t in range(mode.work_rows.shape[0]):
        ib = mode.work_rows[t, 0]
        terms[t, 0], terms[t, 1], terms[t, 2] = float(ib), seg.state[ib], seg.cap[ib]
        terms[t, 3], terms[t, 4] = seg.cap_slope[ib], mode.work_rows[t, 1]
        terms[t, 5] = mode.work_rows[t, 2]
    # the program (SegmentPlan._program)
    F = mode.A.shape[0] // 3
    scale = np.ones(F)
    extra = np.zeros((F, 3))
    for q in range(Q):
        for j in range(3):
            extra[mode.n_out + q, j] = qpoly[q, j]
    for e in range(mode.ev_hi - mode.ev_lo):
        scale[mode.ev_lo + e] = seg.sign[e]
        for j in range(3):
            extra[mode.ev_lo + e, j] = seg.P[e, j]
    x0k = np.empty(mode.keep.size)
    for j in range(mode.keep.size):
        x0k[j] = seg.x0[mode.keep[j]]
    z0, beta0, beta1, p0, p1, c = project_segment(mode.Vinv, mode.inv, x0k, seg.b0, seg.b1)
    coef = np.empty((6, z0.size), dtype=np.complex128)
    coef[0], coef[1], coef[2], coef[3], coef[4], coef[5] = z0, beta0, beta1, p0, p1, c
    S = bind_stacked(mode.A, crane.poly5, mode.Tm, mode.order, mode.nr, c, p0, p1, mode.inv,
                     mode.zero, z0, beta0, beta1, scale, extra)
    (status, tau_e, hit, t_new, times, s_tau, s_out, next_sample, g_tau, g_Q) = scan_segment(
        S, mode.lam, mode.nr, mode.rates_r, mode.rates_c, seg.offsets, crane.block,
        crane.start, crane.h, seg.j_seg, crane.sub, seg.t0, seg.t_seg, crane.event_step,
        crane.first_points, crane.growth, crane.max_points, mode.ev_lo, mode.ev_hi, mode.R0,
        x0k, seg.sign, seg.P, crane.xtol, crane.simultaneous, crane.sample_start, crane.dt,
        next_sample, seg.want, mode.n_out, Q, crane.first_power, s, c0, c1, mode.shared)
    if status < 0:
        return (status, tau_e, hit, t_new, next_sample, False, True, times, s_tau, s_out, g_tau,
                g_Q, seg.x0.copy(), seg.theta5_0, seg.work0.copy(), np.zeros((2, Q)), 0, coef, S)
    within = True
    if seg.judge and g_tau.size:
        within = within_limits(g_Q, crane.n_shafts, crane.shaft_limit, crane.rope_limit,
                               crane.speed_limit)
    K = times.size
    written = K == 0
    if K and seg.row0 + K <= tel.time_s.size:
        idx = np.empty(14, dtype=np.int64)
        for j in range(8):
            idx[j] = crane.tel_idx[j]
        idx[8], idx[9], idx[10] = mode.n_out, crane.n_shafts, B
        idx[11], idx[12], idx[13] = mode.drum_free, seg.drum_state == 0.0, seg.phase_code
        fpar = np.array([seg.theta5_0, seg.hook_const, crane.r, crane.ig, seg.t0, crane.eta,
                         seg.drum_state])
        telemetry_into(times, s_tau, s_out[:mode.ev_lo], s_out[mode.ev_hi:mode.o_l2],
                       s_out[mode.o_l2:mode.o_end], idx, fpar, seg.work0, terms, bc0, bc1,
                       seg.failed, stuck, crane.shaft_q, crane.shaft_w, crane.twist,
                       crane.codes, seg.row0, crane.kk, crane.consts, crane.brake_bodies,
                       crane.motor, crane.own, tel)
        written = True
    x, theta5, work, slopes, n = finish_segment(
        mode.lam_sys, c, p0, p1, mode.inv, mode.zero_index, z0, beta0, beta1, t_new - seg.t0,
        mode.W_state, mode.W_l1, mode.W_l2, mode.keep, seg.x0, crane.i_int, seg.theta5_0,
        mode.drum_free, seg.work0, terms, seg.want, mode.U, mode.UA, seg.b0, seg.b1, qpoly,
        crane.first_power, s, c0, c1, g_tau, g_Q, k_out, f_out)
    return (status, tau_e, hit, t_new, next_sample, written, within, times, s_tau, s_out,
            g_tau, g_Q, x, theta5, work, slopes, n, coef, S)


def warm_up() -> None:
    """Compile (or load from the cache) every kernel now, on small inputs of the types the
    model passes, so that the first braking segment does not wait for it: about 0.3 s from
    the cache, several seconds the first time after an install. Once per process."""
    global _warm
    if not ENABLED or _warm:
        return
    _warm = True
    try:
        _compile_all()
    except Exception as exc:  # noqa: BLE001 - a numba that cannot compile them: numpy code
        set_enabled(False)
        warnings.warn(f"crane_brake_sim: the compiled kernels are not available ({exc!r}); "
                      "the model runs its numpy code", RuntimeWarning, stacklevel=2)


def _compile_all() -> None:
    lam = np.array([-1.0 + 0.0j, -2.0 + 3.0j])
    S = np.ones((5 + 2 + 1, 2))
    tau = np.linspace(0.0, 1e-3, 4)
    offsets = np.ones((2, 64), dtype=np.complex128)
    no_sharing = shared_columns(np.ones((2, 2), dtype=np.complex128), 1e-12)[:, :0].copy()
    sharing = shared_columns(np.ones((2, 2), dtype=np.complex128), 1e-12)
    for shared in (no_sharing, sharing):
        eval_grid(S, lam, 1, 1, 1, tau, 0, offsets, 64, shared)
    column_root(np.ascontiguousarray(S[:, 0]), lam, 1, 0.0, 1e-3, -1.0, 1.0, 1e-12)
    z = np.zeros(2, dtype=np.complex128)
    modal_point(lam, z, z, z, z, np.zeros(1, dtype=np.intp), z, z, z, 1e-3)
    project_segment(np.ones((2, 3), dtype=np.complex128), z, np.ones(3), np.ones(3), np.ones(3))
    W = np.ones((3, 2), dtype=np.complex128)
    point_values(lam, z, z, z, z, np.zeros(1, dtype=np.intp), z, z, z, 1e-3, W, W, W[:0])
    end_state(lam, z, z, z, z, np.zeros(1, dtype=np.intp), z, z, z, 1e-3, W, W, W[:0],
              np.arange(3), np.ones(4), 3, 0.0, True, np.ones(2),
              np.array([[0, 1.0, 1.0, 0.0, 0, -1]]))
    first_crossing(np.zeros(2), np.ones((3, 2)))
    scan_segment(np.ones((8, 2)), lam, 1, np.ones(1), np.ones(1), offsets, 64, 0.0, 2e-4, 1, 1,
                 0.0, 1e-3, 2e-4, 128, 4, 4000, 1, 2, np.ones((1, 3)), np.ones(3), np.ones(1),
                 np.zeros((1, 3)), 1e-12, 1e-10, 0.0, 2e-4, 0, True, 0, 1, 0, np.ones(1),
                 np.ones(1), np.ones(1), no_sharing)
    for want in (False, True):
        finish_segment(lam, z, z, z, z, np.zeros(1, dtype=np.intp), z, z, z, 1e-3, W, W, W[:0],
                       np.arange(3), np.ones(4), 3, 0.0, True, np.ones(2),
                       np.array([[0, 1.0, 1.0, 0.0, 0, -1]]), want, np.ones((3, 3)),
                       np.ones((3, 3)), np.ones(3), np.ones(3), np.ones((3, 3)), 1, np.ones(1),
                       np.ones(1), np.ones(1), tau, np.ones((4, 3)),
                       np.zeros((2, 3), dtype=np.intp), np.zeros((6, 2, 3)))
    scan_chunk(S, lam, 1, np.ones(1), np.ones(1), offsets, 64, 0.0, 2e-4, 1, 0.0, 0.0, 1e-3,
               0, 1, np.zeros(1), no_sharing)
    A = np.ones((6, 2), dtype=np.complex128)
    bind_stacked(A, np.ones((5, 3, 7)), np.ones((2, 2), dtype=np.complex128),
                 np.arange(2), 1, z, z, z, z, np.zeros(2, dtype=np.bool_), z, z, z,
                 np.ones(2), np.zeros((2, 3)))
    kb, fb_ = np.zeros((3, 2, 2), dtype=np.intp), np.zeros((3, 6, 2, 2))
    segment_extrema(tau, np.ones((4, 2)), np.ones((2, 2)), 1e-3, kb[0], fb_[0])
    grid_extrema(kb, fb_, np.full(3, 4, dtype=np.intp), np.zeros(3), np.zeros(2), np.zeros(2))
    ones, cols = np.ones(2), np.zeros(2, dtype=np.intp)
    within_limits(np.ones((3, 4)), 1, 1.0, 1.0, 1.0)
    lam_rows, coef_rows = np.zeros((3, 2), dtype=np.complex128), np.zeros((3, 2, 9))
    pack_brackets(S, lam, 1, 0, lam_rows[0], coef_rows[0])
    flags = np.array([False, True])
    refine_candidates(cols, cols, ones, ones * 0.0, ones * 0.5, ones, ones, ones, ones, ones,
                      flags, flags, np.zeros(3), np.ones((3, 2, 2)), ones.copy(), ones.copy(),
                      lam_rows, coef_rows, np.ones((3, 3, 1)), 1, 17)
    # (the evaluation's outputs come as views of its (F, K) product: strided, or a
    # transpose where K fills whole column blocks; and C-contiguous)
    for Y in (np.ones((6, 16))[:, :3].T, np.ones((6, 3)).T, np.ones((3, 6))):
        quantities_into(Y, 1, tau[:3], np.ones((3, 5)), 1, ones, ones, ones)
    K, f1, f2, i1, i2 = 4, np.zeros(4), np.zeros((4, 2)), np.zeros(4, np.int8), np.zeros((4, 2),
                                                                                  np.int8)
    tel = boundary.TelemetryArrays(
        time_s=f1, phase=i1, shaft_torque_Nm=np.zeros((K, 1)), brake_torque_Nm=f2,
        brake_capacity_Nm=f2, brake_angle_rad=f2, brake_speed_rad_s=f2, brake_state=i2,
        friction_power_W=f2, friction_work_J=f2, rope_force_N=f1, relative_rope_force=f1,
        girder_moment_Nm=f1, motor_speed_rpm=f1, hook_position_m=f1, hook_velocity_m_s=f1,
        rope_length_m=f1, resistance_torque_Nm=f1, body_angle_rad=f2, body_speed_rad_s=f2)
    telemetry_into(tau, tau, np.ones((12, 4)), np.ones((1, 4)), np.ones((1, 4)),
                   np.array([0, 1, 1, 3, 3, 4, 5, 6, 7, 1, 2, 1, 0, 1]), np.ones(7), ones,
                   np.array([[0, 1.0, 1.0, 0.0, 0, -1]]), ones, ones,
                   np.zeros(2, dtype=np.bool_), np.zeros(2, dtype=np.bool_), np.ones(1),
                   ones, np.ones((1, 2)), np.arange(4, dtype=np.int8), 0, np.ones(1),
                   np.ones(5), np.zeros(2, dtype=np.intp), 0, ones, tel)
    end_values(np.ones((2, 2)), np.ones((3, 2)), np.ones((3, 2)), ones, ones, 1e-3,
               np.ones((3, 3)), 1, ones, ones, ones)
    settle_candidates(cols, cols, ones, ones, ones, ones, np.ones(2, dtype=np.bool_), ones,
                      ones, ones, ones.copy(), ones.copy())
    # run_segment: compiled (or loaded) for the types of its arguments, not run (its
    # inputs must fit together: a whole mode's)
    c2, c1, f2 = np.ones((2, 2), np.complex128), np.ones(2, np.complex128), np.ones((2, 2))
    idx = np.zeros(2, dtype=np.intp)
    flags = np.zeros(2, np.bool_)
    resolve_friction(np.zeros(2, np.int64), np.zeros(3), np.ones((2, 3)), np.ones(3), ones,
                     flags, idx, flags.copy(), np.zeros((8, 4)))
    mode = boundary.ModeArrays(
        Vinv=c2, inv=c1, zero=np.zeros(2, np.bool_), zero_index=idx, lam_sys=c1, A=c2, Tm=c2,
        order=idx, nr=1, lam=c1, rates_r=ones, rates_c=ones, ev_lo=1, ev_hi=2, R0=f2, n_out=1,
        W_state=c2, W_l1=c2, W_l2=c2, keep=idx, U=f2, UA=f2,
        work_rows=np.zeros((1, 3), np.int64), drum_free=True, o_l2=3, o_end=4, shared=sharing)
    crane = boundary.RunConstants(
        poly5=np.ones((5, 3, 7)), block=64, start=0.0, h=2e-4, sub=1, event_step=2e-4,
        first_points=128, growth=4, max_points=4000, xtol=1e-12, simultaneous=1e-10,
        sample_start=0.0, dt=2e-4, i_int=1, first_power=1, n_shafts=1, ig=1.0,
        tel_idx=np.zeros(8, np.int64), r=1.0, eta=1.0, shaft_q=ones, shaft_w=ones, twist=f2,
        codes=np.arange(4, dtype=np.int8), kk=ones, consts=np.ones(5), brake_bodies=idx,
        motor=0, own=ones, shaft_limit=1.0, rope_limit=1.0, speed_limit=1.0)
    seg = boundary.SegmentInputs(
        t0=0.0, t_seg=1e-3, j_seg=1, next_sample=0, want=True, judge=True, x0=ones, b0=ones,
        b1=ones, sign=ones, P=np.zeros((1, 3)), theta5_0=0.0, work0=ones, state=ones, cap=ones,
        cap_slope=ones, hook_const=0.0, phase_code=1, drum_state=1.0, offsets=c2, row0=0,
        failed=np.zeros(2, np.bool_))
    run_segment.compile(tuple(numba.typeof(a) for a in (mode, crane, seg, tel, kb[0], fb_[0])))
