"""One segment of constant mode: what is evaluated between two events.

:class:`SegmentPlan` adds to a mode's :class:`~crane_brake_sim.numerics.modes.ModeData`
(the modal system, the output and event-function rows, cached per mode) the segment's
start state and forcing and evaluates everything on a time grid in one pass.
The simulator gives a plan its :class:`SegmentStart` (named values, no simulator); the plan
leaves the state at the segment's end in ``plan.end`` (a :class:`SegmentEnd`) for the
simulator to apply.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..model.crane import CraneModel
from .drive import DRIVE_EVENT_KINDS, DriveControl
from . import boundary, kernels
from .events import ROOT_XTOL, STUCK
from .modal import Program, Segment
from .modes import ModeData
from .rope import RopeState
from .telemetry import BRAKE_CODES, TelemetryAssembly


# SegmentPlan.finish without extrema: empty grid values and outputs of the kernel's types
NO_EXTREMA = (np.zeros(0), np.zeros((0, 1)), np.zeros((2, 1), dtype=np.intp), np.zeros((6, 2, 1)))
REFINE_POINTS = 17  # points across a candidate's bracket of two event-grid steps (0.4 ms)


class SegmentContext(NamedTuple):
    """What every segment of a run shares, as the simulator has it (kept by it while its
    crane model, rope, drive and state log are the same: BrakingSimulator._segment_context)."""
    model: CraneModel
    rope: RopeState           # (its band's drum angles and length, for the refresh events)
    drive: DriveControl       # (its event polynomials)
    assembly: TelemetryAssembly
    drum_shaft_q: np.ndarray  # the shafts' torque on the drum: rows on the twists, speeds
    drum_shaft_w: np.ndarray
    state_log: list | None    # (BrakingSimulator.state_log)
    failed: np.ndarray        # which of the model's brakes are failed (B,), read only


class SegmentStart(NamedTuple):
    """What a segment starts from, as the simulator has it at t0 (BrakingSimulator.
    _segment_start)."""
    t0: float
    context: SegmentContext
    state: dict               # friction states by body (a copy): STUCK or the slip sign
    caps: dict                # (capacity, slope) of each working brake at t0, by body
    data: ModeData            # the mode's (modes.py)
    x0: np.ndarray            # the full state (a copy)
    theta5_0: float           # drum angle
    work0: np.ndarray         # each brake's friction work so far (a copy)
    phase_code: int
    forcing: tuple            # (b0, b1) on the kept states
    hook_const: float         # hook height = N_d a + r theta5 - delta + hook_const


class SegmentEnd(NamedTuple):
    """The state at a segment's end, which the simulator makes its own."""
    x: np.ndarray
    theta5: float
    work: np.ndarray


