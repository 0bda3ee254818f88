"""Kernels of one segment: its chunk loop (scan_segment), its end (end_state,
finish_segment), the outcome limits on its grid (within_limits), its samples into the
Telemetry arrays (telemetry_into), the friction states at an event (resolve_friction), and
a taut-rope segment in one call (run_segment, with boundary.py's structures)."""
from __future__ import annotations

import numpy as np

from ..tolerances import EIGHT_EPS
from .evaluation import bind_stacked, column_root, point_values, project_segment, scan_chunk
from .extrema import end_values, quantities_into, segment_extrema
from .constants import REVERSE, SLIP, STICK
from .jit import compiled
from .telemetry import resistance_into, samples_into


@compiled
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
    work = np.empty((1, work0.size))
    friction_work_into(work, 0, l1.reshape((l1.size, 1)), l2.reshape((l2.size, 1)),
                       np.full(1, tau), work0, terms)
    return x, theta5, work[0]


@compiled
def friction_work_into(work, row0, L1, L2, tau, work0, terms):
    """The brakes' cumulative friction work at the K times tau (since the segment's start)
    into rows row0 on of ``work`` (., B): work0 plus each slipping brake's
    int (cap + slope t) omega dt = (cap + slope tau) Theta - slope int Theta, with Theta the
    brake's angle (level-1 value L1[row, k]) and int Theta its level-2 value L2[row, k];
    ``terms`` (brake, s, cap, slope, level-1 row, level-2 row or -1) a row each
    (work_terms). The one friction-work integral: end_state, telemetry_into and
    friction_works use it."""
    for k in range(tau.size):
        i = row0 + k
        for b in range(work0.size):
            work[i, b] = work0[b]
        for t in range(terms.shape[0]):
            ib, sgn, cap, sl = int(terms[t, 0]), terms[t, 1], terms[t, 2], terms[t, 3]
            th = L1[int(terms[t, 4]), k]
            wk = cap * th
            if sl != 0.0:
                wk = wk + sl * (tau[k] * th - L2[int(terms[t, 5]), k])
            work[i, ib] += sgn * wk


@compiled
def friction_works(L1t, L2t, tau, work0, terms):
    """friction_work_into of the K times tau from work0, the level-1 and level-2 values L1t,
    L2t (each (., K)): the brakes' cumulative friction work (K, B)."""
    out = np.empty((tau.size, work0.size))
    friction_work_into(out, 0, L1t, L2t, tau, work0, terms)
    return out


@compiled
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


@compiled
def _grown(a, need):
    """``a`` (n, ...) with room for at least ``need`` rows, the first ones kept."""
    if need <= a.shape[0]:
        return a
    shape = (max(need, 2 * a.shape[0]),) + a.shape[1:]
    b = np.empty(shape, dtype=a.dtype)
    b[:a.shape[0]] = a
    return b


@compiled
def _chunk_event(S, lam, nr, tau, out, first, cols, prev, tau_cur, ev_lo, xtol, simultaneous,
                 hit):
    """The event in a chunk whose grid row ``first`` has the first upward zero crossing of
    the event functions ``cols`` (rows ev_lo + col of ``out``; ``prev``: their values at
    the chunk's start tau_cur): each crossing's root (column_root), the earliest returned,
    ``hit`` set for those within ``simultaneous`` of it."""
    n_ev = hit.size
    ta = tau_cur if first == 1 else tau[first - 2]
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
    return tau_e


@compiled
def scan_segment(S, lam, nr, rates_r, rates_c, offsets, block, start, h, j_seg, sub, t0,
                 t_seg, event_step, first_points, growth, max_points, ev_lo, ev_hi, R0, x0,
                 sign, P, xtol, simultaneous, sample_start, dt, next_sample, want_q, n_out, n_q,
                 first_power, s, cap0, slope, shared):
    """scan.scan_chunks' loop in one call: chunks of the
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
    in the first n columns of an (F, n or more) array, the next sample, the grid instants (g,) and their quantities (g, Q)); status 1:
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
                tau_e = _chunk_event(S, lam, nr, tau, out, first, cols, prev, t_cur - t0,
                                     ev_lo, xtol, simultaneous, hit)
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
        # (grid.SampleCounter and the strided slice of scan.scan_chunks)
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
    # (s_out whole: its first n_s columns are the samples; a copy of them would cost more
    # than the rest of a long segment's bookkeeping, and run_segment writes them from here)
    return (status, tau_e, hit, t_cur, s_time[:n_s], s_tau[:n_s], s_out, next_sample,
            g_tau[:n_g], g_Q[:n_g])


@compiled
def within_limits(Q, S, shaft_limit, rope_limit, speed_limit):
    """SegmentLoop.judge's common case: no |shaft torque| (columns :S) above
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


