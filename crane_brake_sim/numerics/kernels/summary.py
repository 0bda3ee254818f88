"""Kernels of the run summary (model/summary.py): per column the largest and smallest of the
extrema the model located between the samples, and the backward-speed staircase. Each is
one pass where numpy needed two sorts (and a fancy index per column) or a filter, a join, a
sort and a running maximum per speed; and per field the samples' extremes with the located
ones and the run's so far, where numpy needed a copy, two reductions and six element-wise
calls per field (most of a node tick's summary update, whose block is one sample).

Ties and NaN go as the sorts took them: the first of equal values; a NaN only where a
column has nothing else (a sort puts NaN last)."""
from __future__ import annotations

import numpy as np

from .jit import compiled


@compiled
def located_by_column(col, val, t, n_cols):
    """Per column c < n_cols of the located extrema (column col[i], value val[i] at t[i]):
    the first of the largest and the first of the smallest values and their instants,
    (n_cols,) each: (hi, lo, t_hi, t_lo); -inf / inf and NaN where a column has none."""
    hi, lo = np.full(n_cols, -np.inf), np.full(n_cols, np.inf)
    t_hi, t_lo = np.full(n_cols, np.nan), np.full(n_cols, np.nan)
    seen = np.zeros(n_cols, dtype=np.bool_)     # a value that is not NaN
    nan_at = np.full(n_cols, -1, dtype=np.int64)  # the first NaN of a column
    for i in range(col.size):
        c, v = col[i], val[i]
        if v != v:
            if nan_at[c] < 0:
                nan_at[c] = i
            continue
        if not seen[c] or v > hi[c]:
            hi[c], t_hi[c] = v, t[i]
        if not seen[c] or v < lo[c]:
            lo[c], t_lo[c] = v, t[i]
        seen[c] = True
    for c in range(n_cols):
        if not seen[c] and nan_at[c] >= 0:
            i = nan_at[c]
            hi[c], lo[c], t_hi[c], t_lo[c] = val[i], val[i], t[i], t[i]
    return hi, lo, t_hi, t_lo


@compiled
def block_extremes(values, times, mask, e_hi, et_hi, e_lo, et_lo, p_hi, p_lo, pt_hi, pt_lo,
                   have_before):
    """Per column of ``values`` (K, C) over the rows where ``mask`` (one at least): the
    largest and smallest value and the time of its first row (argmax / argmin: the first
    NaN where there is one); then the located extrema (e_hi at et_hi, e_lo at et_lo, (C,))
    where they lie beyond, then, where ``have_before``, the run's extremes so far (p_hi at
    pt_hi, p_lo at pt_lo: what this returned for the blocks before) where the block's do
    not (np.maximum / np.minimum: a NaN stays): (hi, lo, t_hi, t_lo), (C,) each."""
    K, C = values.shape
    hi, lo, t_hi, t_lo = np.empty(C), np.empty(C), np.empty(C), np.empty(C)
    first = 0
    while not mask[first]:
        first += 1
    for c in range(C):
        h = values[first, c]
        ih = first
        l, il = h, first
        if h == h:
            for k in range(first + 1, K):
                if not mask[k]:
                    continue
                v = values[k, c]
                if v > h:
                    h, ih = v, k
                elif v < l:
                    l, il = v, k
                elif v != v:  # (a NaN: argmax and argmin both stop at the first)
                    h = l = v
                    ih = il = k
                    break
        t_h, t_l = times[ih], times[il]
        if e_hi[c] > h:
            t_h = et_hi[c]
        if e_lo[c] < l:
            t_l = et_lo[c]
        if not (h >= e_hi[c] or h != h):
            h = e_hi[c]
        if not (l <= e_lo[c] or l != l):
            l = e_lo[c]
        if have_before:
            if not h > p_hi[c]:
                t_h = pt_hi[c]
            if not l < p_lo[c]:
                t_l = pt_lo[c]
            if p_hi[c] >= h or p_hi[c] != p_hi[c]:
                h = p_hi[c]
            if p_lo[c] <= l or p_lo[c] != p_lo[c]:
                l = p_lo[c]
        hi[c], lo[c], t_hi[c], t_lo[c] = h, l, t_h, t_l
    return hi, lo, t_hi, t_lo


@compiled
def staircase_steps(values, column, sign, times, mask, t_located, v_located, last):
    """The backward-speed staircase's new steps (instants, records) from this block: the
    speeds -sign values[k, column] of the rows where ``mask`` (at times[k], in time order)
    and -sign v_located (at t_located), those above the record so far ``last``, in time
    order (the samples before the located extrema at the same instant), each that raises
    the record."""
    s = -sign
    loc_v = s * v_located
    up = np.flatnonzero(loc_v > last)
    order = up[np.argsort(t_located[up], kind="mergesort")]  # (stable; a few)
    steps_t, steps_v = [], []
    record, j, k, previous = last, 0, 0, -np.inf
    while True:  # the samples and the located extrema merged in time order
        while k < times.size and not mask[k]:
            k += 1
        if j < order.size and (k == times.size or t_located[order[j]] < times[k]):
            t, v = t_located[order[j]], loc_v[order[j]]
            j += 1
        elif k < times.size:
            t, v = times[k], s * values[k, column]
            if t < previous:  # pragma: no cover - a block's samples are in time order
                raise ValueError("staircase_steps: the samples are not in time order")
            previous = t
            k += 1
        else:
            break
        if v > record:
            record = v
            steps_t.append(t)
            steps_v.append(record)
    return np.array(steps_t, dtype=np.float64), np.array(steps_v, dtype=np.float64)
