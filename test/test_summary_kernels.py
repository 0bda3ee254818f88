"""The run summary's kernels (numerics/kernels/summary.py) against numpy's way of computing
the same figures, as model/summary.py computed them before: argmax / argmin, np.where and
np.maximum / np.minimum, a stable sort and a running maximum. Random blocks with ties,
zeros of both signs, NaN and masks that are not a suffix."""
from __future__ import annotations

import numpy as np
import pytest

from crane_brake_sim.numerics import kernels


def _numpy_extremes(values, times, mask, e_hi, et_hi, e_lo, et_lo, before):
    cols, t = values[mask].T, times[mask]
    i, k = cols.argmax(axis=1), cols.argmin(axis=1)
    r = np.arange(cols.shape[0])
    hi, lo, t_hi, t_lo = cols[r, i], cols[r, k], t[i], t[k]
    t_hi, t_lo = np.where(e_hi > hi, et_hi, t_hi), np.where(e_lo < lo, et_lo, t_lo)
    hi, lo = np.maximum(hi, e_hi), np.minimum(lo, e_lo)
    if before is not None:
        p_hi, p_lo, pt_hi, pt_lo = before
        t_hi, t_lo = np.where(hi > p_hi, t_hi, pt_hi), np.where(lo < p_lo, t_lo, pt_lo)
        hi, lo = np.maximum(p_hi, hi), np.minimum(p_lo, lo)
    return hi, lo, t_hi, t_lo


def _numpy_steps(values, column, sign, times, mask, t_loc, v_loc, last):
    speeds = np.concatenate([-sign * values[mask, column], -sign * v_loc])
    at = np.concatenate([times[mask], t_loc])
    up = speeds > last
    order = np.argsort(at[up], kind="stable")
    at, speeds = at[up][order], speeds[up][order]
    if not speeds.size:
        return at, speeds
    record = np.maximum.accumulate(speeds)
    grew = record > np.concatenate([[last], record[:-1]])
    return at[grew], record[grew]


def _block(rng, K, C):
    values = np.round(rng.normal(size=(K, C)), 1)  # (ties)
    values[rng.random((K, C)) < 0.05] = -0.0
    if rng.random() < 0.3:
        values[rng.integers(K), rng.integers(C)] = np.nan
    mask = rng.random(K) < 0.8
    mask[rng.integers(K)] = True
    return values, np.arange(K) * 1e-3, mask


@pytest.mark.parametrize("seed", range(40))
def test_block_extremes_are_numpys(seed):
    rng = np.random.default_rng(seed)
    C = int(rng.integers(1, 5))
    values, times, mask = _block(rng, int(rng.integers(1, 60)), C)
    located = [np.round(rng.normal(size=C), 1) for _ in range(2)] + [rng.random(C)] * 2
    e_hi, e_lo, et_hi, et_lo = located
    before = None
    if rng.random() < 0.5:
        before = (np.round(rng.normal(size=C), 1), np.round(rng.normal(size=C), 1),
                  rng.random(C), rng.random(C))
    got = kernels.block_extremes(values, times, mask, e_hi, et_hi, e_lo, et_lo,
                                 *(before or (e_hi, e_lo, et_hi, et_lo)), before is not None)
    want = _numpy_extremes(values, times, mask, e_hi, et_hi, e_lo, et_lo, before)
    for g, w in zip(got, want):
        assert g.tobytes() == np.asarray(w, dtype=float).tobytes()


@pytest.mark.parametrize("seed", range(40))
def test_staircase_steps_are_a_stable_sort_and_a_running_maximum(seed):
    rng = np.random.default_rng(100 + seed)
    values, times, mask = _block(rng, int(rng.integers(1, 60)), 2)
    n = int(rng.integers(0, 6))
    t_loc = rng.choice(times, size=n) + rng.choice([0.0, 5e-4], size=n)  # (ties with samples)
    v_loc = np.round(rng.normal(size=n), 1)
    sign, last = float(rng.choice([-1.0, 1.0])), float(rng.choice([0.0, 0.5]))
    got = kernels.staircase_steps(values, 1, sign, times, mask, t_loc, v_loc, last)
    want = _numpy_steps(values, 1, sign, times, mask, t_loc, v_loc, last)
    for g, w in zip(got, want):
        assert g.tobytes() == w.tobytes()


@pytest.mark.parametrize("seed", range(20))
def test_located_by_column_takes_the_first_of_the_largest_and_smallest(seed):
    rng = np.random.default_rng(200 + seed)
    n, n_cols = int(rng.integers(0, 30)), 5
    col = rng.integers(0, n_cols - 1, size=n).astype(np.int64)  # (the last column: none)
    val = np.round(rng.normal(size=n), 1)
    val[rng.random(n) < 0.1] = np.nan
    t = rng.random(n)
    hi, lo, t_hi, t_lo = kernels.located_by_column(col, val, t, n_cols)
    order = np.arange(n)
    for c in range(n_cols):
        here = col == c
        if not here.any():
            assert hi[c] == -np.inf and lo[c] == np.inf and np.isnan(t_hi[c])
            continue
        for key, v, at in ((-val, hi, t_hi), (val, lo, t_lo)):
            pick = np.lexsort((order[here], key[here]))[0]  # (a sort puts NaN last)
            assert np.asarray(v[c]).tobytes() == val[here][pick].tobytes()
            assert at[c] == t[here][pick]
