"""The run's exact extrema: each reported quantity's largest and smallest value and when.

Per segment the quantities' values on the event grid and at the segment's ends are
reduced to grid extrema (segment_extrema); the segments of one advance_to are compared with
the values known before them all at once (grid_extrema); those that may hide a larger value
between grid points are candidates, refined at the end of the advance_to where they can
still beat the values found by then (refine_candidates); each extremum found is given to
the first sample at or after it (attach). Each step is one compiled call
(kernels.segment_extrema / finish_segment, grid_extrema, refine_candidates).
"""
from __future__ import annotations

import numpy as np

from ..model.telemetry import PHASE_RUNNING, ExactExtrema, Telemetry
from . import kernels
from .segment import REFINE_POINTS, SegmentPlan
from .tolerances import time_tolerance


class ExtremaTracker:
    """The exact extrema of one braking (from the stop on), segment after segment."""

    def __init__(self, n_cols: int, n_brakes: int):
        self.n_brakes = n_brakes
        self.hi = np.full(n_cols, -np.inf)  # the run's exact extrema so far
        self.lo = np.full(n_cols, np.inf)
        # extrema found, not yet given to a sample: [(times, columns, values)]; and the
        # candidates to refine at the end of advance_to
        self.found: list = []
        self.candidates = None  # Candidates of the segments since the last refinement
        self.segment_values: list = []  # each segment's grid values until advance_to's end
        # (the compiled path's: each segment's grid extrema, indices and values, by row)
        self.segment_k = np.zeros((32, 2, n_cols), dtype=np.intp)
        self.segment_f = np.zeros((32, 6, 2, n_cols))

    @classmethod
    def of_model(cls, mdl) -> "ExtremaTracker":
        """The tracker of a braking of the crane model ``mdl`` (ExactExtrema's columns)."""
        names = tuple(b.name for b in mdl.brakes)
        return cls(len(ExactExtrema.column_names(mdl.shaft_names, names)), len(mdl.brakes))

    def add(self, plan: SegmentPlan, t0: float, tau_end: float, n: int, slopes) -> None:
        """A segment whose grid extrema a kernel wrote into its rows (:meth:`rows`)."""
        self.segment_values.append((plan, t0, tau_end, n, slopes))

    def segment_extrema(self, plan: SegmentPlan, t0: float, t_end: float, grid_q) -> None:
        """Each quantity's largest and smallest value on the segment [t0, t_end], from its
        values on the event grid (spacing <= event_step_s) and at the segment's ends (an
        event, a breakpoint or the stop instant; values of this segment's mode).

        A grid extremum inside the segment, or an end whose grid neighbour is within a grid
        step's change of it, may hide the true extremum between grid points: it becomes a
        candidate, refined at the end of the simulator's advance_to (:meth:`refine_candidates`)
        if it can still beat the largest / smallest value found by then. The others are
        exact values and are recorded as they are. The segments of one advance_to are
        reduced together (:meth:`grid_extrema`); here their values are collected."""
        tau_end = t_end - t0
        q_ends, slopes = plan.end_values()  # (from the states there)
        g_tau, g_q, k_out, f_out = self.buffers(grid_q, q_ends.shape[1])
        n = kernels.segment_extrema(g_tau, g_q, q_ends, tau_end, k_out, f_out)
        self.segment_values.append((plan, t0, tau_end, n, slopes))

    def buffers(self, grid_q: list, n_cols: int) -> tuple:
        """The kernels' inputs and outputs of the next segment's extrema: its grid values
        as one (instants, quantities) pair and its rows of _segment_k / _segment_f."""
        if len(grid_q) == 1:
            g_tau, g_q = grid_q[0]
        else:
            g_tau = np.concatenate([g[0] for g in grid_q]) if grid_q else np.zeros(0)
            g_q = np.concatenate([g[1] for g in grid_q]) if grid_q else np.zeros((0, n_cols))
        return (np.ascontiguousarray(g_tau), np.ascontiguousarray(g_q), *self.rows())

    def rows(self) -> tuple:
        """The next segment's rows of _segment_k / _segment_f (the extrema's outputs)."""
        i = len(self.segment_values)
        if i == self.segment_k.shape[0]:  # (room for twice as many segments)
            self.segment_k = np.concatenate([self.segment_k, np.empty_like(self.segment_k)])
            self.segment_f = np.concatenate([self.segment_f, np.empty_like(self.segment_f)])
        return self.segment_k[i], self.segment_f[i]

    def grid_extrema(self) -> None:
        """The grid extrema of the segments collected by :meth:`segment_extrema`, all of
        them at once, in their order: per segment and column the first largest and the
        first smallest grid value (row 0 / row 1 of the (segments, 2, Q) arrays), compared
        with the largest / smallest value known before that segment."""
        segs, self.segment_values = self.segment_values, []
        # (the grid values are in the buffers of segment_extrema)
        S = len(segs)
        (t_found, c_found, v_found, group, c, sg, ta, tb, tc, fa, fb, fc, margin, at_start,
         at_end) = kernels.grid_extrema(
            self.segment_k[:S], self.segment_f[:S],
            np.array([seg[3] for seg in segs], dtype=np.intp),
            np.array([seg[1] for seg in segs], dtype=float),
            self.hi, self.lo)
        self.found.append((t_found, c_found, v_found))
        if group.size:
            self.candidates = Candidates([(p, t, e, sl) for p, t, e, _, sl in segs],
                                         group, c, sg, ta, tb, tc, fa, fb, fc, margin,
                                         at_start, at_end)

    def refine_candidates(self) -> None:
        """Locate the candidates' extrema (see :meth:`segment_extrema`) that can still
        beat the largest / smallest value found so far: Newton's method on the exact time
        derivative; an end is the extremum only if the quantity moves away from it into
        the segment (else the extremum lies between the end and its grid neighbour).
        Refining only here, not segment by segment, skips the many local extrema a later,
        larger one makes irrelevant.

        Segment by segment, a refined value raises the largest / smallest value, which
        can make a later segment's candidate irrelevant. The candidates that can beat the
        values known before any refinement are refined all at once (each one's result is
        its own), and then taken segment by segment as refined only where they can still
        beat the values as raised by the segments before: the result of refining one
        segment after the other, in one evaluation, one compiled call
        (:meth:`refine_compiled`)."""
        cand, self.candidates = self.candidates, None
        self.found.append(self.refine_compiled(cand))

    def refine_compiled(self, cand: "Candidates") -> tuple:
        """:meth:`refine_candidates` in one compiled call (kernels.refine_candidates),
        from the rows of the candidates' segments (kernels.pack_brackets: each segment's
        eigenvalues padded to the most modes of any of them) and
        their end slopes (known: the kernels' segment ends give them)."""
        segs = cand.segments
        used = sorted(set(cand.group.tolist()))  # (np.unique: 30 us for a few segments)
        rows = {i: segs[i][0].program_rows() for i in used}  # (stacked, lam, nr)
        M = max(r[1].size for r in rows.values())
        Q, B = self.hi.size, self.n_brakes
        lam = np.zeros((len(segs), M), dtype=complex)
        coef = np.zeros((len(segs), Q, 5 + 2 * M))
        power = np.zeros((len(segs), 3, B))
        slopes = np.zeros((len(segs), 2, Q))
        for i, (stacked, lam_i, nr) in rows.items():
            plan = segs[i][0]
            kernels.pack_brackets(stacked, lam_i, nr, plan.data.n_out, lam[i], coef[i])
            power[i] = plan.power_brakes()
            slopes[i] = segs[i][3]
        return kernels.refine_candidates(
            cand.group, cand.c, cand.sg, cand.ta, cand.tb, cand.tc, cand.fa, cand.fb, cand.fc,
            cand.margin, cand.at_start, cand.at_end, np.array([seg[1] for seg in segs]),
            slopes, self.hi, self.lo, lam, coef, power,
            segs[used[0]][0].power_columns()[0], REFINE_POINTS)

    def attach(self, tel: Telemetry) -> Telemetry:
        """Give each extremum found (times, columns, values) to the first sample of ``tel``
        at or after it; those after its last sample wait for the next samples."""
        if self.segment_values:
            self.grid_extrema()
        if self.candidates is not None:
            self.refine_candidates()
        found = self.found
        if not found:
            return tel
        t, c, v = (np.concatenate([f[i] for f in found]) for i in range(3))
        braking = tel.phase != PHASE_RUNNING
        if not braking.any():
            self.found = [(t, c, v)]
            return tel
        times = tel.time_s
        k = np.searchsorted(times, t - time_tolerance(times[-1]), side="left")
        # the steady sample at the stop instant stays the steady motion's: an extremum at
        # the stop belongs to the first sample of the braking
        k = np.maximum(k, int(np.argmax(braking)))
        here = k < len(times)
        new = ExactExtrema(k[here].astype(np.int64), c[here].astype(np.int64), v[here], t[here])
        if tel.extrema is not None and len(tel.extrema):
            old = tel.extrema
            new = ExactExtrema(*(np.concatenate([getattr(old, f), getattr(new, f)])
                                 for f in ("sample", "column", "value", "time_s")))
        tel.extrema = new
        self.found = [(t[~here], c[~here], v[~here])] if (~here).any() else []
        return tel


