"""Event-driven simulation of the emergency stop: exact piecewise-linear solution.

Between two events the crane is a linear time-invariant system with polynomial forcing
(brake capacities ramp linearly, the motor torque is constant), solved exactly in its
eigenbasis (:mod:`crane_brake_sim.numerics.modal`) and evaluated on whole vectors of
sample times at once. The non-smooth parts switch the linear system at events that are
located in time by root finding on the exact solution:

* a brake drum (or J5 held by the mechanism's resistance) reaching zero speed: it sticks
  if the torque needed to hold it is within the capacity, otherwise it reverses;
* a stuck body breaking loose when the holding torque reaches the capacity;
* the rope going slack (tension reaches zero) and taut again;
* the resistance torque's sign following J5's direction;
* capacity-profile breakpoints (t_bs, t_bs + t_ba) and the emergency stop itself;
* the rope's elastic length l + 2 l_d leaving a band of relative width
  ``simulation.rope_length_tolerance`` (the rope stiffness k_w / (l + 2 l_d) is refreshed).

Event functions are sampled on a grid no coarser than ``simulation.event_step_s`` and
every sign change is refined by a safeguarded Newton iteration to 1e-12 s (events.py);
one segment of constant mode is evaluated by segment.py.

The simulation clock is absolute (the node's clock); the paper's t = 0 is the stop.
"""
from __future__ import annotations

from collections import OrderedDict, deque
from dataclasses import dataclass

import numpy as np

from ..model.crane import CraneModel
from ..model.parameters import Config
from ..model.telemetry import (BRAKE_FAILED, BRAKE_OPEN, PHASE_BRAKING, PHASE_HELD,
                               PHASE_NAMES, PHASE_RUNNING, Event, ExactExtrema, Telemetry)
from .events import SLACK_LOOSE, SLACK_STRETCHED, STUCK, first_crossing, locate_root
from .modal import ModalSystem
from .run_length import MAX_DURATION_S, SETTLE_S
from .segment import SegmentPlan

_SIMULTANEOUS = 1e-10   # s: events closer than this are handled together
_CHUNK_POINTS = 4000    # grid points evaluated at once, at most
_FIRST_CHUNK_POINTS = 256  # a segment starts with this many grid points ...
_CHUNK_GROWTH = 4       # ... and grows by this factor while no event shows up
_CHATTER_EVENTS = 500   # this many switching events ...
_CHATTER_WINDOW = 1e-3  # ... within this time (s) is reported as chattering


def _time_tolerance(t: float) -> float:
    """How far apart two clock times near t may be and still be the same instant: 1e-12 s,
    or a few roundings of t where the clock reads more than about 500 s (a long node run)."""
    return 1e-12 + _EIGHT_EPS * abs(t)


_EIGHT_EPS = 8.0 * float(np.finfo(float).eps)


# What one friction/rope mode of a crane needs (segment.ModeData: its eigendecomposition, the
# output, event and quantity rows) is the same in every run of that crane that stops at the
# same rope length: kept across runs in this process (a HIL rig resetting the same crane, a
# study repeating a scenario), the most recently used first, at most this many modes.
_MODE_CACHE: "OrderedDict" = OrderedDict()
_MODE_CACHE_SIZE = 256
# keys that do not enter the modes' matrices (run length, output rates, recording)
_NOT_IN_MODES = ("simulation.duration_s", "simulation.pre_stop_s", "simulation.sample_rate_hz",
                 "simulation.event_step_s", "publish_rate_hz", "status_rate_hz", "record",
                 "record_dir")


def clear_mode_cache() -> None:
    """Forget the modes kept across runs (benchmarks measure runs from nothing with it)."""
    _MODE_CACHE.clear()


def cached_mode(key, build):
    """The process-wide ModeData of ``key`` (crane, stop length, mode), built if missing."""
    data = _MODE_CACHE.get(key)
    if data is None:
        data = build()
        _MODE_CACHE[key] = data
        if len(_MODE_CACHE) > _MODE_CACHE_SIZE:
            _MODE_CACHE.popitem(last=False)
    else:
        _MODE_CACHE.move_to_end(key)
    return data


class SimulationError(RuntimeError):
    """The simulation cannot continue (e.g. chattering between friction states)."""


@dataclass
class SimulationResult:
    telemetry: Telemetry
    events: list
    summary: dict
    config: Config


