"""Kernels of the exact extrema: the quantity columns on a grid (quantities_into) and at a
segment's ends (end_values), a segment's grid extrema (segment_extrema), those of an
advance_to's segments against the values known before them (grid_extrema), and the
refinement and settling of the candidates (refine_candidates, pack_brackets,
settle_candidates)."""
from __future__ import annotations

import cmath

import numpy as np

from .evaluation import floored
from .jit import compiled


@compiled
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


@compiled
def settle_candidates(group, c, sg, tb, fb, margin, hopeful, t_ex, v_ex, t0, hi, lo):
    """ExtremaTracker.refine_candidates' last step, segment by segment (``group``: each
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


@compiled
def _bracket_point(lam, coef, M, t, e, is_power, s, cap0, slope, D, out):
    """One candidate's quantity (its rows ``coef`` on [tau^j / j!; Re e^{lam tau}; Im
    e^{lam tau}], pack_brackets) at one point t, with e = e^{lam t} (M,): the value and its
    first D - 1 time derivatives (the basis shifts down, e^{lam tau} gains a lam) into
    out (D,); a friction power p = s cap(t) w(t) from the brake's speed w."""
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


@compiled
def _refine_one(lam, coef, M, is_power, s, cap0, slope, lo, hi, ts, sg, points, vals, e, step_e,
                one):
    """The extremum of one candidate in its bracket (lam (M,), coef (5 + 2 M,): its rows,
    pack_brackets; vals, e, step_e, one: scratch): the value and two derivatives at
    ``points`` points across its bracket [lo, hi] (exponentials as e^{lam lo} times powers
    of e^{lam step}), one Newton step from the best point, the value there and at ``ts``;
    the best of the three (instant, value)."""
    spacing = (hi - lo) / (points - 1)
    for i in range(M):
        e[i] = cmath.exp(floored(lo * lam[i]))
        step_e[i] = cmath.exp(floored(spacing * lam[i]))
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
        e[i] = cmath.exp(floored(t_new * lam[i]))
    _bracket_point(lam, coef, M, t_new, e, is_power, s, cap0, slope, 1, one)
    v_at = one[0]
    for i in range(M):
        e[i] = cmath.exp(floored(ts * lam[i]))
    _bracket_point(lam, coef, M, ts, e, is_power, s, cap0, slope, 1, one)
    v_start = one[0]
    if sg * v_at >= sg * v_best:
        t_best, v_best = t_new, v_at
    if sg * v_best >= sg * v_start:
        return t_best, v_best
    return ts, v_start


@compiled
def pack_brackets(S, lam, nr, n_out, lam_out, coef_out):
    """The candidates' rows of one segment, for every quantity column: its eigenvalues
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


@compiled
def refine_candidates(group, c, sg, ta, tb, tc, fa, fb, fc, margin, at_start, at_end, t0,
                      slopes, hi, lo, lam, coef, power, first_power, points):
    """ExtremaTracker.refine_candidates in one call, from the candidates' segments' rows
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


@compiled
def segment_extrema(g_tau, g_Q, q_ends, tau_end, k_out, f_out):
    """ExtremaTracker.segment_extrema: each quantity column's first largest and first smallest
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


@compiled
def grid_extrema(k, f, n, t0, hi, lo):
    """ExtremaTracker.grid_extrema over the segments' buffers (k (S, 2, C); f (S, 6, 2, C): the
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


@compiled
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