class GridValues:
    """A segment's instants and quantity columns on its event grid, chunk after chunk, in
    one array (the extrema and the outcome checks read them as one chunk: no joining)."""

    __slots__ = ("tau", "Q", "n")

    def __init__(self):
        self.tau, self.Q, self.n = None, None, 0

    def add(self, plan: SegmentPlan, tau: np.ndarray, Y: np.ndarray, room: int) -> None:
        """Append a chunk (its instants and evaluated outputs); ``room``: about how many
        grid points the rest of the segment can add (the array grows once, after the
        first chunk, by that much)."""
        m, n = tau.size, self.n
        if self.tau is None or n + m > self.tau.size:
            size = m if self.tau is None else n + m + room
            grown_tau = np.empty(size)
            grown_Q = np.empty((size, Y.shape[1] - plan.data.n_out))
            if n:
                grown_tau[:n], grown_Q[:n] = self.tau[:n], self.Q[:n]
            self.tau, self.Q = grown_tau, grown_Q
        self.tau[n:n + m] = tau
        s, cap0, slope = plan.power_brakes()
        kernels.quantities_into(Y, plan.data.n_out, tau, self.Q[n:n + m],
                                plan.power_columns()[0], s, cap0, slope)
        self.n = n + m

    def chunks(self) -> list:
        return [(self.tau[:self.n], self.Q[:self.n])] if self.n else []


class Candidates:
    """The grid extrema that may hide a larger one between grid points (one advance_to's):
    their segments [(plan, t0, tau_end, the end slopes or None)] and, per candidate, its segment's index, column,
    direction (+1 largest, -1 smallest), the instants and values before / at / after the
    grid extremum, the margin a true extremum can exceed it by, and whether the grid point
    is the segment's start or end."""

    __slots__ = ("segments", "group", "c", "sg", "ta", "tb", "tc", "fa", "fb", "fc",
                 "margin", "at_start", "at_end")

    def __init__(self, *fields):
        for name, value in zip(self.__slots__, fields):
            setattr(self, name, value)