class BrakingSimulator:
    """The crane from steady motion through the emergency stop to holding the load.

    Parameters
    ----------
    config : validated configuration.
    sample_rate_hz : output sample rate (default ``config.simulation.sample_rate_hz``).
    start_time_s : simulation time at which the steady motion starts.
    """

    def __init__(self, config: Config, sample_rate_hz: float | None = None,
                 start_time_s: float = 0.0):
        self.config = config
        self.model = mdl = CraneModel(config)
        self.sample_rate_hz = float(sample_rate_hz or config.simulation.sample_rate_hz)
        self.start_time_s = float(start_time_s)
        self.time_s = self.start_time_s
        self.stop_time_s: float | None = None
        self.stop_source = ""
        self._events: list[Event] = []
        self._new_events: list[Event] = []
        self._next_sample = 0
        self._systems: dict = {}
        self._modes: dict = {}
        self._recent_switches: deque = deque(maxlen=_CHATTER_EVENTS)
        self._tol = config.simulation.rope_length_tolerance
        self._event_step = config.simulation.event_step_s
        self.phase_code = PHASE_RUNNING
        # steady motion before the stop
        self._x_run, self._motor_torque, _ = mdl.steady_state(config.rope_length_m)
        self._w0 = mdl.omega_0
        self._limit_time = self._limit_switch_time()
        # friction elements: working brakes and the resistance on J5
        self._brake_of_body = {bk.body: bk for bk in mdl.brakes if not bk.failed}
        self._friction_bodies = sorted(set(self._brake_of_body) | {mdl.drum})
        self._work = np.zeros(len(mdl.brakes))
        # set to a list to keep (times, full states, drum angle) of every braking sample:
        # for energy checks and debugging, not needed for the outputs
        self.state_log: list | None = None
        self._brake_names = tuple(b.name for b in mdl.brakes)
        self._output_rows, self._output_index = self._outputs()
        self._shaft_q = mdl._shaft_rows[:, mdl.iq]
        # theta_b - theta_5 as a sum of twists: (m-1, m)
        self._twist_to_angle = np.zeros((mdl.m - 1, mdl.m))
        for b in range(mdl.m):
            for s in range(min(b, mdl.drum), max(b, mdl.drum)):
                self._twist_to_angle[s, b] = 1.0 if b < mdl.drum else -1.0
        self._shaft_w = mdl._shaft_rows[:, mdl.iw]
        self._own_shaft = np.array([1.0 if name == "J5" else mdl.i_g for name in mdl.body_names])

    # ------------------------------------------------------------------ public API

    @property
    def phase(self) -> str:
        return PHASE_NAMES[self.phase_code]

    @property
    def stopped(self) -> bool:
        """True once an emergency stop has been accepted, applied or not yet.

        :meth:`trigger_emergency_stop` only schedules the stop (``stop_time_s`` stays None
        until :meth:`advance_to` reaches it); a copy handed elsewhere before that keeps the
        stop pending. The limit switch counts once it has been crossed.
        """
        return self.stop_time_s is not None or self._pending_stop is not None

    @property
    def limit_switch_time_s(self) -> float | None:
        """When the limit switch stops the steady motion (None: never, no motion)."""
        return self._limit_time

    @property
    def held_since_s(self) -> float | None:
        """Since when every working brake has held its drum (None: not held now)."""
        if self.phase_code != PHASE_HELD:
            return None
        return next((e.time_s for e in reversed(self._events) if e.kind == "held"), None)

    @property
    def events(self) -> list[Event]:
        return list(self._events)

    def pop_events(self) -> list[Event]:
        new, self._new_events = self._new_events, []
        return new

    def trigger_emergency_stop(self, t_s: float, source: str = "") -> Event | None:
        """Cut the motor and release the brake actuators at time ``t_s``.

        Returns the stop event, or None if the stop already happened (a repeated stop is
        harmless). A time earlier than the model time is applied at the model time and
        the event's detail says how late it was.
        """
        if self.stop_time_s is not None or self._pending_stop is not None:
            return None
        late = self.time_s - t_s
        t = max(t_s, self.time_s)
        if self._limit_time is not None and self._limit_time < t:
            return None  # the limit switch fires first; advance_to will apply it
        detail = f"source={source}" + (f", applied {late * 1e3:.3f} ms late" if late > 0 else "")
        self._pending_stop = (t, source, detail)
        return Event(t, "stop", source or "unknown", detail)

    def advance_to(self, t_end_s: float) -> Telemetry:
        """Advance the model to ``t_end_s``; the samples in (previous time, t_end_s]."""
        blocks = []
        while self.time_s < t_end_s - 1e-15:
            if self.stop_time_s is None:
                blocks.append(self._run_steady(t_end_s))
            else:
                blocks.append(self._run_braking(t_end_s))
        # (raw blocks, see _raw_block: one Telemetry of all of them)
        blocks = [b for b in blocks if b is not None and len(b[0])]
        tel = self._build_telemetry(blocks) if blocks else self._empty()
        if self.stop_time_s is not None:
            if tel.extrema is None:
                tel.extrema = ExactExtrema.empty()
            self._attach_extrema(tel)
        return tel

    # ------------------------------------------------------------------ sampling helpers

    def _sample_times(self, t_from: float, t_to: float) -> np.ndarray:
        """Sample instants in [next unsampled, t_to]; marks them as taken."""
        dt = 1.0 / self.sample_rate_hz
        k_last = int(np.floor((t_to - self.start_time_s) / dt + 1e-9))
        if k_last < self._next_sample:
            return np.empty(0)
        k = np.arange(self._next_sample, k_last + 1)
        self._next_sample = k_last + 1
        return self.start_time_s + k * dt

    def _empty(self) -> Telemetry:
        mdl = self.model
        B, S, R = len(mdl.brakes), mdl.m - 1, mdl.m
        z = lambda *shape: np.zeros((0,) + shape)
        return Telemetry(
            shaft_names=mdl.shaft_names, brake_names=tuple(b.name for b in mdl.brakes),
            body_names=mdl.body_names, time_s=z(), phase=np.zeros(0, np.int8),
            shaft_torque_Nm=z(S), brake_torque_Nm=z(B), brake_capacity_Nm=z(B),
            brake_angle_rad=z(B), brake_speed_rad_s=z(B), brake_state=np.zeros((0, B), np.int8),
            friction_power_W=z(B), friction_work_J=z(B), rope_force_N=z(), relative_rope_force=z(),
            girder_moment_Nm=z(), motor_speed_rpm=z(), hook_position_m=z(), hook_velocity_m_s=z(),
            rope_length_m=z(), resistance_torque_Nm=z(), body_angle_rad=z(R), body_speed_rad_s=z(R),
            stop_time_s=self.stop_time_s)

    def _outputs(self):
        """Rows y = O x of what the telemetry needs, and where each part sits in y."""
        mdl = self.model
        N = mdl.size
        rows, index = [], {}

        def add(name, block):
            block = np.atleast_2d(block)
            index[name] = slice(len(rows), len(rows) + block.shape[0]) if block.shape[0] > 1 or \
                name in ("q", "w") else len(rows)
            rows.extend(block)

        eye = np.eye(N)
        add("q", eye[mdl.iq])
        add("w", eye[mdl.iw])
        add("vq", eye[mdl.ivq])
        add("delta", eye[mdl.idelta])
        for name, vec, part in (("Nd_a", mdl.N_d, mdl.ia), ("Nd_ad", mdl.N_d, mdl.iad),
                                ("moment", mdl.moment_row, mdl.ia)):
            r = np.zeros(N)
            r[part] = vec
            add(name, r)
        return np.array(rows), index

    def _record(self, t: float, kind: str, subject: str, detail: str = "",
                data: dict | None = None) -> None:
        ev = Event(float(t), kind, subject, detail, data)
        self._events.append(ev)
        self._new_events.append(ev)

    # ------------------------------------------------------------------ steady motion

    _pending_stop: tuple | None = None

    def _limit_switch_time(self) -> float | None:
        mdl, rope = self.model, self.config.rope
        v = mdl.r * self._w0  # hook speed, + up; the free length shrinks at that rate
        if v > 0:
            return self.start_time_s + max(0.0, (self.config.rope_length_m
                                                 - rope.upper_limit_rope_length_m) / v)
        if v < 0:
            return self.start_time_s + max(0.0, (rope.lower_limit_rope_length_m
                                                 - self.config.rope_length_m) / -v)
        return None

    def _run_steady(self, t_end: float) -> tuple | None:
        stop = None
        if self._pending_stop is not None:
            stop = self._pending_stop
        if self._limit_time is not None and (stop is None or self._limit_time <= stop[0]):
            if self._limit_time <= t_end:
                which = "upper" if self._w0 > 0 else "lower"
                stop = (self._limit_time, "limit_switch", f"{which} limit switch")
        t_to = t_end if stop is None or stop[0] > t_end else stop[0]
        times = self._sample_times(self.time_s, t_to)
        block = self._steady_telemetry(times) if times.size else None
        self.time_s = t_to
        if stop is not None and stop[0] <= t_end:
            self._start_braking(*stop)
        return block

    def _steady_telemetry(self, times: np.ndarray) -> tuple:
        mdl = self.model
        K = times.size
        x = np.broadcast_to(self._x_run, (K, mdl.size))  # read-only view; the fields are copies
        theta5 = self._w0 * (times - self.start_time_s)
        hook = mdl.r * theta5
        T = np.full(K, mdl.m_Q * mdl.g)
        resist = -np.sign(self._w0) * (1.0 - mdl.eta) * mdl.r * T
        B = len(mdl.brakes)
        states = np.array([BRAKE_FAILED if bk.failed else BRAKE_OPEN for bk in mdl.brakes], np.int8)
        return self._raw_block(times, x[:, mdl.iq], x[:, mdl.iw], x[:, mdl.ivq],
                               x[:, mdl.ia] @ mdl.moment_row, theta5, hook, T, resist,
                               brake_torque=np.zeros((K, B)), capacity=np.zeros((K, B)),
                               states=np.tile(states, (K, 1)),
                               work=np.tile(self._work, (K, 1)),
                               phase=np.full(K, PHASE_RUNNING, np.int8))

    # ------------------------------------------------------------------ braking

    def _start_braking(self, t_stop: float, source: str, detail: str) -> None:
        mdl = self.model
        self._pending_stop = None
        self.stop_time_s = t_stop
        self.stop_source = source or "unknown"
        self.time_s = t_stop
        kind = "limit_switch" if source == "limit_switch" else "stop"
        theta5 = self._w0 * (t_stop - self.start_time_s)
        free_length = self.config.rope_length_m - mdl.r * theta5
        self._record(t_stop, kind, self.stop_source, detail,  # a stop's subject: its source
                     {"rope_length_m": free_length, "hook_position_m": mdl.r * theta5})
        x, _, _ = mdl.steady_state(free_length)
        # c_w for the rope length at the stop (the paper's reading; model notes, section 8):
        # the same 2 m stop brakes the same whether the hook was hoisted from 2 m or from 10 m.
        # No braking-phase system exists yet (they are built from here on).
        mdl.set_rope_damping_for(free_length)
        self._systems.clear()
        self._modes.clear()
        # the modes depend on the crane, the rope length at the stop and c_w (from it)
        self._crane_key = (tuple(sorted((k, v) for k, v in self.config.values.items()
                                        if k not in _NOT_IN_MODES)),
                           float(mdl.elastic_length(free_length)), float(mdl.c_w))
        self._x = x
        self._theta5 = theta5
        self._theta5_stop = theta5
        self._free_length_stop = free_length
        # hook height (relative to the run's start) = N_d a + r theta5 - delta + const
        self._hook_const = mdl.r * theta5 - (mdl.N_d @ x[mdl.ia] + mdl.r * theta5 - x[mdl.idelta])
        self._taut = True
        self._slack_watch = ""  # while slack: SLACK_STRETCHED or SLACK_LOOSE
        n_cols = len(ExactExtrema.column_names(mdl.shaft_names, self._brake_names))
        self._extreme_hi = np.full(n_cols, -np.inf)  # the run's exact extrema so far
        self._extreme_lo = np.full(n_cols, np.inf)
        # extrema found, not yet given to a sample: [(times, columns, values)]; and the
        # candidates to refine at the end of advance_to
        self._found_extrema: list = []
        self._candidates: list = []
        self._segment_values: list = []  # each segment's grid values until advance_to's end
        sign = int(np.sign(self._w0))
        self._state = {b: (sign if sign else STUCK) for b in self._friction_bodies}
        self._L_stop = mdl.elastic_length(free_length)
        self._bucket = 0
        self._breakpoints = sorted({t_stop + tb for bk in mdl.brakes for tb in bk.breakpoints()})
        self._motor_on = False
        self._drum_backward = False
        self._resolve_modes(t_stop, set())
        self._update_phase(t_stop)

    def _bucket_length(self, bucket: int) -> float:
        return self._L_stop * (1.0 + self._tol) ** bucket

    def _theta5_for_length(self, L_e: float) -> float:
        mdl = self.model
        return self._theta5_stop + (self._L_stop - L_e) / mdl.r

    def _current_length(self, theta5: float) -> float:
        mdl = self.model
        return self._L_stop - mdl.r * (theta5 - self._theta5_stop)

    def _system(self, key):
        sys_ = self._systems.get(key)
        if sys_ is None:
            taut, stuck, drum_sign, bucket, _watch = key
            mdl = self.model
            A, c = mdl.system(taut, stuck, drum_sign, self._bucket_length(bucket))
            keep = self._keep(taut, stuck)
            sys_ = (ModalSystem(A[np.ix_(keep, keep)]), A, c, keep)
            self._systems[key] = sys_
        return sys_

    def _keep(self, taut: bool, stuck: frozenset) -> np.ndarray:
        mdl = self.model
        drop = {mdl.w_index(j) for j in stuck}
        if not taut:
            drop |= {mdl.idelta, mdl.ivq}
        return np.array([i for i in range(mdl.size) if i not in drop])

    def _mode_key(self):
        stuck = frozenset(b for b, s in self._state.items() if s == STUCK)
        drum = self.model.drum
        drum_sign = 0 if (self._state[drum] == STUCK or not self._taut) else self._state[drum]
        return (self._taut, stuck, drum_sign, self._bucket if self._taut else 0,
                "" if self._taut else self._slack_watch)

    def _capacity(self, body: int, t: float) -> tuple[float, float]:
        """(capacity, slope) of the brake on ``body`` at time t (drum axis)."""
        bk = self._brake_of_body.get(body)
        if bk is None:
            return 0.0, 0.0
        ta = t - self.stop_time_s
        tol = _time_tolerance(t)
        for tb in bk.breakpoints():  # t_stop + t_bs - t_stop need not round to t_bs
            if abs(ta - tb) < tol:
                ta = tb
        return bk.capacity(ta), bk.capacity_slope(ta)

    def _forcing(self, t0: float, keep: np.ndarray, c: np.ndarray, caps: dict | None = None):
        """b0 + b1 tau on the kept states: gravity and slipping brakes' torques (``caps``:
        the brakes' (capacity, slope) at t0 where already known)."""
        mdl = self.model
        b0 = c.copy()
        b1 = np.zeros_like(c)
        for body, s in self._state.items():
            if s == STUCK or body not in self._brake_of_body:
                continue
            cap, slope = caps[body] if caps is not None else self._capacity(body, t0)
            wi = mdl.w_index(body)
            b0[wi] -= s * cap / mdl.J[body]
            b1[wi] -= s * slope / mdl.J[body]
        return b0[keep], b1[keep]

    def _torque_row(self, body: int, T_row: np.ndarray) -> np.ndarray:
        return self.model.body_torque_rows(T_row)[body]

    def _run_braking(self, t_end: float) -> tuple | None:
        """One segment of constant mode, from the model time to an event or ``t_end``."""
        t0 = self.time_s
        plan = SegmentPlan(self, t0)
        t_seg = t_end
        for tb in self._breakpoints:
            if tb > t0 + 1e-15:
                t_seg = min(t_seg, tb)
                break
        t_cur, found, n_points = t0, None, _FIRST_CHUNK_POINTS
        prev = None  # event functions at t_cur: the last grid row of the previous chunk
        pieces = []  # (sample times, evaluated outputs) of each chunk
        grid_q = []  # (tau, quantities) on the event grid, for the extrema
        while t_cur < t_seg - 1e-15 and found is None:
            # grow the chunk while no event shows up, so a short segment costs little
            t_chunk = min(t_seg, t_cur + n_points * self._event_step)
            n_points = min(_CHUNK_GROWTH * n_points, _CHUNK_POINTS)
            grid, tau = self._grid(t0, t_cur, t_chunk)
            ev = plan.evaluate(tau)
            if plan.n_events:
                G = ev["events"]
                if prev is None:  # the mode is consistent at t0: the functions are non-positive there
                    prev = np.minimum(plan.events_at(0.0), 0.0)
                # H row i is the grid point before grid[i] (row 0: the chunk's start)
                H = np.vstack([prev, G])
                first, cols = first_crossing(H)
                if first is not None:
                    ta = t_cur - t0 if first == 1 else tau[first - 2]
                    tb_ = tau[first - 1]
                    roots = [locate_root(plan.event_function(col), ta, tb_,
                                         H[first - 1, col], H[first, col]) for col in cols]
                    tau_e = min(roots)
                    found = (tau_e, [plan.funcs[c] for c, r in zip(cols, roots)
                                     if r - tau_e <= _SIMULTANEOUS])
                    t_chunk = t0 + tau_e
                prev = G[-1]
            valid = tau < t_chunk - t0 if found is not None else slice(None)
            grid_q.append((tau[valid], plan.grid_quantities(tau[valid], ev["y"][valid])))
            # samples of this chunk up to the chunk end (or the event)
            times = self._sample_times(t_cur, t_chunk)
            if times.size:
                idx = np.searchsorted(grid, times)
                idx = np.minimum(idx, grid.size - 1)
                exact = np.abs(grid[idx] - times) < _time_tolerance(t_chunk)
                if exact.all():
                    take = (slice(idx[0], idx[-1] + 1) if idx[-1] - idx[0] == idx.size - 1
                            else idx)  # batch: every grid point is a sample, no copy
                    sub = {k: v[take] for k, v in ev.items()}
                else:
                    sub = plan.evaluate(times - t0)
                pieces.append((times, sub))
            t_cur = t_chunk
        t_new = t_cur
        block = None  # built before the switch changes the rope band and hook constant
        if len(pieces) == 1:
            block = plan.telemetry(*pieces[0])
        elif pieces:
            times = np.concatenate([p[0] for p in pieces])
            ev = {k: np.concatenate([p[1][k] for p in pieces]) for k in pieces[0][1]}
            block = plan.telemetry(times, ev)
        plan.commit(plan.evaluate_point(t_new - t0))
        self._segment_extrema(plan, t0, t_new, grid_q)
        self.time_s = t_new
        if found is not None:
            self._switch(t_new, found[1])
        elif any(abs(t_new - tb) < 1e-15 for tb in self._breakpoints):
            self._record(t_new, "capacity", "brakes", "capacity profile breakpoint")
            self._resolve_modes(t_new, set())
            self._update_phase(t_new)
        return block

    # ------------------------------------------------------------------ exact extrema

    def _segment_extrema(self, plan: SegmentPlan, t0: float, t_end: float, grid_q) -> None:
        """Each quantity's largest and smallest value on the segment [t0, t_end], from its
        values on the event grid (spacing <= event_step_s) and at the segment's ends (an
        event, a breakpoint or the stop instant; values of this segment's mode).

        A grid extremum inside the segment, or an end whose grid neighbour is within a grid
        step's change of it, may hide the true extremum between grid points: it becomes a
        candidate, refined at the end of :meth:`advance_to` (:meth:`_refine_candidates`)
        if it can still beat the largest / smallest value found by then. The others are
        exact values and are recorded as they are. The segments of one advance_to are
        reduced together (:meth:`_grid_extrema`); here their values are collected."""
        tau_end = t_end - t0
        ends = np.array([0.0, tau_end])
        q_ends = plan.end_quantities()  # (from the states there)
        # the grid ends at the segment's end too: keep one of the two (distinct instants
        # around a grid maximum bracket a zero of the derivative); chunk by chunk, so that
        # only a chunk that has such a point is copied
        taus, vals = [ends[:1]], [q_ends[:1]]
        for g_tau, g_q in grid_q:
            inner = (g_tau > 0.0) & (g_tau < tau_end - 1e-15)
            if not inner.all():
                g_tau, g_q = g_tau[inner], g_q[inner]
            taus.append(g_tau)
            vals.append(g_q)
        taus.append(ends[1:])
        vals.append(q_ends[1:])
        tau = np.concatenate(taus)
        Q = np.concatenate(vals)
        # each column's first largest and first smallest value (columns reduced as
        # contiguous rows of the transpose: numpy's reduction over axis 0 of a narrow
        # (n, Q) array runs an inner loop of length Q, several times slower)
        QT = np.ascontiguousarray(Q.T)
        k = np.stack([QT.argmax(axis=1), QT.argmin(axis=1)])  # (2, Q)
        # kept until the end of advance_to: those values, their grid neighbours', the
        # instants (not the whole grid)
        n = len(tau)
        ka, kb = np.maximum(k - 1, 0), np.minimum(k + 1, n - 1)
        cols = np.arange(Q.shape[1])
        self._segment_values.append((plan, t0, tau_end, n, k, Q[ka, cols], Q[k, cols],
                                     Q[kb, cols], tau[ka], tau[k], tau[kb]))

    def _grid_extrema(self) -> None:
        """The grid extrema of the segments collected by :meth:`_segment_extrema`, all of
        them at once, in their order: per segment and column the first largest and the
        first smallest grid value (row 0 / row 1 of the (segments, 2, Q) arrays), compared
        with the largest / smallest value known before that segment."""
        segs, self._segment_values = self._segment_values, []
        # (segments, 2, Q) each: the grid extremum's index in its segment, the values at
        # the grid point before it, at it and after it, and the three instants
        k, fa, v, fb, ta, tk, tb = (np.stack([seg[i] for seg in segs]) for i in range(4, 11))
        n = np.array([seg[3] for seg in segs])[:, None, None]
        # the true extremum exceeds the grid value by less than a grid step's change
        margin = np.maximum(np.abs(fb - v), np.abs(fa - v))
        # the largest / smallest true value found before each segment
        hi, lo = self._extreme_hi, self._extreme_lo  # (-inf / +inf at first)
        before = np.empty_like(v)
        before[0, 0], before[0, 1] = hi, -lo
        np.maximum(np.maximum.accumulate(v[:-1, 0], axis=0), hi, out=before[1:, 0])
        np.maximum(np.maximum.accumulate(-v[:-1, 1], axis=0), -lo, out=before[1:, 1])
        sign = np.array([1.0, -1.0])[None, :, None]
        worth = (sign * v + margin >= before) & (n >= 2)
        keep = ~worth
        t0 = np.array([seg[1] for seg in segs])[:, None, None]
        cols = np.broadcast_to(np.arange(k.shape[2]), k.shape)
        self._found_extrema.append(((t0 + tk)[keep], cols[keep], v[keep]))
        np.maximum(hi, v[:, 0].max(axis=0), out=hi)
        np.minimum(lo, v[:, 1].min(axis=0), out=lo)
        # the candidates, segment by segment (worth's entries in order are grouped so)
        count = worth.sum(axis=(1, 2))
        fields = (cols[worth], np.broadcast_to(sign, k.shape)[worth], ta[worth], tk[worth],
                  tb[worth], fa[worth], v[worth], fb[worth], margin[worth], k[worth] == 0,
                  (k == n - 1)[worth])
        end = np.cumsum(count)
        for i in np.flatnonzero(count):
            a, b = end[i] - count[i], end[i]
            plan, t0_i, tau_end = segs[i][:3]
            self._candidates.append((plan, t0_i, tau_end, *(f[a:b] for f in fields)))

    def _refine_candidates(self) -> None:
        """Locate the candidates' extrema (see :meth:`_segment_extrema`) that can still
        beat the largest / smallest value found so far: Newton's method on the exact time
        derivative, all candidates of a segment at once; an end is the extremum only if
        the quantity moves away from it into the segment (else the extremum lies between
        the end and its grid neighbour). Refining only here, not segment by segment, skips
        the many local extrema a later, larger one makes irrelevant."""
        hi, lo = self._extreme_hi, self._extreme_lo
        slopes = {}  # id(plan) -> plan.end_slopes() (the plans stay referenced meanwhile)
        for (plan, t0, tau_end, c, sg, ta, tb, tc, fa, fb, fc, margin, at_start,
             at_end) in self._candidates:
            best = np.where(sg > 0, hi[c], -lo[c])
            live = sg * fb + margin >= best
            if not live.any():
                self._found_extrema.append((t0 + tb, c, fb))
                continue
            if (live & (at_start | at_end)).any():
                slope = slopes.get(id(plan))
                if slope is None:  # (both directions of a segment share them)
                    slope = slopes[id(plan)] = plan.end_slopes()
                inward = np.where(at_start, sg * slope[0, c], -sg * slope[1, c])
                live &= ~(at_start | at_end) | (inward > 0)
            done = ~live
            self._found_extrema.append((t0 + tb[done], c[done], fb[done]))
            if not live.any():
                continue
            c, sg, ta, tb, tc, fa, fb, fc = (x[live] for x in (c, sg, ta, tb, tc, fa, fb, fc))
            # start at the vertex of the parabola through the three grid points (inside
            # the segment), or halfway to the neighbour from an end
            with np.errstate(divide="ignore", invalid="ignore"):
                num = (tb - ta) ** 2 * (fb - fc) - (tb - tc) ** 2 * (fb - fa)
                den = (tb - ta) * (fb - fc) - (tb - tc) * (fb - fa)
                vertex = tb - 0.5 * num / den
            start = np.where(np.isfinite(vertex) & (vertex > ta) & (vertex < tc), vertex,
                             0.5 * (ta + tc))
            t_ex, v_ex = plan.refine_extrema(ta, tc, start, c, sg)
            better = sg * v_ex >= sg * fb  # (the grid point, should the iteration fail)
            t_new, v_new = np.where(better, t_ex, tb), np.where(better, v_ex, fb)
            self._found_extrema.append((t0 + t_new, c, v_new))
            up = sg > 0  # a column at most once per direction in a segment
            hi[c[up]] = np.maximum(hi[c[up]], v_new[up])
            lo[c[~up]] = np.minimum(lo[c[~up]], v_new[~up])
        self._candidates = []

    def _attach_extrema(self, tel: Telemetry) -> Telemetry:
        """Give each extremum found (times, columns, values) to the first sample of ``tel``
        at or after it; those after its last sample wait for the next samples."""
        if self._segment_values:
            self._grid_extrema()
        if self._candidates:
            self._refine_candidates()
        found = self._found_extrema
        if not found:
            return tel
        t, c, v = (np.concatenate([f[i] for f in found]) for i in range(3))
        braking = tel.phase != PHASE_RUNNING
        if not braking.any():
            self._found_extrema = [(t, c, v)]
            return tel
        times = tel.time_s
        k = np.searchsorted(times, t - _time_tolerance(times[-1]), side="left")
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
        self._found_extrema = [(t[~here], c[~here], v[~here])] if (~here).any() else []
        return tel

    def _grid(self, t0: float, t_from: float, t_to: float) -> tuple[np.ndarray, np.ndarray]:
        """Event-detection instants in (t_from, t_to]: the sample instants, each sample
        interval split evenly so that no spacing exceeds ``event_step_s``, and t_to; as
        clock times and as times tau since the segment start t0.

        tau is computed from small numbers (not as grid - t0), so that it is evenly spaced
        to round-off whatever the clock reads: a node that ran for hours keeps the fast
        evaluation of uniform grids (modal.py). Both depend only on the segment, not on
        how it is cut into chunks."""
        dt = 1.0 / self.sample_rate_hz
        sub = max(1, int(np.ceil(dt / self._event_step - 1e-9)))
        h = dt / sub
        start = self.start_time_s
        j_seg = int(np.floor((t0 - start) / h + 1e-9)) + 1  # the segment's first grid point
        j0 = int(np.floor((t_from - start) / h + 1e-9)) + 1
        j1 = int(np.floor((t_to - start) / h + 1e-9))
        j = np.arange(j0, j1 + 1)
        grid = start + h * j  # increasing: the points inside (t_from, t_to) are a range
        lo = int(np.searchsorted(grid, t_from, side="right"))
        hi = int(np.searchsorted(grid, t_to, side="left"))
        n = max(hi - lo, 0)
        g = np.empty(n + 1)
        g[:n] = grid[lo:lo + n]
        g[n] = t_to
        tau = np.empty(n + 1)
        np.multiply(h, j[lo:lo + n] - j_seg, out=tau[:n])
        tau[:n] += (start + h * j_seg) - t0
        tau[n] = t_to - t0
        return g, tau

    # ------------------------------------------------------------------ switching

    def _switch(self, t: float, hits: list) -> None:
        mdl = self.model
        self._recent_switches.append(t)
        if (len(self._recent_switches) == _CHATTER_EVENTS
                and t - self._recent_switches[0] < _CHATTER_WINDOW):
            self._record(t, "chatter", "mechanism",
                         f"{_CHATTER_EVENTS} switching events within {_CHATTER_WINDOW * 1e3:g} ms")
            raise SimulationError(f"chattering at t = {t:.6f} s: {_CHATTER_EVENTS} friction/rope "
                                  f"switches within {_CHATTER_WINDOW * 1e3:g} ms")
        zero_speed = set()
        for h in hits:
            if h.kind == "zero_speed":
                self._x[mdl.w_index(h.body)] = 0.0
                zero_speed.add(h.body)
            elif h.kind == "break_loose":
                tq = self._holding_torque(h.body)
                self._state[h.body] = 1 if tq > 0 else -1
                self._record(t, "slip", mdl.body_names[h.body], f"holding torque {tq:.1f} N m (drum)")
            elif h.kind == "slack":
                self._set_slack(t)
            elif h.kind == "taut_elongation":
                # a loose rope straightens: the elongation is back at zero from below, the
                # elastic tension starts at zero, the viscous part c_w eps' > 0 (the landing)
                self._x[mdl.idelta] = 0.0
                self._set_taut(t)
            elif h.kind == "taut_tension":
                # a slack but still stretched rope (it went slack by its damping pulling
                # below zero): taut again where k_w eps + c_w eps' comes back to zero, the
                # tension continuous
                self._set_taut(t)
            elif h.kind == "loose":
                # the stretched slack rope's elongation reaches zero: it is loose from here
                # on and can only become taut by straightening again
                self._x[mdl.idelta] = 0.0
                self._slack_watch = SLACK_LOOSE
                self._record(t, "loose", "rope", "slack rope's elongation at zero")
            elif h.kind in ("refresh_shorter", "refresh_longer"):
                self._refresh_rope(-1 if h.kind == "refresh_shorter" else 1)
        self._resolve_modes(t, zero_speed)
        self._update_phase(t)

    def _refresh_rope(self, step: int) -> None:
        """Move the rope's elastic length to the next band, keeping the strain (the
        tension) and the hook position continuous: delta = eps (l + 2 l_d)."""
        mdl = self.model
        old = self._bucket_length(self._bucket)
        self._bucket += step
        new = self._bucket_length(self._bucket)
        d_old = self._x[mdl.idelta]
        self._x[mdl.idelta] = d_old * new / old
        self._hook_const += self._x[mdl.idelta] - d_old

    def _set_slack(self, t: float) -> None:
        self._taut = False
        self._slack_watch = SLACK_STRETCHED if self._x[self.model.idelta] > 0.0 else SLACK_LOOSE
        self._record(t, "slack", "rope")

    def _set_taut(self, t: float) -> None:
        self._taut = True
        self._slack_watch = ""
        self._bucket = self._bucket_for(self._theta5)
        self._record(t, "taut", "rope")

    def _bucket_for(self, theta5: float) -> int:
        L = self._current_length(theta5)
        return int(np.round(np.log(L / self._L_stop) / np.log1p(self._tol)))

    def _T_row(self) -> np.ndarray:
        mdl = self.model
        return mdl.tension_row(self._bucket_length(self._bucket)) if self._taut else np.zeros(mdl.size)

    def _holding_torque(self, body: int) -> float:
        """Sum of all torques on ``body`` except its brake / resistance (drum axis)."""
        return float(self._torque_row(body, self._T_row()) @ self._x)

    def _capacity_now(self, body: int, t: float) -> float:
        mdl = self.model
        if body in self._brake_of_body:
            return self._capacity(body, t)[0]
        return float(mdl.resistance_capacity_row(self._T_row()) @ self._x)

    def _resolve_modes(self, t: float, zero_speed: set) -> None:
        """Make the friction states consistent with the state at time t."""
        mdl = self.model
        if self._taut and self._T_row() @ self._x < 0.0:
            self._set_slack(t)
        # the torque rows for the rope as it is now (taut or slack, its band): the same
        # throughout the loop, which changes only friction states
        T_row = self._T_row()
        torque_rows = mdl.body_torque_rows(T_row)
        for _ in range(4):
            changed = False
            for body in self._friction_bodies:
                s = self._state[body]
                w = self._x[mdl.w_index(body)]
                tq = float(torque_rows[body] @ self._x)  # as _holding_torque(body)
                cap = (self._capacity(body, t)[0] if body in self._brake_of_body
                       else float(mdl.resistance_capacity_row(T_row) @ self._x))  # _capacity_now
                name = mdl.body_names[body]
                if s == STUCK:
                    if abs(tq) > cap:
                        self._state[body] = 1 if tq > 0 else -1
                        self._record(t, "slip", name, f"holding torque {tq:.1f} > capacity {cap:.1f} N m")
                        changed = True
                elif body in zero_speed:
                    if abs(tq) <= cap and (cap > 0.0 or tq == 0.0):
                        self._state[body] = STUCK
                        self._x[mdl.w_index(body)] = 0.0
                        self._record(t, "stick", name, f"holding torque {tq:.1f} <= capacity {cap:.1f} N m")
                        changed = True
                    else:
                        new = 1 if tq > cap else -1
                        if new != s:
                            self._record(t, "reverse", name, f"torque {tq:.1f} N m beyond capacity {cap:.1f}")
                            changed = True
                        self._state[body] = new
                    zero_speed.discard(body)
                elif w != 0.0 and (1 if w > 0 else -1) != s:
                    self._state[body] = 1 if w > 0 else -1  # a direction change not seen as an event
                    changed = True
            if not changed:
                break

    def _update_phase(self, t: float) -> None:
        mdl = self.model
        working = [b.body for b in mdl.brakes if not b.failed]
        held = bool(working) and all(self._state[b] == STUCK for b in working)
        new = PHASE_HELD if held else PHASE_BRAKING
        if new != self.phase_code:
            self.phase_code = new
            self._record(t, "held" if held else "braking", "mechanism", "",
                         self._position_data() if held else None)
        # the drum turning against the direction of the motion before the stop, or with it
        # again (the summary's backward motion; a held or resting drum is neither)
        s = self._state[mdl.drum]
        against = bool(s) and np.sign(self._w0) != 0 and s == -np.sign(self._w0)
        if against != self._drum_backward:
            self._drum_backward = against
            self._record(t, "backward" if against else "forward", "J5",
                         "drum turning against n0" if against else "drum no longer turning against n0")

    def _position_data(self) -> dict:
        """Rope length and payload height now (exact; for the braking distances)."""
        mdl, x = self.model, self._x
        hook = mdl.N_d @ x[mdl.ia] + mdl.r * self._theta5 - x[mdl.idelta] + self._hook_const
        return {"rope_length_m": self.config.rope_length_m - mdl.r * self._theta5,
                "hook_position_m": float(hook)}

    # ------------------------------------------------------------------ outputs

    def _telemetry(self, times, q, w, vq, moment, theta5, hook, T, resist, brake_torque, capacity,
                   states, work, phase) -> Telemetry:
        """Telemetry from the twists q (K, m-1), speeds w (K, m), hook speed, girder moment,
        drum angle and the force/torque arrays (all drum-referred)."""
        return self._build_telemetry([self._raw_block(times, q, w, vq, moment, theta5, hook, T,
                                                      resist, brake_torque, capacity, states,
                                                      work, phase)])

    def _raw_block(self, times, q, w, vq, moment, theta5, hook, T, resist, brake_torque, capacity,
                   states, work, phase) -> tuple:
        """What :meth:`_telemetry` needs of one block, with the body angles from the drum
        angle and the twists (q_s = theta_s - theta_s+1): the blocks of one advance_to are
        joined in these arrays and made into one Telemetry (_build_telemetry), every field
        of which is computed sample by sample from them."""
        theta = theta5[:, None] + q @ self._twist_to_angle
        return (times, q, w, vq, moment, theta5, hook, T, resist, brake_torque, capacity, states,
                work, phase, theta)

    def _build_telemetry(self, raws: list) -> Telemetry:
        if len(raws) == 1:
            parts = raws[0]
        else:
            parts = tuple(np.concatenate([r[i] for r in raws]) for i in range(len(raws[0])))
        (times, q, w, vq, moment, theta5, hook, T, resist, brake_torque, capacity, states, work,
         phase, theta) = parts
        mdl = self.model
        ig = mdl.i_g
        bi = [bk.body for bk in mdl.brakes]
        brake_speed = w[:, bi]
        return Telemetry(
            shaft_names=mdl.shaft_names, brake_names=self._brake_names,
            body_names=mdl.body_names, time_s=np.asarray(times, float), phase=phase,
            shaft_torque_Nm=q * (mdl.k / ig),
            brake_torque_Nm=brake_torque / ig, brake_capacity_Nm=capacity / ig,
            brake_angle_rad=theta[:, bi] * ig, brake_speed_rad_s=brake_speed * ig,
            brake_state=np.asarray(states, np.int8),
            friction_power_W=np.abs(brake_torque * brake_speed),
            friction_work_J=np.asarray(work, float),
            rope_force_N=np.asarray(T, float), relative_rope_force=np.asarray(T, float) / (mdl.m_Q * mdl.g),
            girder_moment_Nm=np.asarray(moment, float),
            motor_speed_rpm=w[:, mdl.motor] * (ig * 60.0 / (2 * np.pi)),
            hook_position_m=np.asarray(hook, float), hook_velocity_m_s=np.array(vq, float),
            rope_length_m=self.config.rope_length_m - mdl.r * theta5,
            resistance_torque_Nm=np.asarray(resist, float),
            body_angle_rad=theta * self._own_shaft, body_speed_rad_s=w * self._own_shaft,
            stop_time_s=self.stop_time_s)


