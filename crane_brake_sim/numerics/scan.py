"""A segment's scan: its event grid evaluated chunk by chunk up to the first event, the
samples on the way and the grid values of a braking (the extrema, the outcome limits).

A chunk grows while no event shows up, so a short segment costs little; an upward zero
crossing of an event function on the grid is refined to its root (events.py, or compiled:
kernels.column_root), and the functions within SIMULTANEOUS of the first root are handled
together. The samples of a chunk are its grid points where they are (a strided slice), or
evaluated at their own instants. The whole loop is one compiled call (scan_compiled:
kernels.scan_segment); scan_chunks runs it chunk by chunk (each chunk one compiled call,
kernels.scan_chunk) where the kernel finds a chunk's samples off the event grid."""
from __future__ import annotations

import numpy as np

from .events import locate_root
from .extrema import GridValues
from .grid import EventGrid, SampleCounter
from .segment import SegmentPlan
from .tolerances import (CHUNK_GROWTH, CHUNK_POINTS, FIRST_CHUNK_POINTS, ROOT_XTOL,
                         SIMULTANEOUS, time_tolerance)

NO_EVENTS = np.zeros(0)  # (a mode without event functions)


def scan_chunks(plan: SegmentPlan, t0: float, t_seg: float, origin: tuple, grid_of: EventGrid,
                samples: SampleCounter, braking: bool):
    """The segment's event grid from t0, chunk by chunk, up to the first event or
    t_seg: (the segment's end, the event (tau, functions) or None, the samples
    [(times, outputs)] on the way, the grid values [(tau, quantities)] of a braking).
    ``origin``: grid_of.origin(t0); the samples are taken from ``samples``."""
    t_cur, found = t0, None
    n_points = FIRST_CHUNK_POINTS
    prev = None  # event functions at t_cur: the last grid row of the previous chunk
    pieces = []  # (sample times, evaluated outputs) of each chunk
    grid_values = GridValues()  # (tau, quantities) on the event grid, for the extrema
    while t_cur < t_seg - time_tolerance(t_seg) and found is None:
        # grow the chunk while no event shows up, so a short segment costs little
        t_chunk = min(t_seg, t_cur + n_points * grid_of.event_step)
        n_points = min(CHUNK_GROWTH * n_points, CHUNK_POINTS)
        if plan.n_events and prev is None:
            # the mode is consistent at t0: the functions are non-positive there
            prev = np.minimum(plan.events_at(0.0), 0.0)
        # the grid, its evaluation and the crossing in one call; j0: the grid index of grid[0]
        grid, tau, ev, first, cols, j0 = plan.scan(
            *origin[:3], t_cur, t_chunk,
            np.ascontiguousarray(prev) if plan.n_events else NO_EVENTS)
        if plan.n_events:
            G = ev["events"]
            if first is not None:
                ta = t_cur - t0 if first == 1 else tau[first - 2]
                tb_ = tau[first - 1]
                before = prev if first == 1 else G[first - 2]
                roots = [plan.event_root(col, ta, tb_, before[col], G[first - 1, col])
                         for col in cols]
                tau_e = min(roots)
                found = (tau_e, [plan.funcs[c] for c, r in zip(cols, roots)
                                 if r - tau_e <= SIMULTANEOUS])
                t_chunk = t0 + tau_e
            prev = G[-1]
        # (the grid points before the event: a prefix)
        valid = (slice(int(np.count_nonzero(tau < t_chunk - t0))) if found is not None
                 else slice(None))
        if braking:  # (the extrema are the braking's)
            grid_values.add(plan, tau[valid], ev["y"][valid],
                            int((t_seg - t_chunk) / origin[1]) + 16)
        # samples of this chunk up to the chunk end (or the event)
        k_first = samples.next
        times = samples.take(t_chunk)
        take = None
        if times.size:
            # sample k is grid point k sub: a strided slice of the grid, where its ends
            # check out (the general search below otherwise)
            sub = origin[3]
            p0 = k_first * sub - j0
            take = slice(p0, p0 + (times.size - 1) * sub + 1, sub)
            tol = time_tolerance(t_chunk)
            if not (p0 >= 0 and take.stop <= grid.size and abs(grid[p0] - times[0]) < tol
                    and abs(grid[take.stop - 1] - times[-1]) < tol):
                take = None
        if take is not None:  # (the samples need no event functions)
            pieces.append((times, {k: v[take] for k, v in ev.items() if k != "events"}))
        elif times.size:
            idx = grid.searchsorted(times)
            idx = np.minimum(idx, grid.size - 1)
            exact = np.abs(grid[idx] - times) < time_tolerance(t_chunk)
            if exact.all():
                take = (slice(idx[0], idx[-1] + 1) if idx[-1] - idx[0] == idx.size - 1
                        else idx)  # batch: every grid point is a sample, no copy
                sub = {k: v[take] for k, v in ev.items()}
            else:
                sub = plan.evaluate(times - t0)
            pieces.append((times, sub))
        t_cur = t_chunk
    return t_cur, found, pieces, grid_values.chunks()