@compiled
def telemetry_into(times, tau, Yt, L1t, L2t, idx, fpar, work0, terms, cap0, slope, failed,
                   stuck, shaft_q, shaft_w, twist, codes, row0, kk, consts, brake_bodies, motor,
                   own, time_s, phase, shaft_torque_Nm, brake_torque_Nm, brake_capacity_Nm,
                   brake_angle_rad, brake_speed_rad_s, brake_state, friction_power_W,
                   friction_work_J, rope_force_N, relative_rope_force, girder_moment_Nm,
                   motor_speed_rpm, hook_position_m, hook_velocity_m_s, rope_length_m,
                   resistance_torque_Nm, body_angle_rad, body_speed_rad_s):
    """A taut-rope segment's samples into the rows row0 on of the advance_to's Telemetry
    arrays (named as its fields, in Telemetry.array_fields' order; the other blocks go
    through raw_block_into, with the same samples_into, resistance_into and
    friction_work_into), from the evaluated outputs Yt (n_y, K) and the level-1 and level-2 rows L1t, L2t (each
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
    n_out, S, B, drum_free, drum_stuck, phase_code = idx[8], idx[9], idx[10], idx[11], \
        idx[12], idx[13]
    theta5_0, hook_const, r, ig, t0, eta, sd = fpar[0], fpar[1], fpar[2], fpar[3], fpar[4], \
        fpar[5], fpar[6]
    theta5 = np.empty(K)
    hook = np.empty(K)
    for k in range(K):
        theta5[k] = theta5_0 + L1t[0, k] if drum_free else theta5_0
        hook[k] = Yt[i_nda, k] + r * theta5[k] - Yt[i_delta, k] + hook_const
    T = Yt[n_out + S, :K]
    samples_into(row0, times, phase_code, Yt, q0, Yt, w0, theta5, T, hook, Yt[i_vq, :K],
                 Yt[i_moment, :K], Yt, n_out + S + 2, ig, cap0, slope, t0, failed, stuck, codes,
                 kk, consts, brake_bodies, motor, own, twist, time_s, phase, shaft_torque_Nm,
                 brake_torque_Nm, brake_capacity_Nm, brake_angle_rad, brake_speed_rad_s,
                 brake_state, friction_power_W, rope_force_N, relative_rope_force,
                 girder_moment_Nm, motor_speed_rpm, hook_position_m, hook_velocity_m_s,
                 rope_length_m, body_angle_rad, body_speed_rad_s)
    resistance_into(resistance_torque_Nm, row0, drum_stuck != 0, sd, eta, r, T, Yt, q0, Yt, w0,
                    shaft_q, shaft_w)
    friction_work_into(friction_work_J, row0, L1t, L2t, tau, work0, terms)


@compiled
def resolve_friction(state, x, rows, resist_row, caps, is_brake, wi, zero, out):
    """friction.FrictionElements.resolve's loop over the friction elements j (their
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


@compiled
def brake_columns(state, cap, cap_slope, failed, n_shafts, ig, Q):
    """A segment's per-brake parts (``state``, ``cap``, ``cap_slope``, ``failed``: per
    brake, boundary.brake_arrays): the slip direction, capacity and slope of the slipping
    ones (0 for a failed or stuck brake: their friction power is 0), the telemetry's
    capacity, slope and stuck columns, and the quantity columns' polynomial parts (Q, 3): a
    slipping brake's torque -s cap(tau) / i_g. run_segment and segment.SegmentPlan use it."""
    B = state.size
    s, c0, c1 = np.zeros(B), np.zeros(B), np.zeros(B)
    bc0, bc1, stuck = np.zeros(B), np.zeros(B), np.zeros(B, dtype=np.bool_)
    qpoly = np.zeros((Q, 3))
    for ib in range(B):
        if not failed[ib]:
            bc0[ib], bc1[ib] = cap[ib], cap_slope[ib]
            stuck[ib] = state[ib] == 0.0
        if failed[ib] or state[ib] == 0.0:
            continue
        s[ib], c0[ib], c1[ib] = state[ib], cap[ib], cap_slope[ib]
        qpoly[n_shafts + 2 + ib, 0] = -state[ib] * cap[ib] / ig
        qpoly[n_shafts + 2 + ib, 1] = -state[ib] * cap_slope[ib] / ig
    return s, c0, c1, bc0, bc1, stuck, qpoly