class SegmentPlan:
    """Everything evaluated on one segment of constant mode, in one pass per time grid.

    Level-0 functionals: the kept states and the event functions; level 1: the drum angle,
    the slipping brakes' angles and the event functions' integral parts; level 2: the
    brakes' angle integrals during a capacity ramp (for the exact friction work).
    """

    def __init__(self, start: SegmentStart):
        self.start = start
        self.context = context = start.context
        self.mdl = context.model
        self.t0 = start.t0
        self.state = start.state
        # (capacity, slope) of each working brake at the segment's start: fixed for the
        # segment (the capacity is linear between breakpoints, which end segments)
        self.caps = caps = start.caps
        self.data = data = start.data
        self.keep, self.taut, self.T_row, self.drum_free = data.keep, data.taut, data.T_row, data.drum_free
        self.x0 = start.x0
        self.theta5_0 = start.theta5_0
        self.work0 = start.work0
        self.phase_code = start.phase_code
        self.seg_forcing = start.forcing
        self.end: SegmentEnd | None = None  # (the commit: the state at the segment's end)
        self._seg = None  # (the modal start state and forcing: seg, when first needed)
        self._fused = None  # (or kernels.run_segment's coefficients: adopt)
        self.funcs = data.funcs
        self.n_events = len(data.funcs)
        self.W_state, self.W_ev0, self.W_l1, self.W_ev1, self.W_l2 = (
            data.W_state, data.W_ev0, data.W_l1, data.W_ev1, data.W_l2)
        self.n_l1 = data.n_l1
        self.W_l1_kept = data.W_l1_kept
        self.P = self._polynomials(caps)
        self.program = None

    def per_brake(self) -> tuple:
        """Per brake: slip state, capacity and slope at the segment's start (boundary.
        brake_arrays; the same arrays at every call: fixed for the segment, read only)."""
        arrays = self.__dict__.get("_per_brake")
        if arrays is None:
            arrays = self._per_brake = boundary.brake_arrays(
                self.context.assembly.brake_bodies, self.state, self.caps)
        return arrays

    def _brake_parts(self) -> tuple:
        """kernels.brake_columns of the segment: (s, cap0, slope) of the slipping brakes,
        the telemetry's (capacity, slope, stuck) columns, the quantities' polynomial parts."""
        parts = self.__dict__.get("_parts")
        if parts is None:
            mdl = self.mdl
            states, cap, slope = self.per_brake()
            parts = self._parts = kernels.brake_columns(
                states, cap, slope, self.context.failed, mdl.m - 1, float(mdl.i_g),
                len(self.data.quantity_rows()[0]))
        return parts

    @property
    def seg(self) -> Segment:
        """The segment's start state and forcing in modal coordinates."""
        if self._seg is None:
            if self._fused is not None:  # (computed by kernels.run_segment)
                self._seg = Segment.from_coefficients(self.data.modal, self._fused[0])
            else:
                b0, b1 = self.seg_forcing
                self._seg = Segment(self.data.modal, self.x0[self.keep], b0, b1)
        return self._seg

    def fused_arguments(self, t_seg: float, j_seg: int, want: bool, judge: bool,
                        offsets: np.ndarray, row0: int, next_sample: int, hook_const: float,
                        failed: np.ndarray) -> tuple:
        """kernels.run_segment's inputs of this segment (boundary.SegmentInputs' fields, as
        a plain tuple): up to t_seg, its first event grid
        point j_seg, the extrema wanted, the outcome limits to check, the event grid's
        block offsets, the first free row of the advance_to's Telemetry arrays, the next
        sample's number, the hook position's constant, which brakes are failed."""
        return boundary.pack_segment(  # (a plain tuple: kernels.run_segment)
            t0=self.t0, t_seg=t_seg, j_seg=j_seg, next_sample=next_sample, want=want,
            judge=judge, x0=self.x0, forcing=self.seg_forcing, sign=self.sign, P=self.P,
            theta5_0=self.theta5_0, work0=self.work0, per_brake=self.per_brake(),
            hook_const=hook_const, phase_code=self.phase_code,
            drum_state=self.state[self.mdl.drum], offsets=offsets, row0=row0, failed=failed)

    def functions_hit(self, hit: np.ndarray) -> list:
        """The event functions a compiled scan found crossing (``hit``: bool per function)."""
        return [f for f, on in zip(self.funcs, hit.tolist()) if on]

    def adopt(self, coef: np.ndarray, stacked: np.ndarray, power: np.ndarray) -> None:
        """The modal coefficients (z0, beta0, beta1, p0, p1, c), the program's stacked
        coefficients and the slipping brakes' (s, cap0, slope) rows (:meth:`power_brakes`)
        as kernels.run_segment computed them."""
        self._fused = (coef, stacked)  # (seg and _program() made of them when needed)
        self._power = (power[0], power[1], power[2])

    def _polynomials(self, caps) -> np.ndarray:
        """Per-segment parts of the event functions: p0 + p1 tau + p2 tau^2, (F, 3); and the
        sign of the zero-speed functions (which depends on the slip direction)."""
        start, mdl, x0, data = self.start, self.mdl, self.x0, self.data
        P = np.zeros((self.n_events, 3))
        self.sign = np.empty(self.n_events)
        self.sign.fill(1.0)  # (np.ones is Python code: 1.5 us, one per segment)
        for row, body in data.capacity_rows:
            cap, slope = caps[body]
            P[row, 0], P[row, 1] = -cap, -slope
        for row, body in data.speed_rows:
            self.sign[row] = -self.state[body]
        if not data.other_funcs:
            return P
        d0, v0, a0 = x0[mdl.idelta], x0[mdl.ivq], x0[mdl.ia]
        band = None  # (the rope band's drum angles, where a refresh function needs them)
        for f in data.other_funcs:
            if f.kind in ("refresh_shorter", "refresh_longer"):
                shorter, longer = band = band or start.context.rope.band_angles()
                if f.kind == "refresh_shorter":
                    P[f.row, 0] = -(shorter - self.theta5_0)
                else:
                    P[f.row, 0] = longer - self.theta5_0
            elif f.kind == "taut_elongation":
                P[f.row] = (d0 - mdl.N_d @ a0, -v0, mdl.g / 2.0)
            elif f.kind == "loose":
                P[f.row] = (-(d0 - mdl.N_d @ a0), v0, -mdl.g / 2.0)
            elif f.kind == "taut_tension":
                P[f.row] = (mdl.k_w * (d0 - mdl.N_d @ a0) - mdl.c_w * v0,
                            -mdl.k_w * v0 + mdl.c_w * mdl.g, mdl.k_w * mdl.g / 2.0)
            elif f.kind in DRIVE_EVENT_KINDS:
                P[f.row] = start.context.drive.event_polynomial(f, self.t0, x0, self.theta5_0)
        return P

    # ---------------------------------------------------------------- exact extrema

    def end_values(self) -> tuple[np.ndarray, np.ndarray]:
        """The quantity columns (ExactExtrema's) at the segment's start and end and their
        time derivatives there, (2, Q) each, from the states there (the start state and the
        state committed at the end): no evaluation of the solution; one compiled call."""
        U, UA = self.data.quantity_rows()
        X = np.empty((2, self.keep.size))
        X[0], X[1] = self.x0[self.keep], self.x_end[self.keep]
        b0, b1 = self.seg_forcing
        s, cap0, slope = self.power_brakes()
        return kernels.end_values(X, U, UA, b0, b1, self.tau_end, self._quantity_poly(),
                                  self.power_columns()[0], s, cap0, slope)

    def _quantity_poly(self) -> np.ndarray:
        """The parts of the quantity columns that are polynomials in tau, not functionals
        of the state, (Q, 3): a slipping brake's torque -s cap(tau) / i_g
        (kernels.brake_columns), the payload's speed in free flight v0 - g tau."""
        poly = self.__dict__.get("_qpoly")
        if poly is None:
            poly = self._brake_parts()[6]
            if not self.taut:  # free flight: v = v0 - g t
                poly = poly.copy()
                poly[-1, :2] = (self.x0[self.mdl.ivq], -self.mdl.g)
            self._qpoly = poly
        return poly

    def power_columns(self) -> tuple[int, int]:
        """The quantity columns [first, end) that are friction powers p = s cap(t) w(t) of
        the brakes (the quantity rows give their drum speeds w)."""
        S, B = self.mdl.m - 1, len(self.mdl.brakes)
        return S + 2 + B, S + 2 + 2 * B

    def power_brakes(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per brake: the slip direction s (0 for a failed or stuck brake, whose friction
        power is 0), the capacity at the segment's start and its slope (kernels.
        brake_columns, or run_segment's; the same arrays at every call: fixed for the
        segment, read only)."""
        power = self.__dict__.get("_power")
        return power if power is not None else self._brake_parts()[:3]

    def evaluate(self, tau: np.ndarray, step: float | None = None) -> dict:
        """Outputs (not the full state, unless the state is logged), events, integrals;
        ``step``: see :meth:`~crane_brake_sim.numerics.modal.Program.__call__`."""
        tau = np.asarray(tau, float)
        Y, G, L1, L2, *X = self._program()(tau, step)
        ev = {"tau": tau, "y": Y, "events": G, "l1": L1, "l2": L2}
        if X:
            ev["x"] = X[0]
        return ev

    def scan(self, start: float, h: float, j_seg: int, t_from: float, t_to: float,
             prev: np.ndarray):
        """The event grid of step h in (t_from, t_to] evaluated and scanned in one
        compiled call (modal.Program.scan): (grid, tau, the evaluate() dict, the first
        crossing row or None, the crossing event functions, the grid index of grid[0])."""
        grid, tau, (Y, G, L1, L2, *X), first, cols, j0 = self._program().scan(
            start, h, j_seg, self.t0, t_from, t_to, self.data.EVENTS, prev)
        ev = {"tau": tau, "y": Y, "events": G, "l1": L1, "l2": L2}
        if X:
            ev["x"] = X[0]
        return grid, tau, ev, (None if first < 0 else first), np.flatnonzero(cols), j0

    def samples(self, tau: np.ndarray, out: np.ndarray) -> dict:
        """The evaluate() dict, less the event functions, of the rows ``out`` (F, K) of
        every request at times tau (kernels.scan_segment's samples)."""
        o = self._program().template.offsets
        Y, _, L1, L2, *X = (out[o[i]:o[i + 1]].T for i in range(len(o) - 1))
        ev = {"tau": tau, "y": Y, "l1": L1, "l2": L2}
        if X:
            ev["x"] = X[0]
        return ev

    def bound_program(self) -> Program:
        """The segment's program (modal.Program: its requests bound to this segment)."""
        return self._program()

    def program_rows(self) -> tuple:
        """The program's stacked coefficients and its template's eigenvalues and number of
        real ones (what the extrema's refinement packs), without binding a Program where
        kernels.run_segment computed them."""
        if self.program is None and self._fused is not None:
            tp = self.data.template(False)
            return self._fused[1], tp.lam, tp.nr
        program = self._program()
        return program.stacked, program.template.lam, program.template.nr

    def _program(self):
        if self.program is None and self._fused is not None:
            self.program = Program.from_stacked(self.data.template(False), self._fused[1])
        if self.program is None:
            data = self.data
            tp = data.template(self.context.state_log is not None)
            # event functions: sign * (W_ev0 z + W_ev1 int z) + P(tau)
            scale, extra = kernels.program_parts(
                tp.F, data.n_out, self._quantity_poly(), int(tp.offsets[data.EVENTS]),
                int(tp.offsets[data.EVENTS + 1]), self.sign, self.P)
            self.program = tp.bind(self.seg, scale, extra)
        return self.program

    def evaluate_point(self, tau: float) -> dict:
        """Same as evaluate() at a single time, without the (K, M) machinery."""
        seg, sys_ = self.seg, self.seg.system
        x, l1, l2 = kernels.point_values(sys_.lam, seg.c, seg.p0, seg.p1, sys_.inv,
                                         sys_.zero_array, seg.z0, seg.beta0, seg.beta1,
                                         float(tau), self.W_state, self.W_l1_kept, self.W_l2)
        return {"tau": np.array([tau]), "x": x[None, :], "l1": l1[None, :], "l2": l2[None, :]}

    def events_at(self, tau: float) -> np.ndarray:
        """The event functions at one time, (F,); at the start from the start state (the
        integral parts vanish there), without the closed form."""
        if tau == 0.0:
            return self.sign * (self.data.R0 @ self.x0[self.keep]) + self.P[:, 0]
        return self._program().point_function(self.data.EVENTS)(tau)[0]

    def event_root(self, col: int, a: float, b: float, fa: float, fb: float) -> float:
        """Root of event function ``col`` in [a, b] from the grid values fa <= 0 < fb
        (kernels.column_root: events.locate_root's iteration, compiled)."""
        return self._program().column_root(self.data.EVENTS, col, a, b, fa, fb, ROOT_XTOL)

    def _brake_columns(self):
        """Per brake (B,): capacity and slope at the segment's start (0 for a failed one),
        and which are failed and which stuck: the telemetry's capacity and state columns
        (kernels.brake_columns; read only)."""
        parts = self._brake_parts()
        return parts[3], parts[4], self.context.failed, parts[5]

    def _angle_and_work(self, ev: dict):
        """Drum angle (K,) and cumulative friction work of each brake (K, B)
        (kernels.friction_works)."""
        tau = ev["tau"]
        K = tau.size
        theta5 = self.theta5_0 + ev["l1"][:, 0] if self.drum_free else np.full(K, self.theta5_0)
        work = kernels.friction_works(
            np.ascontiguousarray(ev["l1"].T), np.ascontiguousarray(ev["l2"].T),
            np.ascontiguousarray(tau, dtype=float), self.work0, self.work_array())
        return theta5, work

    def _slack_payload(self, tau, theta5, Nd_a):
        """Hook speed and rope elongation while the rope is slack (free flight)."""
        mdl, x0 = self.mdl, self.x0
        v0 = x0[mdl.ivq]
        vq = v0 - mdl.g * tau
        delta = (x0[mdl.idelta] + Nd_a - mdl.N_d @ x0[mdl.ia] + mdl.r * (theta5 - self.theta5_0)
                 - (v0 * tau - mdl.g * tau ** 2 / 2))
        return vq, delta

    def full(self, ev: dict):
        """Full states (K, N) where ``ev`` has them, drum angle and friction work."""
        mdl = self.mdl
        tau = ev["tau"]
        X = np.zeros((tau.size, mdl.size))
        X[:, mdl.iint] = self.x0[mdl.iint]  # the drive's integrator, where held (not kept)
        X[:, self.keep] = ev["x"]
        theta5, work = self._angle_and_work(ev)
        if not self.taut:
            X[:, mdl.ivq], X[:, mdl.idelta] = self._slack_payload(tau, theta5, X[:, mdl.ia] @ mdl.N_d)
        return X, theta5, work

    def commit_end(self, tau: float) -> None:
        """:meth:`commit` of :meth:`evaluate_point` (tau): a slack rope's segment end (a
        taut rope's segment ends in :meth:`finish`, one compiled call)."""
        self.commit(self.evaluate_point(tau))

    def finish(self, tau: float, extrema: tuple | None):
        """:meth:`commit_end` of a taut rope, and where ``extrema`` =
        (grid instants, grid quantities, index and value outputs) is given, the segment's
        extrema over its grid and ends into the outputs (kernels.finish_segment). Returns
        the quantities' slopes at both ends and the number of extremum points (0 without
        ``extrema``)."""
        mdl, seg, sys_ = self.mdl, self.seg, self.seg.system
        U, UA = self.data.quantity_rows()
        b0, b1 = self.seg_forcing
        s, cap0, slope = self.power_brakes()
        g_tau, g_Q, k_out, f_out = extrema if extrema is not None else NO_EXTREMA
        x, theta5, work, slopes, n = kernels.finish_segment(
            sys_.lam, seg.c, seg.p0, seg.p1, sys_.inv, sys_.zero_array, seg.z0, seg.beta0,
            seg.beta1, float(tau), self.W_state, self.W_l1_kept, self.W_l2, self.keep,
            self.x0, mdl.iint, self.theta5_0, self.drum_free, self.work0, self.work_array(),
            extrema is not None, U, UA, b0, b1, self._quantity_poly(), self.power_columns()[0],
            s, cap0, slope, g_tau, g_Q, k_out, f_out)
        self.commit_values(x, float(theta5), work, float(tau))
        return slopes, n

    def commit_values(self, x: np.ndarray, theta5: float, work: np.ndarray, tau: float) -> None:
        """The state x, drum angle and friction work at tau, the segment's end: ``end``
        (which the simulator makes its current state; x_end keeps a copy of x)."""
        self.x_end, self.tau_end = x.copy(), tau
        self.end = SegmentEnd(x, theta5, work)

    def work_array(self) -> np.ndarray:
        """The friction work terms (brake, s, cap, slope, level-1 row, level-2 row or -1)
        as a (terms, 6) float array (kernels.work_terms)."""
        arr = self.__dict__.get("_work_array")
        if arr is None:
            states, cap, slope = self.per_brake()
            arr = self._work_array = kernels.work_terms(self.data.work_row_array, states,
                                                        cap, slope)
        return arr

    def commit(self, ev: dict) -> None:
        """:meth:`commit_values` of the state at the (single) time in ``ev`` (as
        :meth:`full` at that time, on scalars)."""
        mdl = self.mdl
        tau = float(ev["tau"][0])
        l1, l2 = ev["l1"][0], ev["l2"][0]
        x = np.zeros(mdl.size)
        x[mdl.iint] = self.x0[mdl.iint]  # the drive's integrator, where held (not kept)
        x[self.keep] = ev["x"][0]
        theta5 = self.theta5_0 + float(l1[0]) if self.drum_free else self.theta5_0
        work = kernels.friction_works(
            np.ascontiguousarray(l1, dtype=float).reshape(-1, 1),
            np.ascontiguousarray(l2, dtype=float).reshape(-1, 1), np.full(1, tau), self.work0,
            self.work_array())[0]
        if not self.taut:
            x[mdl.ivq], x[mdl.idelta] = self._slack_payload(tau, theta5, x[mdl.ia] @ mdl.N_d)
        self.commit_values(x, float(theta5), work, tau)

    def telemetry(self, times: np.ndarray, ev: dict):
        """The block's samples as a raw block (telemetry.RawBlock: a slack rope's or a
        logged state's; telemetry_into writes a taut rope's)."""
        start, mdl = self.start, self.mdl
        tau = ev["tau"]
        Y = ev["y"]
        o = start.context.assembly.output_index
        theta5, work = self._angle_and_work(ev)
        q, w = Y[:, o["q"]], Y[:, o["w"]]
        Nd_a, Nd_ad, moment = Y[:, o["Nd_a"]], Y[:, o["Nd_ad"]], Y[:, o["moment"]]
        # the quantity rows (after the outputs): rope force, brake torques (ModeData.quantity_rows)
        S, B = mdl.m - 1, len(mdl.brakes)
        quantity = Y[:, self.data.n_out:]
        if self.taut:
            vq, delta = Y[:, o["vq"]], Y[:, o["delta"]]
            T = quantity[:, S]
        else:
            vq, delta = self._slack_payload(tau, theta5, Nd_a)
            T = np.zeros(tau.size)
        if start.context.state_log is not None:
            X, _, _ = self.full(ev)
            start.context.state_log.append((times.copy(), X, theta5.copy(), self.taut,
                                            start.context.rope.band_length))
        hook = Nd_a + mdl.r * theta5 - delta + start.hook_const  # (as kernels.telemetry_into)
        c = np.ascontiguousarray
        q, w, T = c(q, dtype=float), c(w, dtype=float), c(T, dtype=float)
        resist = np.empty(T.size)
        kernels.resistance_into(
            resist, 0, self.state[mdl.drum] == STUCK, float(self.state[mdl.drum]), mdl.eta,
            mdl.r, T, c(q.T), 0, c(w.T), 0, start.context.drum_shaft_q,
            start.context.drum_shaft_w)
        cap0, slope, failed, stuck = self._brake_columns()
        # brake torques: the quantity columns on the high-speed side, times i_g (drum axis)
        return self.context.assembly.raw_block(
            times, q, w, vq, moment, theta5, hook, T, resist, quantity[:, S + 2:S + 2 + B],
            mdl.i_g, (cap0, slope, self.t0, failed, stuck), work, self.phase_code)

    def telemetry_into(self, times: np.ndarray, ev: dict, buffer) -> None:
        """:meth:`telemetry` of a taut rope made into the Telemetry's arrays in the next
        rows of ``buffer`` (telemetry.TelemetryBuffer), in one call (kernels.telemetry_into;
        :meth:`telemetry` makes a slack rope's samples and a logged state's)."""
        K = times.size
        row = buffer.room(K)
        kernels.telemetry_into(*self._telemetry_arguments(times, ev), row,
                               *self.context.assembly.kernel_constants, *buffer.arrays)
        buffer.n += K

    def _telemetry_arguments(self, times: np.ndarray, ev: dict) -> tuple:
        """kernels.telemetry_into's arguments before its row, for the samples ``ev`` at
        ``times``."""
        start, mdl = self.start, self.mdl
        o = start.context.assembly.output_index
        S, B = mdl.m - 1, len(mdl.brakes)
        cap0, slope, failed, stuck = self._brake_columns()
        idx = np.array([o["q"].start, o["q"].stop, o["w"].start, o["w"].stop, o["vq"],
                        o["delta"], o["Nd_a"], o["moment"], self.data.n_out, S, B,
                        self.drum_free, self.state[mdl.drum] == STUCK, self.phase_code])
        fpar = np.array([self.theta5_0, start.hook_const, mdl.r, mdl.i_g, self.t0, mdl.eta,
                         float(self.state[mdl.drum])])
        return (np.ascontiguousarray(times, dtype=float), np.ascontiguousarray(ev["tau"]),
                np.ascontiguousarray(ev["y"].T), np.ascontiguousarray(ev["l1"].T),
                np.ascontiguousarray(ev["l2"].T), idx, fpar, self.work0, self.work_array(),
                cap0, slope, failed, stuck, self.context.drum_shaft_q,
                self.context.drum_shaft_w, self.context.assembly.twist_to_angle, BRAKE_CODES)