_UNTIL_HELD_STEP_S = 0.05  # advanced this much at a time while waiting for "held"


def simulate(config: Config, duration_s: float | None = None, sample_rate_hz: float | None = None,
             stop_time_s: float | None = None, *, until_held: bool = False,
             settle_s: float = SETTLE_S, max_duration_s: float = MAX_DURATION_S) -> SimulationResult:
    """Batch run: steady motion for ``simulation.pre_stop_s``, the stop, then ``duration_s``
    (default ``simulation.duration_s``) counted from the stop, however it came (the
    ``stop_time_s`` given, or the limit switch during the steady motion before it).

    The simulation clock starts at -pre_stop_s so that the stop is at t = 0 (unless
    ``stop_time_s`` is given, or the limit switch fires earlier).

    ``until_held``: instead of a fixed duration, run until the mechanism has been held for
    ``settle_s`` without breaking loose again, or until ``max_duration_s`` after the stop
    (the other outcomes: no working brake, a brake too weak to hold the load).
    """
    from ..model.summary import summarize

    pre = config.simulation.pre_stop_s
    duration = config.simulation.duration_s if duration_s is None else duration_s
    sim = BrakingSimulator(config, sample_rate_hz, start_time_s=-pre)
    t_stop = 0.0 if stop_time_s is None else stop_time_s
    sim.trigger_emergency_stop(t_stop, source="batch")
    limit = sim.limit_switch_time_s
    t_first = t_stop if limit is None else min(t_stop, limit)  # the stop, however it comes
    if not until_held:
        # one advance_to through the stop to the end: the samples are joined once (the
        # same samples, extrema and events as stopping there first)
        blocks = [sim.advance_to(t_first + duration)]
    else:
        blocks = [sim.advance_to(t_first)]
        t0 = sim.stop_time_s if sim.stop_time_s is not None else t_stop
        t_end = t0 + max_duration_s
        while sim.time_s < t_end - 1e-12:
            held_since = sim.held_since_s
            if held_since is not None and sim.time_s >= held_since + settle_s - 1e-12:
                break
            step = _UNTIL_HELD_STEP_S if held_since is None else held_since + settle_s - sim.time_s
            blocks.append(sim.advance_to(min(t_end, sim.time_s + max(step, 1e-9))))
    tel = Telemetry.concatenate([b for b in blocks if len(b)] or [blocks[0]])
    events = sim.events
    return SimulationResult(tel, events, summarize(tel, events, config), config)