@compiled
def work_terms(work_rows, state, cap, cap_slope):
    """The friction work terms (brake, s, cap, slope, level-1 row, level-2 row or -1), a
    row each, of ``work_rows`` (brake, level-1 row, level-2 row or -1: modes.ModeData) and
    the per-brake slip directions and capacities (friction_work_into's ``terms``)."""
    terms = np.empty((work_rows.shape[0], 6))
    for t in range(work_rows.shape[0]):
        ib = work_rows[t, 0]
        terms[t, 0], terms[t, 1], terms[t, 2] = float(ib), state[ib], cap[ib]
        terms[t, 3], terms[t, 4] = cap_slope[ib], work_rows[t, 1]
        terms[t, 5] = work_rows[t, 2]
    return terms


@compiled
def program_parts(F, n_out, qpoly, ev_lo, ev_hi, sign, P):
    """The program's output scale and polynomial parts (F,) and (F, 3): the quantity rows'
    polynomials (after the n_out outputs), the event functions' (rows ev_lo to ev_hi)
    signs and polynomials. run_segment and segment.SegmentPlan's program use it."""
    scale = np.ones(F)
    extra = np.zeros((F, 3))
    for q in range(qpoly.shape[0]):
        for j in range(3):
            extra[n_out + q, j] = qpoly[q, j]
    for e in range(ev_hi - ev_lo):
        scale[ev_lo + e] = sign[e]
        for j in range(3):
            extra[ev_lo + e, j] = P[e, j]
    return scale, extra