def scan_compiled(plan: SegmentPlan, t0: float, t_seg: float, origin: tuple,
              grid_of: EventGrid, samples: SampleCounter, braking: bool):
    """:func:`scan_chunks` in one compiled call (kernels.scan_segment), the samples one
    block; None where the kernel finds a chunk's samples off the grid (the loop of
    scan_chunks handles that)."""
    start, h, j_seg, sub = origin
    n_out = plan.data.n_out
    program = plan.bound_program()
    s, cap0, slope = plan.power_brakes()
    (status, tau_e, hit, t_new, times, s_tau, s_out, next_sample, g_tau,
     g_Q) = program.scan_segment(
        start, h, j_seg, sub, t0, t_seg,
        (grid_of.event_step, FIRST_CHUNK_POINTS, CHUNK_GROWTH, CHUNK_POINTS),
        plan.data.EVENTS, (plan.data.R0, plan.x0[plan.keep], plan.sign, plan.P),
        (ROOT_XTOL, SIMULTANEOUS),
        (grid_of.start, 1.0 / grid_of.rate, samples.next),
        (braking, n_out, program.template.offsets[1] - n_out,
         plan.power_columns()[0], s, cap0, slope))
    if status < 0:
        return None
    samples.next = next_sample
    found = (tau_e, plan.functions_hit(hit)) if status else None
    pieces = [(times, plan.samples(s_tau, s_out))] if times.size else []
    return t_new, found, pieces, [(g_tau, g_Q)] if g_tau.size else []

def cut_at_watched_length(plan: SegmentPlan, t0: float, t_new: float, found, pieces, grid_q,
                          watched: list, l_run: float, samples: SampleCounter):
    """Cut the segment where the rope length crosses a watched length (``watched``: those
    in reach, outcomes.watched_lengths; ``l_run`` the rope length at the run's start).

    Checked from the segment's end state: within a segment the rope's elastic length
    moves by less than its band (``rope_length_tolerance``; the refresh events end the
    segment), so a crossing that turns back within one segment is not missed unless a
    watched length lies inside that band's turn. The crossing is located by Newton's
    method on the exact drum angle. Returns the (possibly shortened) segment and the
    crossing (instant, what, detail) or None; the samples after it are given back."""
    if t_new <= t0 or not watched:  # (the common case)
        return t_new, found, pieces, grid_q, None
    mdl = plan.mdl

    def length_at(tau):
        ev = plan.evaluate_point(tau)
        X, th, _ = plan.full(ev)
        return l_run - mdl.r * th[0], -mdl.r * X[0, mdl.w_index(mdl.drum)]

    l_a = l_run - mdl.r * plan.theta5_0
    l_b, _ = length_at(t_new - t0)
    hit = None
    for length, sign, what, detail in watched:
        fa, fb = sign * (l_a - length), sign * (l_b - length)
        if not (fa < 0.0 <= fb):
            continue
        tau = locate_root(lambda x: tuple(sign * v for v in
                                          (length_at(x)[0] - length, length_at(x)[1])),
                          0.0, t_new - t0, fa, fb)
        if hit is None or tau < hit[0]:
            hit = (tau, what, detail)
    if hit is None:
        return t_new, found, pieces, grid_q, None
    t_x = t0 + hit[0]
    kept, dropped = [], 0
    for times, sub in pieces:  # the samples after the crossing are not this segment's
        keep = times <= t_x + time_tolerance(t_x)
        dropped += int((~keep).sum())
        if keep.any():
            kept.append((times[keep], {k: v[keep] for k, v in sub.items()}))
    samples.next -= dropped
    grid_q = [(tau[tau < hit[0]], q[tau < hit[0]]) for tau, q in grid_q]
    return t_x, None, kept, grid_q, (t_x, hit[1], hit[2])
