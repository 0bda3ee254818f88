"""The braking's segment loop: one segment of constant mode from its start to the first
event (or the segment's planned end), and what it leaves behind.

A segment's start (:meth:`SegmentLoop.start`: the friction states, the brakes' capacities,
the mode, the forcing) becomes a :class:`~crane_brake_sim.numerics.segment.SegmentPlan`;
:meth:`SegmentLoop.run` then computes it, in one compiled call where it can
(kernels.run_segment: a taut rope, no state log, no watched rope length in reach), else
by the compiled scan (scan.py), and cuts it where the rope passes a watched length. The
samples go into the advance_to's arrays (or come back as a raw block), the extrema to the
run's ExtremaTracker, the end state into ``plan.end``; the simulator then makes that
state its own and switches the mode at the event.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from . import boundary, kernels
from .events import STUCK
from .grid import EventGrid, SampleCounter
from .modal import BLOCK, POLY
from .modes import RunModes
from .outcomes import SafetyLimits, first_beyond_limits, watched_lengths
from .scan import cut_at_watched_length, scan_chunks, scan_compiled
from .segment import NO_EXTREMA, SegmentContext, SegmentPlan, SegmentStart
from .telemetry import BRAKE_CODES, TelemetryAssembly
from .tolerances import (CHUNK_GROWTH, CHUNK_POINTS, FIRST_CHUNK_POINTS, ROOT_XTOL,
                         SIMULTANEOUS, time_tolerance)


class SegmentDone(NamedTuple):
    """What a segment computed besides its end state (``plan.end``)."""
    t_new: float            # where it ended
    found: tuple | None     # the event there: (tau, event functions), or None
    crossing: tuple | None  # a watched rope length crossed: (instant, what, detail)
    block: tuple | None     # its samples as a raw block (a slack rope, a state log)
    beyond: list            # outcomes.first_beyond_limits of its event grid


def segment_forcing(mdl, state: dict, brakes, drive, t0: float, keep: np.ndarray,
                    c: np.ndarray, caps: dict, tol: float):
    """b0 + b1 tau on the kept states: gravity (c), the slipping brakes' torques (``caps``:
    their (capacity, slope) at t0 by body), the drive's (DriveControl.add_forcing)."""
    b0 = c.copy()
    b1 = np.zeros(c.shape)
    for body, s in state.items():
        if s == STUCK or body not in brakes.brake_of_body:
            continue
        cap, slope = caps[body]
        wi = mdl.w_index(body)
        b0[wi] -= s * cap / mdl.J[body]
        b1[wi] -= s * slope / mdl.J[body]
    drive.add_forcing(t0, b0, b1, tol)
    return b0[keep], b1[keep]