@compiled
def run_segment(mode, crane, seg, tel, k_out, f_out):  # (boundary.py's structures, as tuples)
    """A taut-rope segment in one call, where no state is logged and no watched rope
    length lies in the rope's band (segment_loop.SegmentLoop.run_fused): the segment's forcing and start state in modal coordinates
    (project_segment), its program (bind_stacked, with the brakes' polynomial parts and
    the event functions' signs and polynomials), its chunk loop (scan_segment), the
    outcome limits on its grid (within_limits, where ``judge``), its samples into the
    advance_to's Telemetry arrays ``tel`` from row ``row0`` (telemetry_into, where they
    fit) and its end (finish_segment, the extrema into k_out, f_out where ``want``).

    ``mode``, ``crane``, ``seg``, ``tel``: boundary.py's ModeArrays, RunConstants,
    SegmentInputs and TelemetryArrays as plain tuples (numba types a plain tuple's fields
    faster at each call than a NamedTuple's: 20 us a segment); the kernel unpacks them in
    their fields' order (test_kernels.py checks that order). Returns (status as
    scan_segment's, tau of the event, which event functions, the segment's end, the next sample, whether the samples are written,
    whether the grid is within the limits, the samples' times, tau and (where not written:
    no room left; else an (F, 0) array) outputs, the grid
    instants and quantities, the end state, drum angle and friction work, the quantities'
    slopes at both ends, the number of extremum points, the modal coefficients (6, M):
    z0, beta0, beta1, p0, p1, c, the program's stacked coefficients, and the slipping
    brakes' slip directions, capacities and slopes (3, B), brake_columns'); on status -1
    only the last three and the samples' arguments mean anything (the caller's loop goes
    on from there)."""
    # the structures' fields in their order (boundary.py; test_kernels.py checks these
    # unpackings against the NamedTuples' fields)
    (Vinv, inv, zero, zero_index, lam_sys, A, Tm, order, nr, lam, rates_r, rates_c, ev_lo,
     ev_hi, R0, n_out, W_state, W_l1, W_l2, keep, U, UA, work_rows, drum_free, o_l2, o_end,
     shared) = mode
    (poly5, block, start, h, sub, event_step, first_points, growth, max_points, xtol,
     simultaneous, sample_start, dt, i_int, first_power, n_shafts, ig, tel_idx, r, eta,
     shaft_q, shaft_w, twist, codes, kk, consts, brake_bodies, motor, own, shaft_limit,
     rope_limit, speed_limit) = crane
    (t0, t_seg, j_seg, next_sample, want, judge, x0, b0, b1, sign, P, theta5_0, work0, state,
     cap, cap_slope, hook_const, phase_code, drum_state, offsets, row0, failed) = seg
    (time_s, phase, shaft_torque_Nm, brake_torque_Nm, brake_capacity_Nm, brake_angle_rad,
     brake_speed_rad_s, brake_state, friction_power_W, friction_work_J, rope_force_N,
     relative_rope_force, girder_moment_Nm, motor_speed_rpm, hook_position_m,
     hook_velocity_m_s, rope_length_m, resistance_torque_Nm, body_angle_rad,
     body_speed_rad_s) = tel
    Q = U.shape[0]
    s, c0, c1, bc0, bc1, stuck, qpoly = brake_columns(state, cap, cap_slope, failed,
                                                       n_shafts, ig, Q)
    terms = work_terms(work_rows, state, cap, cap_slope)
    scale, extra = program_parts(A.shape[0] // 3, n_out, qpoly, ev_lo, ev_hi, sign, P)
    x0k = np.empty(keep.size)
    for j in range(keep.size):
        x0k[j] = x0[keep[j]]
    z0, beta0, beta1, p0, p1, c = project_segment(Vinv, inv, x0k, b0, b1)
    coef = np.empty((6, z0.size), dtype=np.complex128)
    coef[0], coef[1], coef[2], coef[3], coef[4], coef[5] = z0, beta0, beta1, p0, p1, c
    S = bind_stacked(A, poly5, Tm, order, nr, c, p0, p1, inv,
                     zero, z0, beta0, beta1, scale, extra)
    (status, tau_e, hit, t_new, times, s_tau, s_out, next_sample, g_tau, g_Q) = scan_segment(
        S, lam, nr, rates_r, rates_c, offsets, block,
        start, h, j_seg, sub, t0, t_seg, event_step,
        first_points, growth, max_points, ev_lo, ev_hi, R0,
        x0k, sign, P, xtol, simultaneous, sample_start, dt,
        next_sample, want, n_out, Q, first_power, s, c0, c1, shared)
    power = np.empty((3, s.size))  # (the extrema's refinement needs them again)
    power[0], power[1], power[2] = s, c0, c1
    if status < 0:
        return (status, tau_e, hit, t_new, next_sample, False, True, times, s_tau,
                s_out[:, :0].copy(), g_tau, g_Q, x0.copy(), theta5_0, work0.copy(),
                np.zeros((2, Q)), 0, coef, S, power)
    within = True
    if judge and g_tau.size:
        within = within_limits(g_Q, n_shafts, shaft_limit, rope_limit,
                               speed_limit)
    K = times.size
    written = K == 0
    if K and row0 + K <= time_s.size:
        idx = np.empty(14, dtype=np.int64)
        for j in range(8):
            idx[j] = tel_idx[j]
        idx[8], idx[9], idx[10] = n_out, n_shafts, state.size
        idx[11], idx[12], idx[13] = drum_free, drum_state == 0.0, phase_code
        fpar = np.array([theta5_0, hook_const, r, ig, t0, eta,
                         drum_state])
        telemetry_into(times, s_tau, s_out[:ev_lo], s_out[ev_hi:o_l2],
                       s_out[o_l2:o_end], idx, fpar, work0, terms, bc0, bc1,
                       failed, stuck, shaft_q, shaft_w, twist,
                       codes, row0, kk, consts, brake_bodies,
                       motor, own, time_s, phase, shaft_torque_Nm, brake_torque_Nm,
                       brake_capacity_Nm, brake_angle_rad, brake_speed_rad_s, brake_state,
                       friction_power_W, friction_work_J, rope_force_N, relative_rope_force,
                       girder_moment_Nm, motor_speed_rpm, hook_position_m, hook_velocity_m_s,
                       rope_length_m, resistance_torque_Nm, body_angle_rad, body_speed_rad_s)
        written = True
    x, theta5, work, slopes, n = finish_segment(
        lam_sys, c, p0, p1, inv, zero_index, z0, beta0, beta1, t_new - t0,
        W_state, W_l1, W_l2, keep, x0, i_int, theta5_0,
        drum_free, work0, terms, want, U, UA, b0, b1, qpoly,
        first_power, s, c0, c1, g_tau, g_Q, k_out, f_out)
    # the samples' outputs go back only where they are not written (no room left)
    samples = s_out[:, :0].copy() if written else s_out[:, :K].copy()
    return (status, tau_e, hit, t_new, next_sample, written, within, times, s_tau, samples,
            g_tau, g_Q, x, theta5, work, slopes, n, coef, S, power)

