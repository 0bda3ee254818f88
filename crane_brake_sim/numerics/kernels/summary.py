"""Kernels of the run summary (model/summary.py): per column the largest and smallest of the
extrema the model located between the samples, and the backward-speed staircase. Each is
one pass where numpy needed two sorts (and a fancy index per column) or a filter, a join, a
sort and a running maximum per speed. (The samples' own extremes stay numpy's argmax /
argmin: over a whole run's block its vectorised loop is faster than a compiled one.)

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
    record, j, previous = last, 0, -np.inf
    for k in range(times.size):
        if not mask[k]:
            continue
        t = times[k]
        if t < previous:  # pragma: no cover - the samples of a block are in time order
            raise ValueError("staircase_steps: the samples are not in time order")
        previous = t
        while j < order.size and t_located[order[j]] < t:
            i = order[j]
            if loc_v[i] > record:
                record = loc_v[i]
                steps_t.append(t_located[i])
                steps_v.append(record)
            j += 1
        v = s * values[k, column]
        if v > record:
            record = v
            steps_t.append(t)
            steps_v.append(record)
    while j < order.size:
        i = order[j]
        if loc_v[i] > record:
            record = loc_v[i]
            steps_t.append(t_located[i])
            steps_v.append(record)
        j += 1
    return np.array(steps_t, dtype=np.float64), np.array(steps_v, dtype=np.float64)