class SegmentLoop:
    """The segments of one simulator: its event grid and sample counter, and what its
    segments share (the compiled segment's constants, the segment context)."""

    def __init__(self, grid: EventGrid, samples: SampleCounter, assembly: TelemetryAssembly,
                 limits: SafetyLimits, rope_length_m: float, shaft_q: np.ndarray,
                 shaft_w: np.ndarray):
        self.grid, self.samples, self.assembly = grid, samples, assembly
        self.limits = limits
        self.rope_length_m = rope_length_m  # (the run's start: watched lengths from it)
        self.shaft_q, self.shaft_w = shaft_q, shaft_w  # the shafts' torque rows (twists, speeds)
        self.watched = watched_lengths(limits)
        self.run_constants = None  # (kernels.run_segment's, when first needed)
        self.context = None
        self.failed_of, self.failed = None, None

    def start(self, t0: float, tol: float, *, mdl, brakes, state: dict, run_modes,
              stopped: bool, x: np.ndarray, theta5: float, work: np.ndarray, phase_code: int,
              hook_const: float, rope, drive, state_log) -> SegmentStart:
        """What the segment from t0 starts from (``tol``: time_tolerance(t0); ``brakes``:
        the run's brakes.Brakes, ``run_modes``: its modes.RunModes, ``stopped``: whether the
        stop has been applied; copies are taken of what the simulator changes later)."""
        # (capacity, slope) of each working brake at the segment's start: fixed for the
        # segment (the capacity is linear between breakpoints, which end segments)
        caps = brakes.capacities(t0, tol)
        active = tuple([b for b, (cap, slope) in caps.items()
                        if state[b] != STUCK and (cap or slope)])
        ramping = tuple([b for b in active if caps[b][1]])
        key = RunModes.key(mdl, state, rope, drive, stopped, theta5)
        data = run_modes.data(key, active, ramping, mdl, rope, drive,
                              self.assembly.output_rows, brakes)
        return SegmentStart(
            t0=t0, context=self.context_of(mdl, rope, drive, state_log), state=state.copy(),
            caps=caps, data=data, x0=x.copy(), theta5_0=theta5, work0=work.copy(),
            phase_code=phase_code,
            forcing=segment_forcing(mdl, state, brakes, drive, t0, data.keep, data.c, caps, tol),
            hook_const=hook_const)

    def context_of(self, mdl, rope, drive, state_log) -> SegmentContext:
        """What every segment shares (kept while the crane model, rope, drive and state
        log are the same objects: a brake fault gives the simulator a new model)."""
        context = self.context
        if (context is None or context.model is not mdl or context.rope is not rope
                or context.drive is not drive or context.state_log is not state_log):
            context = self.context = SegmentContext(
                model=mdl, rope=rope, drive=drive, assembly=self.assembly,
                drum_shaft_q=self.shaft_q[mdl.drum], drum_shaft_w=self.shaft_w[mdl.drum],
                state_log=state_log, failed=self.failed_brakes(mdl))
        return context

    def run(self, plan: SegmentPlan, t0: float, t_seg: float, extrema, facts,
            buffer) -> SegmentDone:
        """The segment from t0 up to its first event or t_seg: ``extrema`` the run's
        ExtremaTracker (None before the stop), ``facts`` the outcomes so far, ``buffer``
        the advance_to's TelemetryBuffer."""
        origin = self.grid.origin(t0)  # (the event grid of this segment)
        braking = extrema is not None
        scanned = None
        taut_unlogged = plan.taut and plan.context.state_log is None
        if taut_unlogged and not self.watched_in_reach(plan):
            done = self.run_fused(plan, t0, t_seg, origin, extrema, facts, buffer)
            if done is not None:
                return done  # (the samples are in the advance_to's arrays)
            # (status -1: a chunk's samples off the grid; the loop below handles that)
        else:
            scanned = scan_compiled(plan, t0, t_seg, origin, self.grid, self.samples, braking)
        if scanned is None:
            scanned = scan_chunks(plan, t0, t_seg, origin, self.grid, self.samples, braking)
        t_new, found, pieces, grid_q, crossing = cut_at_watched_length(
            plan, t0, *scanned, self.watched_in_reach(plan) if scanned[0] > t0 else [],
            self.rope_length_m, self.samples)
        beyond = self.judge(plan, t0, grid_q, facts)
        block = None  # built before the switch changes the rope band and hook constant
        if pieces:
            times, ev = pieces[0] if len(pieces) == 1 else (
                np.concatenate([p[0] for p in pieces]),
                {k: np.concatenate([p[1][k] for p in pieces]) for k in pieces[0][1]
                 if k != "events"})  # (the samples need no event functions)
            if taut_unlogged:
                plan.telemetry_into(times, ev, buffer)  # (the advance_to's arrays)
            else:  # (a slack rope's or a logged state's samples: telemetry.py)
                block = plan.telemetry(times, ev)
        if plan.taut:  # the end state and the extrema in one call (SegmentPlan.finish)
            if extrema is None:
                plan.finish(t_new - t0, None)
            else:
                slopes, n = plan.finish(t_new - t0, extrema.buffers(grid_q, extrema.hi.size))
                extrema.add(plan, t0, t_new - t0, n, slopes)
        else:
            plan.commit_end(t_new - t0)
            if extrema is not None:
                extrema.segment_extrema(plan, t0, t_new, grid_q)
        return SegmentDone(t_new, found, crossing, block, beyond)

    def run_fused(self, plan: SegmentPlan, t0: float, t_seg: float, origin: tuple, extrema,
                  facts, buffer) -> SegmentDone | None:
        """:meth:`run`'s segment in one compiled call (kernels.run_segment): a taut rope, no
        state log and no watched rope length in reach, so that
        scan.cut_at_watched_length has nothing to do. None where a chunk's samples are off
        the event grid (the caller's loop then scans the segment, with the program
        computed here)."""
        want = extrema is not None
        judge = not ("overload" in facts and "runaway" in facts)  # (as judge)
        k_out, f_out = extrema.rows() if want else NO_EXTREMA[2:]
        (status, tau_e, hit, t_new, next_sample, written, within, times, s_tau, s_out, g_tau,
         g_Q, x, theta5, work, slopes, n, coef, stacked, power) = kernels.run_segment(
            plan.data.fused_constants(), self.fused_constants(plan.mdl),
            plan.fused_arguments(t_seg, origin[2], want, judge,
                                 plan.data.template(False).block_offsets(origin[1]), buffer.n,
                                 self.samples.next, plan.start.hook_const,
                                 plan.context.failed),
            buffer.arrays_tuple, k_out, f_out)
        plan.adopt(coef, stacked, power)
        if status < 0:
            return None
        self.samples.next = next_sample
        found = (tau_e, plan.functions_hit(hit)) if status else None
        # (the first instant beyond a limit, where the kernel found one)
        beyond = [] if within else self.judge(plan, t0, [(g_tau, g_Q)], facts)
        if written:
            buffer.n += times.size
        else:  # (more samples than the arrays have room for: grown there)
            plan.telemetry_into(times, plan.samples(s_tau, s_out), buffer)
        plan.commit_values(x, float(theta5), work, t_new - t0)  # (as SegmentPlan.finish)
        if want:
            extrema.add(plan, t0, t_new - t0, n, slopes)
        return SegmentDone(t_new, found, None, None, beyond)

    def judge(self, plan: SegmentPlan, t0: float, grid_q, facts) -> list:
        """Overload and overspeed on the segment's event grid (outcomes.first_beyond_limits)."""
        if "overload" in facts and "runaway" in facts:
            return []
        return first_beyond_limits(grid_q, t0, facts, plan.mdl.shaft_names, self.limits)

    def watched_in_reach(self, plan: SegmentPlan) -> list:
        """The watched rope lengths (outcomes.watched_lengths) the segment can reach: none
        where the drum is held; on a taut rope, those in its band (the refresh events keep
        the elastic length inside it)."""
        if not plan.drum_free:
            return []
        watched = self.watched
        if plan.taut:
            lo, hi = plan.context.rope.free_lengths_in_band(plan.mdl.l_d)
            watched = [w for w in watched if lo <= w[0] <= hi]
        return watched

    def failed_brakes(self, mdl) -> np.ndarray:
        """Which of the crane model's brakes are failed (B,) (kept while the model's brakes
        are the same: a brake fault gives the simulator a new model, Brakes.sync)."""
        if self.failed_of is not mdl.brakes:
            self.failed_of = mdl.brakes
            self.failed = np.array([bk.failed for bk in mdl.brakes], dtype=bool)
        return self.failed

    def fused_constants(self, mdl) -> tuple:
        """kernels.run_segment's constants of this simulator (kept from the first
        segment's crane model; those of the model that a brake fault can change are the
        segment's, SegmentPlan.fused_arguments)."""
        if self.run_constants is None:
            grid = self.grid
            self.run_constants = tuple(boundary.pack_run(  # (a plain tuple: run_segment)
                model=mdl, output_index=self.assembly.output_index, limits=self.limits,
                grid_origin=grid.origin(grid.start), event_step=grid.event_step,
                chunking=(FIRST_CHUNK_POINTS, CHUNK_GROWTH, CHUNK_POINTS),
                sample_start=grid.start, dt=1.0 / grid.rate,
                shaft_q=self.shaft_q[mdl.drum], shaft_w=self.shaft_w[mdl.drum],
                twist_to_angle=self.assembly.twist_to_angle, brake_codes=BRAKE_CODES,
                telemetry_constants=self.assembly.kernel_constants, poly5=POLY, block=BLOCK,
                xtol=ROOT_XTOL, simultaneous=SIMULTANEOUS))
        return self.run_constants


def at_any(t: float, times: list) -> bool:
    """Whether t is one of ``times`` (within time_tolerance(t))."""
    tol = time_tolerance(t)
    return any(abs(t - tb) <= tol for tb in times)
