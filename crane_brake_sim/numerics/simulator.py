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
* the drive (drive.py): its torque limit engaging and releasing, the speed reference's
  ramp ends, a category 1 stop's brake-drop speed and power removal, the limit switches
  while a speed command or a controlled stop has left the analytic steady motion;
* the rope's elastic length l + 2 l_d leaving a band of relative width
  ``simulation.rope_length_tolerance`` (the rope stiffness k_w / (l + 2 l_d) is refreshed).

Event functions are sampled on a grid no coarser than ``simulation.event_step_s`` and
every sign change is refined by a safeguarded Newton iteration to 1e-12 s (events.py);
one segment of constant mode is evaluated by segment.py.

The simulation clock is absolute (the node's clock); the paper's t = 0 is the stop.
"""
from __future__ import annotations

import copy
import math
from collections import deque
from dataclasses import dataclass, field, replace
from typing import Iterable

import numpy as np

from ..model.actions import (Action, BrakeFault, BrakeRelease, DriveTakeover, SensorFault,
                             SpeedCommand,
                             action_of_record, action_record, action_to_dict)
from ..model.parameters import BRAKE_FIELDS, Config, stop_category
from ..model.telemetry import (BRAKE_FAILED, BRAKE_OPEN, PHASE_BRAKING, PHASE_HELD,
                               PHASE_NAMES, PHASE_RUNNING, Event, ExactExtrema, Telemetry)
from .brake_linings import (BrakeLining, act_on_lining, action_detail, capacity_breakpoints,
                            lining_named)
from .tolerances import (CHUNK_GROWTH, CHUNK_POINTS, FIRST_CHUNK_POINTS, ROOT_XTOL, SIMULTANEOUS,
                         time_tolerance)
from .events import STUCK, locate_root
from .drive import (DRIVE_EVENT_KINDS, DRIVE_OFF, DRIVE_PI, EV_BRAKE_SPEED,
                    EV_LIMIT_UPPER, EV_SATURATE, EV_UNSATURATE, RPM, DriveControl, DriveLoop)
from . import boundary, kernels
from . import takeover as drive_takeover
from .modal import _BLOCK, _POLY, ModalSystem
from .outcomes import (OutcomeTracker, SafetyLimits, first_beyond_limits, steady_overload,
                       watched_lengths)
from .run_length import MAX_DURATION_S, SETTLE_S
from .telemetry import (TelemetryAssembly, TelemetryBuffer, output_rows, own_shaft_factors,
                        twists_to_angles)
from .modes import (ModeData, ModeInputs, cached_mode, crane_model,
                    clear_mode_cache)  # noqa: F401 - (clear_mode_cache: the public API here too)
from .segment import _BRAKE_CODES, _NO_EXTREMA, SegmentContext, SegmentPlan, SegmentStart
from .extrema import ExtremaTracker
from .grid import EventGrid, SampleCounter
from .scan import cut_at_watched_length, scan_chunks, scan_compiled
from .rope import RopeState
from .friction import FrictionElements, describe as describe_friction

_CHATTER_EVENTS = 500   # this many switching events ...
_CHATTER_WINDOW = 1e-3  # ... within this time (s) is reported as chattering


_time_tolerance = time_tolerance  # (the module's name for it)


class SimulationError(RuntimeError):
    """The simulation cannot continue (e.g. chattering between friction states)."""


@dataclass
class SimulationResult:
    telemetry: Telemetry
    events: list
    summary: dict
    config: Config
    #: every action the run applied, as the node records them (``applied_actions``):
    #: {"t_s": clock time, "source": "schedule" / "caller", **action_to_dict(action)}, in time
    #: order; the brake actions acted on the model, the sensor faults are for the sensors
    actions: list = field(default_factory=list)

    @property
    def sensor_faults(self) -> list:
        """The (clock time, SensorFault) of the run, for the sensors (SensorSet.apply)."""
        out = []
        for record in self.actions:
            action = action_of_record(record)
            if isinstance(action, SensorFault):
                out.append((record["t_s"], action))
        return out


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
        kernels.warm_up()  # (once per process: the braking must not wait for a compilation)
        self.model, self._crane_parts = mdl, crane = crane_model(config)
        self.sample_rate_hz = float(sample_rate_hz or config.simulation.sample_rate_hz)
        self.start_time_s = float(start_time_s)
        self.time_s = self.start_time_s
        self.stop_time_s: float | None = None
        self.stop_source = ""
        self._events: list[Event] = []
        self._new_events: list[Event] = []
        self._systems: dict = {}
        self._modes: dict = {}
        self._friction = FrictionElements()  # (friction.py)
        self._recent_switches: deque = deque(maxlen=_CHATTER_EVENTS)
        self._tol = config.simulation.rope_length_tolerance
        self._event_step = config.simulation.event_step_s
        self._grid = EventGrid(self.start_time_s, self.sample_rate_hz, self._event_step)
        self._samples = SampleCounter(self._grid)  # the samples taken so far (grid.py)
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
        if "outputs" not in crane:  # (the same for every simulator of this crane)
            parts = {"outputs": output_rows(mdl), "twist_to_angle": twists_to_angles(mdl),
                     "own_shaft": own_shaft_factors(mdl),
                     "drive": DriveLoop.from_config(config, mdl)}
            for part in (parts["outputs"][0], parts["own_shaft"]):  # (numpy only)
                part.setflags(write=False)
            crane.update(parts)  # (all at once: no half-filled entry if one fails)
        #: how samples become Telemetry (telemetry.py)
        self.assembly = TelemetryAssembly(mdl, config.rope_length_m, crane["outputs"],
                                          crane["twist_to_angle"], crane["own_shaft"])
        # (writable copies of the read-only model's rows: the kernels take writable arrays)
        shaft_rows = mdl.body_torque_rows(np.zeros(mdl.size))  # (the shafts' alone: no rope)
        self._shaft_q = np.array(shaft_rows[:, mdl.iq])
        self._shaft_w = np.array(shaft_rows[:, mdl.iw])
        self._init_drive()
        # brake commands and faults (apply): each brake's capacity on the clock, the actions
        # waiting for their instant; the exact integration starts at the stop, or earlier
        # where a brake drops while the motor runs (_dynamic)
        self._linings = [BrakeLining(bk, cb.capacity_Nm, mdl.i_g, cb.capacity_factor, cb.failed)
                         for bk, cb in zip(mdl.brakes, config.brakes)]
        self._lining_of_body = {ln.body: ln for ln in self._linings}
        self._pending_actions: list = []  # (time, sequence, action, detail), in time order
        self._action_count = 0
        # the outcome of the run (outcomes.py) and where the model ended (load dropped)
        self._outcomes = OutcomeTracker()
        self._limits = SafetyLimits.of(config, 2 * np.pi / 60.0 / mdl.i_g)
        self._ended_at: float | None = None
        if steady_overload(self._x_run, mdl, self._limits):
            self._note_outcome("overload", self.start_time_s,
                               "the steady motion's loads are beyond the design limits "
                               "(safety.design_limits.*)")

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

    @property
    def outcome(self) -> str:
        """The run's outcome so far: "" (undecided), held, drive_holding, drive_creeping,
        rope_slack, overload, runaway or load_dropped (outcomes.py: the most severe so far; held only while held)."""
        return self._outcomes.outcome

    @property
    def outcome_time_s(self) -> float | None:
        """When the outcome happened (clock time; None while undecided)."""
        return self._outcomes.time_s

    @property
    def drive_holding_since_s(self) -> float | None:
        """Since when the drive, taken over, holds the load (None: not now; takeover.py)."""
        driven = self._outcomes.driven
        return driven[1] if driven is not None and self.outcome == "drive_holding" else None

    @property
    def ended_at_s(self) -> float | None:
        """Where the model ended (the load dropped: later samples repeat that state)."""
        return self._ended_at

    def apply(self, action: Action, t_s: float) -> Event | None:
        """Apply a brake command or fault at time ``t_s`` (see model/actions.py).

        As :meth:`trigger_emergency_stop`: a time earlier than the model time acts at the
        model time (the event's detail says how late); a later one waits and
        :meth:`advance_to` splits exactly there (the instant is a segment boundary: the
        exact solution is kept). Returns the Event recorded when it acts (kind
        ``brake_release`` or ``brake_fault``, subject the brake, ``data["action"]`` the
        action as :func:`action_to_dict`). The same actions at the same instants give the
        same run (no randomness, time-ordered, ties in the order applied).

        * ``BrakeRelease(brake, released=False)`` drops that brake at t: its t_bs and t_ba
          start at t. Before the stop the motor keeps its torque (the steady value; the
          model leaves the analytic steady motion and integrates from t on; the phase is
          braking, then held when the dropped brakes hold). The stop drops the others (a
          brake dropped already keeps its origin).
        * ``BrakeRelease(brake, released=True)`` lifts it: the capacity stays for t_bs
          (the armature is pulled in), then falls at the rate it rises (full to 0 in t_ba).
          Allowed at any time; with the motor off and every brake lifted the load runs away.
        * ``BrakeFault``: from t, ``failed`` (no torque; a stuck drum breaks loose),
          ``capacity_factor`` (times the intact capacity, a jump if it acts) and
          ``delay_s`` (t_bs: for this engagement while its rise has not begun, else for
          the next drop / lift). brake_linings.py has the details.
        * ``SpeedCommand``: the drive's speed set-point (drive.py): at the model time it
          acts at once and returns its event.
        * ``DriveTakeover``: the drive enabled again after a stop (takeover.py): at the model
          time it acts at once (ValueError with the reason where it cannot).
        * ``SensorFault``: not the crane's (TypeError: SensorSet.apply takes it).

        Unknown brake names and out-of-range values raise ValueError.
        """
        if isinstance(action, SensorFault):
            raise TypeError(f"{action!r} is a sensor fault: the sensors apply it "
                            "(SensorSet.apply), not the crane model")
        if isinstance(action, SpeedCommand):
            return self._apply_speed_command(action, t_s)
        if isinstance(action, DriveTakeover):  # brake-failure takeover (takeover.py)
            return drive_takeover.apply_now_or_later(self, action, t_s)
        if not isinstance(action, (BrakeRelease, BrakeFault)):
            raise TypeError(f"{action!r}: not an action of the crane model (BrakeRelease, "
                            "BrakeFault, SpeedCommand)")
        self._lining_named(action.brake)
        if isinstance(action, BrakeFault):
            for key in ("capacity_factor", "delay_s"):
                value = getattr(action, key)
                if value is not None:
                    BRAKE_FIELDS[key].coerce(value)  # ConfigError (a ValueError) if out of range
        late = self.time_s - t_s
        t = max(float(t_s), self.time_s)
        detail = f"applied {late * 1e3:.3f} ms late" if late > 0 else ""
        kind = "brake_release" if isinstance(action, BrakeRelease) else "brake_fault"
        self._action_count += 1
        self._pending_actions.append((t, self._action_count, action, detail))
        self._pending_actions.sort(key=lambda p: (p[0], p[1]))
        return Event(t, kind, action.brake, action_detail(action, detail),
                     {"action": action_to_dict(action)})

    def trigger_emergency_stop(self, t_s: float, source: str = "") -> Event | None:
        """Cut the motor and release the brake actuators at time ``t_s``.

        Returns the stop event, or None if the stop already happened (a repeated stop is
        harmless). A time earlier than the model time is applied at the model time and
        the event's detail says how late it was.
        """
        if self.stop_time_s is not None or self._pending_stop is not None:
            return None
        t_s = float(t_s)  # (an int would reach the kernels as one: a new compilation)
        late = self.time_s - t_s
        t = max(t_s, self.time_s)
        if self._limit_time is not None and self._limit_time < t:
            return None  # the limit switch fires first; advance_to will apply it
        detail = f"source={source}" + (f", applied {late * 1e3:.3f} ms late" if late > 0 else "")
        self._pending_stop = (t, source, detail)
        return Event(t, "stop", source or "unknown", detail)

    def advance_to(self, t_end_s: float) -> Telemetry:
        """Advance the model to ``t_end_s``; the samples in (previous time, t_end_s]."""
        # the samples to come, in the Telemetry's arrays: each block's go in as it comes
        # (raw blocks, see TelemetryAssembly.raw_block; a compiled block writes its own)
        t_end_s = float(t_end_s)  # (an int would reach the kernels as one: a new compilation)
        rows = (self._grid.last_sample(t_end_s) - self._samples.next + 1
                if math.isfinite(t_end_s) and t_end_s > self.time_s else 0)
        self._buffer = buffer = TelemetryBuffer(self.assembly, max(rows, 0))
        try:
            t_last = t_end_s - _time_tolerance(t_end_s)
            while self.time_s < t_last:
                if self._ended_at is not None:
                    raw = self._run_ended(t_end_s)
                elif not self._dynamic:
                    raw = self._run_steady(t_end_s)
                else:
                    raw = self._run_braking(t_end_s)
                if raw is not None and len(raw[0]):
                    buffer.add_raw(raw)
        finally:
            self._buffer = None
        tel = buffer.telemetry(self.stop_time_s) if buffer.n else self.assembly.empty(
            self.stop_time_s)
        if self.stop_time_s is not None:
            if tel.extrema is None:
                tel.extrema = ExactExtrema.empty()
            self._extrema.attach(tel)
        return tel

    # ------------------------------------------------------------------ sampling helpers

    def _record(self, t: float, kind: str, subject: str, detail: str = "",
                data: dict | None = None) -> Event:
        ev = Event(float(t), kind, subject, detail, data)
        self._events.append(ev)
        self._new_events.append(ev)
        if kind == "held":
            self._note_outcome("held", t, "every working brake holds its drum")
        elif kind == "braking" and self._outcomes.unheld():
            self._record(t, "outcome", self.outcome, "no longer held")
        elif kind == "slack":
            self._note_outcome("rope_slack", t, "the rope went slack")
        return ev

    # ------------------------------------------------------------------ steady motion

    _pending_stop: tuple | None = None
    _extrema: ExtremaTracker | None = None  # (from the stop on)
    _buffer: "TelemetryBuffer | None" = None  # (the arrays of the advance_to under way)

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
        t_leave = self.drive.steady_left_at(t_to, None if stop is None else stop[0],
                                            self.stop_time_s is not None)
        if t_leave is not None:
            t_to, stop = t_leave, None
        # a brake action before the stop (at the stop's instant the stop goes first) or at
        # a speed command's instant (the action first)
        t_act = self._pending_actions[0][0] if self._pending_actions else None
        acting = t_act is not None and t_act <= t_to and (stop is None or stop[0] > t_end
                                                          or t_act < stop[0])
        if acting:
            t_to, t_leave = t_act, None
        times = self._samples.take(t_to)
        block = self._steady_telemetry(times) if times.size else None
        self.time_s = t_to
        if acting:
            self._apply_due(t_to)
        elif t_leave is not None:
            self._enter_dynamic(t_leave)
            self._handle_due_drive_times(t_leave)
        elif stop is not None and stop[0] <= t_end:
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
        return self.assembly.raw_block(times, x[:, mdl.iq], x[:, mdl.iw], x[:, mdl.ivq],
                               x[:, mdl.ia] @ mdl.moment_row, theta5, hook, T, resist,
                               brake_torque=np.zeros((K, B)), capacity=np.zeros((K, B)),
                               states=np.tile(states, (K, 1)),
                               work=np.tile(self._work, (K, 1)),
                               phase=np.full(K, PHASE_RUNNING, np.int8))

    # ------------------------------------------------------------------ braking

    def _start_braking(self, t_stop: float, source: str, detail: str) -> None:
        """The stop at t_stop, from the analytic steady motion or on the dynamic path (a
        speed command before it); what the drive and the brakes do: stop_category."""
        mdl = self.model
        self._pending_stop = None
        self.stop_time_s = t_stop
        self.stop_source = source or "unknown"
        kind = "limit_switch" if source == "limit_switch" else "stop"
        if self._dynamic:
            position = self._position_data()
        else:
            theta5 = self._w0 * (t_stop - self.start_time_s)
            position = {"rope_length_m": self.config.rope_length_m - mdl.r * theta5,
                        "hook_position_m": mdl.r * theta5}
        self._record(t_stop, kind, self.stop_source, detail, position)  # subject: its source
        if not self._dynamic:
            self._enter_dynamic(t_stop)
        # the braking's exact extrema (extrema.py)
        self._extrema = ExtremaTracker(
            len(ExactExtrema.column_names(mdl.shaft_names, self._brake_names)), len(mdl.brakes))
        if self.drive.stop(t_stop, self._x):
            self._drop_brakes(t_stop)
        self._resolve_modes(t_stop, set())
        self._update_phase(t_stop)

    def _enter_dynamic(self, t: float) -> None:
        """Leave the analytic steady motion at t (a stop, a speed command): the modal
        solution from the steady state there on, the drive's PI loop in equilibrium (its
        integrator at the steady motor torque) until the stop says otherwise."""
        mdl = self.model
        self.time_s = t
        theta5 = self._w0 * (t - self.start_time_s)
        free_length = self.config.rope_length_m - mdl.r * theta5
        x, motor, _ = mdl.steady_state(free_length)
        x[mdl.iint] = motor
        # c_w for the rope length at the stop (the paper's reading; docs/model.md, section 8):
        # the same 2 m stop brakes the same whether the hook was hoisted from 2 m or from 10 m.
        # No braking-phase system exists yet (they are built from here on).
        mdl.set_rope_damping_for(free_length)
        self._systems.clear()
        self._modes.clear()
        # the modes depend on the crane, the rope length at the stop and c_w (from it)
        self._crane_key = (self._crane_parts["modes_key"],
                           float(mdl.elastic_length(free_length)), float(mdl.c_w))
        self._x = x
        self._theta5 = theta5
        # hook height (relative to the run's start) = N_d a + r theta5 - delta + const
        self._hook_const = mdl.r * theta5 - (mdl.N_d @ x[mdl.ia] + mdl.r * theta5 - x[mdl.idelta])
        # the rope, taut, in the band of its length here (rope.py; c_w and the band lengths
        # are new: its rows too)
        self._rope = RopeState(mdl.elastic_length(free_length), theta5, self._tol, mdl.r)
        sign = int(np.sign(self._w0))
        self._state = {b: (sign if sign else STUCK) for b in self._friction_bodies}
        self._breakpoints = []  # the brakes' capacity profile: from their drop (_drop_brakes)
        self._drum_backward = False
        self._limit_time = None  # the limit switches are event functions from here on
        self._dynamic = True
        self.drive.settle(t, self._x)

    def _system(self, key):
        sys_ = self._systems.get(key)
        if sys_ is None:
            taut, stuck, drum_sign, bucket, _watch = key[:5]
            mdl = self.model
            A, c = mdl.system(taut, stuck, drum_sign, self._rope.length(bucket))
            integrator = key[5][0] == DRIVE_PI  # the PI loop's state and rows (drive.py)
            if integrator:
                self.drive.loop.add_loop_rows(A)
            keep = self._keep(taut, stuck, integrator)
            sys_ = (ModalSystem(A[np.ix_(keep, keep)]), A, c, keep)
            self._systems[key] = sys_
        return sys_

    def _mode_data(self, active: tuple, ramping: tuple) -> ModeData:
        """The ModeData of the mode now, with the slipping brakes ``active`` that have a
        capacity (``ramping``: those whose capacity ramps): this run's, or the process's
        (cached_mode), or built."""
        key = self._mode_key()
        data = self._modes.get((key, active, ramping))
        if data is None:
            data = self._modes[(key, active, ramping)] = cached_mode(
                (self._crane_key, key, active, ramping),
                lambda: ModeData(self._mode_inputs(key), key, active, ramping))
        return data

    def _mode_inputs(self, key) -> ModeInputs:
        """What the mode ``key`` is built from (modes.ModeData)."""
        return ModeInputs(model=self.model, system=self._system(key),
                          elastic_length=self._rope.length(key[3]),
                          output_rows=self.assembly.output_rows,
                          friction_bodies=list(self._friction_bodies),
                          brake_bodies=frozenset(self._brake_of_body),
                          drive_event_rows=self.drive.event_rows(key[5]))

    def _keep(self, taut: bool, stuck: frozenset, integrator: bool = False) -> np.ndarray:
        mdl = self.model
        drop = {mdl.w_index(j) for j in stuck}
        if not integrator:  # the drive's integrator is constant (held, unused)
            drop.add(mdl.iint)
        if not taut:
            drop |= {mdl.idelta, mdl.ivq}
        return np.array([i for i in range(mdl.size) if i not in drop])

    def _mode_key(self):
        stuck = frozenset(b for b, s in self._state.items() if s == STUCK)
        drum = self.model.drum
        taut, bucket, slack_watch = self._rope.key()
        drum_sign = 0 if (self._state[drum] == STUCK or not taut) else self._state[drum]
        return (taut, stuck, drum_sign, bucket, slack_watch,
                self.drive.key(self.stop_time_s is not None, drum not in stuck, self._theta5))

    def _capacity(self, body: int, t: float) -> tuple[float, float]:
        """(capacity, slope) of the brake on ``body`` at time t (drum axis): its lining's
        profile (brake_linings.py: from its drop, the stop's or its own release output's)."""
        if body not in self._brake_of_body:
            return 0.0, 0.0
        return self._lining_of_body[body].capacity(t, _time_tolerance(t))

    def _capacities(self, t: float, tol: float) -> dict:
        """:meth:`_capacity` of each working brake at t (``tol``: time_tolerance(t)), by
        body in _brake_of_body's order (once per segment and per event: one tolerance)."""
        linings = self._lining_of_body
        return {b: linings[b].capacity(t, tol) for b in self._brake_of_body}

    def _forcing(self, t0: float, keep: np.ndarray, c: np.ndarray, caps: dict | None = None,
                 tol: float | None = None):
        """b0 + b1 tau on the kept states: gravity and slipping brakes' torques (``caps``:
        the brakes' (capacity, slope) at t0 where already known)."""
        mdl = self.model
        b0 = c.copy()
        b1 = np.zeros(c.shape)
        for body, s in self._state.items():
            if s == STUCK or body not in self._brake_of_body:
                continue
            cap, slope = caps[body] if caps is not None else self._capacity(body, t0)
            wi = mdl.w_index(body)
            b0[wi] -= s * cap / mdl.J[body]
            b1[wi] -= s * slope / mdl.J[body]
        self.drive.add_forcing(t0, b0, b1, tol)
        return b0[keep], b1[keep]

    def _segment_start(self, t0: float, tol: float) -> SegmentStart:
        """What the segment from t0 starts from (segment.SegmentPlan's inputs; ``tol``:
        time_tolerance(t0))."""
        mdl = self.model
        # (capacity, slope) of each working brake at the segment's start: fixed for the
        # segment (the capacity is linear between breakpoints, which end segments)
        caps = self._capacities(t0, tol)
        state = self._state
        active = tuple([b for b, (cap, slope) in caps.items()
                        if state[b] != STUCK and (cap or slope)])
        ramping = tuple([b for b in active if caps[b][1]])
        data = self._mode_data(active, ramping)
        return SegmentStart(
            t0=t0, context=self._segment_context(), state=state.copy(), caps=caps, data=data,
            x0=self._x.copy(), theta5_0=self._theta5, work0=self._work.copy(),
            phase_code=self.phase_code, forcing=self._forcing(t0, data.keep, data.c, caps, tol),
            hook_const=self._hook_const)

    def _segment_context(self) -> SegmentContext:
        """What every segment shares (kept while the crane model, rope, drive and state
        log are the same objects: a brake fault gives the simulator a new model)."""
        context = self.__dict__.get("_context")
        if (context is None or context.model is not self.model or context.rope is not self._rope
                or context.drive is not self.drive or context.state_log is not self.state_log):
            mdl = self.model
            context = self._context = SegmentContext(
                model=mdl, rope=self._rope, drive=self.drive, assembly=self.assembly,
                drum_shaft_q=self._shaft_q[mdl.drum], drum_shaft_w=self._shaft_w[mdl.drum],
                state_log=self.state_log)
        return context

    def _adopt_end(self, plan: SegmentPlan) -> None:
        """The state at the segment's end (plan.end) is the model's now."""
        self._x, self._theta5, self._work = plan.end

    def _run_braking(self, t_end: float) -> tuple | None:
        """One segment of constant mode, from the model time to an event or ``t_end``."""
        self._handle_due_drive_times(self.time_s)  # (a stop or command at the model time)
        t0 = self.time_s
        if self._at_boundary(t0):  # brake actions due now: the segment starts after them
            return None
        tol = _time_tolerance(t0)
        plan = SegmentPlan(self._segment_start(t0, tol))
        after = t0 + tol
        t_seg = min(t_end, self._next_drive_time(t0, after), self._next_boundary(t0))
        for tb in self._breakpoints:
            if tb > after:
                t_seg = min(t_seg, tb)
                break
        origin = self._grid.origin(t0)  # (the event grid of this segment)
        scanned = None
        if (kernels.ENABLED and plan.taut and self.state_log is None
                and not self._watched_in_reach(plan)):
            if self._run_fused(plan, t0, t_seg, origin):
                return None  # (the samples are in the advance_to's arrays)
            # (status -1: a chunk's samples off the grid; the loop below handles that)
        elif kernels.ENABLED:
            scanned = scan_compiled(plan, t0, t_seg, origin, self._grid, self._samples,
                                    self.stop_time_s is not None)
        if scanned is None:
            scanned = scan_chunks(plan, t0, t_seg, origin, self._grid, self._samples,
                                  self.stop_time_s is not None)
        t_new, found, pieces, grid_q, crossing = cut_at_watched_length(
            plan, t0, *scanned, self._watched_in_reach(plan) if scanned[0] > t0 else [],
            self.config.rope_length_m, self._samples)
        self._judge_segment(t0, grid_q)
        block = None  # built before the switch changes the rope band and hook constant
        if pieces:
            times, ev = pieces[0] if len(pieces) == 1 else (
                np.concatenate([p[0] for p in pieces]),
                {k: np.concatenate([p[1][k] for p in pieces]) for k in pieces[0][1]
                 if k != "events"})  # (the samples need no event functions)
            if kernels.ENABLED and plan.taut and self.state_log is None:
                plan.telemetry_into(times, ev, self._buffer)  # (the advance_to's arrays)
            else:
                block = plan.telemetry(times, ev)
        if kernels.ENABLED and plan.taut:  # the end state and the extrema in one call
            self._finish_compiled(plan, t0, t_new, grid_q)
        else:
            plan.commit_end(t_new - t0)
            self._adopt_end(plan)
            if self.stop_time_s is not None:
                self._extrema.segment_extrema(plan, t0, t_new, grid_q)
        self._end_segment(plan, t_new, found, crossing)
        return block

    def _run_fused(self, plan: SegmentPlan, t0: float, t_seg: float, origin: tuple) -> bool:
        """:meth:`_run_braking`'s segment in one compiled call (kernels.run_segment): a taut
        rope, no state log and no watched rope length in reach, so that
        scan.cut_at_watched_length has
        nothing to do. False where a chunk's samples are off the event grid (the caller's
        loop then scans the segment, with the program computed here)."""
        want = self.stop_time_s is not None
        facts = self._outcomes.facts
        judge = not ("overload" in facts and "runaway" in facts)  # (as _judge_segment)
        buffer = self._buffer
        k_out, f_out = self._extrema.rows() if want else _NO_EXTREMA[2:]
        (status, tau_e, hit, t_new, next_sample, written, within, times, s_tau, s_out, g_tau,
         g_Q, x, theta5, work, slopes, n, coef, stacked) = kernels.run_segment(
            plan.data.fused_constants(), self._fused_constants(),
            plan.fused_arguments(t_seg, origin[2], want, judge,
                                 plan.data.template(False).block_offsets(origin[1]), buffer.n,
                                 self._samples.next, self._hook_const, self._failed_brakes()),
            buffer.arrays_tuple, k_out, f_out)
        plan.adopt(coef, stacked)
        if status < 0:
            return False
        self._samples.next = next_sample
        found = (tau_e, plan.functions_hit(hit)) if status else None
        if not within:  # (the first instant beyond a limit, noted there)
            self._judge_segment(t0, [(g_tau, g_Q)])
        if written:
            buffer.n += times.size
        else:  # (more samples than the arrays have room for: grown there)
            plan.telemetry_into(times, plan.samples(s_tau, s_out), buffer)
        plan.commit_values(x, float(theta5), work, t_new - t0)  # (as SegmentPlan.finish)
        self._adopt_end(plan)
        if want:
            self._extrema.add(plan, t0, t_new - t0, n, slopes)
        self._end_segment(plan, t_new, found, None)
        return True

    def _end_segment(self, plan: SegmentPlan, t_new: float, found, crossing) -> None:
        """The model at the segment's end t_new: the event ``found`` (tau, functions) or a
        capacity breakpoint switches the mode; then the drive's due times and
        :meth:`_after_segment`."""
        self.time_s = t_new
        if found is not None:
            self._switch(t_new, found[1])
        elif self._breakpoints and _at_any(t_new, self._breakpoints):
            self._record(t_new, "capacity", "brakes", "capacity profile breakpoint")
            self._resolve_modes(t_new, set())
            self._update_phase(t_new)
        if found is None:
            self._handle_due_drive_times(t_new)
        self._after_segment(plan, t_new, crossing)

    def _failed_brakes(self) -> np.ndarray:
        """Which of the crane model's brakes are failed (B,) (kept while the model's brakes
        are the same: a brake fault gives the simulator a new model, _sync_brake)."""
        brakes = self.model.brakes
        if self.__dict__.get("_failed_of") is not brakes:
            self._failed_of = brakes
            self._failed = np.array([bk.failed for bk in brakes], dtype=bool)
        return self._failed

    def _fused_constants(self) -> tuple:
        """kernels.run_segment's constants of this simulator (kept; those of its crane
        model that a brake fault can change are the segment's, SegmentPlan.fused_arguments)."""
        consts = self.__dict__.get("_fused")
        if consts is None:
            mdl = self.model
            consts = self._fused = tuple(boundary.pack_run(  # (a plain tuple: run_segment)
                model=mdl, output_index=self.assembly.output_index, limits=self._limits,
                grid_origin=self._grid.origin(self.start_time_s), event_step=self._event_step,
                chunking=(FIRST_CHUNK_POINTS, CHUNK_GROWTH, CHUNK_POINTS),
                sample_start=self.start_time_s, dt=1.0 / self.sample_rate_hz,
                shaft_q=self._shaft_q[mdl.drum], shaft_w=self._shaft_w[mdl.drum],
                twist_to_angle=self.assembly.twist_to_angle, brake_codes=_BRAKE_CODES,
                telemetry_constants=self.assembly.kernel_constants, poly5=_POLY, block=_BLOCK,
                xtol=ROOT_XTOL, simultaneous=SIMULTANEOUS))
        return consts

    def _watched_in_reach(self, plan: SegmentPlan) -> list:
        """The watched rope lengths (_watched_lengths) the segment can reach: none where
        the drum is held; on a taut rope, those in its band (the refresh events keep the
        elastic length inside it)."""
        if not plan.drum_free:
            return []
        watched = self._watched_lengths()
        if plan.taut:
            lo, hi = self._rope.free_lengths_in_band(self.model.l_d)
            watched = [w for w in watched if lo <= w[0] <= hi]
        return watched

    def _finish_compiled(self, plan: SegmentPlan, t0: float, t_end: float, grid_q) -> None:
        """plan.commit_end and, in a braking, ExtremaTracker.segment_extrema of a taut-rope
        segment in one compiled call (SegmentPlan.finish)."""
        if self.stop_time_s is None:
            plan.finish(t_end - t0, None)
            self._adopt_end(plan)
            return
        extrema = self._extrema
        slopes, n = plan.finish(t_end - t0, extrema.buffers(grid_q, extrema.hi.size))
        self._adopt_end(plan)
        extrema.add(plan, t0, t_end - t0, n, slopes)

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
                self._rope.set_loose()
                self._record(t, "loose", "rope", "slack rope's elongation at zero")
            elif h.kind in ("refresh_shorter", "refresh_longer"):
                self._hook_const += self._rope.refresh(
                    -1 if h.kind == "refresh_shorter" else 1, self._x, mdl.idelta)
            elif h.kind in DRIVE_EVENT_KINDS:
                self._drive_event(t, h)
        self._resolve_modes(t, zero_speed)
        self._update_phase(t)

    def _set_slack(self, t: float) -> None:
        self._rope.set_slack(self._x[self.model.idelta])
        self._record(t, "slack", "rope")

    def _set_taut(self, t: float) -> None:
        self._rope.set_taut(self._theta5)
        self._record(t, "taut", "rope")

    def _rope_rows(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """RopeState.rows of the rope now (tension row, bodies' torque rows, resistance's
        capacity row)."""
        return self._rope.rows(self.model)

    def _holding_torque(self, body: int) -> float:
        """Sum of all torques on ``body`` except its brake / resistance (drum axis)."""
        return float(self._rope_rows()[1][body] @ self._x)

    def _resolve_modes(self, t: float, zero_speed: set) -> None:
        """Make the friction states consistent with the state at time t (friction.py)."""
        mdl = self.model
        rows = self._rope_rows()
        if self._rope.taut and rows[0] @ self._x < 0.0:
            self._set_slack(t)
            rows = self._rope_rows()  # (the slack rope's)
        # the torque rows for the rope as it is now (taut or slack, its band): the same
        # throughout the loop, which changes only friction states
        T_row, torque_rows, resist_row = rows
        tol, linings = _time_tolerance(t), self._lining_of_body
        brake_caps = {body: linings[body].capacity(t, tol)[0] for body in self._brake_of_body}
        for kind, body, tq, cap in self._friction.resolve(
                mdl, self._state, self._x, self._friction_bodies, brake_caps, torque_rows,
                resist_row, zero_speed):
            self._record(t, kind, mdl.body_names[body], describe_friction(kind, tq, cap))

    def _update_phase(self, t: float) -> None:
        # the working brakes are those dropped and not failed: after the stop every brake
        # (unless lifted again or not yet dropped by a controlled stop); before it, the ones
        # a controller dropped while the drive runs
        dropped = [not ln.released for ln in self._linings]
        if self.stop_time_s is None and not any(dropped):
            return  # running (on the dynamic path: a speed command)
        mdl = self.model
        working = [b.body for b, d in zip(mdl.brakes, dropped) if d and not b.failed]
        held = bool(working) and all(self._state[b] == STUCK for b in working)
        new = PHASE_HELD if held else PHASE_BRAKING
        if new != self.phase_code:
            self.phase_code = new
            self._record(t, "held" if held else "braking", "mechanism", "",
                         self._position_data() if held else None)
        # the drum turning against the direction of the motion before the stop, or with it
        # again (the summary's backward motion; a held or resting drum is neither)
        s = self._state[mdl.drum]
        w0_sign = int(self._w0 > 0) - int(self._w0 < 0)
        against = bool(s) and w0_sign != 0 and s == -w0_sign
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

    # ------------------------------------------------------------------ drive, stop categories

    @property
    def drive_mode(self) -> str:
        """The drive now: "pi" (speed loop within its limit), "limit+" / "limit-" (at the
        torque limit) or "off" (power removed). The analytic steady motion counts as "pi"."""
        return self.drive.mode

    @property
    def motor_torque_Nm(self) -> float:
        """The drive's motor torque now, on the motor shaft (N m, + hoisting)."""
        if not self._dynamic:
            return self._motor_torque / self.model.i_g
        return self.drive.motor_torque(self.time_s, self._x) / self.model.i_g

    @property
    def speed_reference_rpm(self) -> float:
        """The drive's speed reference now, on the motor shaft (rpm)."""
        return self.drive.reference.at(self.time_s)[0] * self.model.i_g / RPM

    @property
    def stop_category(self) -> int:
        return self.drive.stop_category

    def _init_drive(self) -> None:
        self._dynamic = False  # False: the analytic steady motion (_run_steady)
        limits = tuple((self.config.rope_length_m - length) / self.model.r for length in
                       (self.config.rope.upper_limit_rope_length_m,
                        self.config.rope.lower_limit_rope_length_m))
        #: the drive's state machine (drive.py)
        self.drive = DriveControl(self._crane_parts["drive"], stop_category(self.config),
                                  self.start_time_s, self._w0, self.model, limits, self._record)

    def _apply_speed_command(self, command: SpeedCommand, t_s: float) -> Event:
        rpm = float(command.rpm)
        if not np.isfinite(rpm):
            raise ValueError(f"SpeedCommand rpm = {command.rpm!r}: must be a finite number")
        t = max(float(t_s), self.time_s)
        late = self.time_s - float(t_s)
        if t <= self.time_s and not self._stop_due_by(t):  # at the model time: act now
            if not self._dynamic and self.drive.changes_reference(rpm):
                self._enter_dynamic(t)
            event = self.drive.command_now(t, rpm, late, self.stop_time_s is not None)
            if self._dynamic:
                self._settle_modes(t)
            return event
        return self.drive.schedule(t, rpm, late)

    def _stop_due_by(self, t: float) -> bool:
        """A stop (the emergency stop or, on the steady path, the limit switch) is due at or
        before t but not yet applied: it comes first."""
        tol = _time_tolerance(t)
        due = self._pending_stop is not None and self._pending_stop[0] <= t + tol
        limit = not self._dynamic and self._limit_time is not None and self._limit_time <= t + tol
        return due or limit

    def _drop_brakes(self, t: float) -> None:
        """The brake actuators are switched off at t: each brake's delay t_bs and ramp t_ba
        start here (a brake dropped already keeps its own origin); the drive's part:
        DriveControl.brakes_dropped."""
        tol = _time_tolerance(t)
        for lining in self._linings:
            lining.drop(t, tol)
        self._refresh_breakpoints()
        self.drive.brakes_dropped(t, self._x, self.model.brakes)

    def _settle_modes(self, t: float) -> None:
        """The drive's mode, the friction states and the phase made consistent at t."""
        self.drive.settle(t, self._x)
        self._resolve_modes(t, set())
        self._update_phase(t)

    def _drive_event(self, t: float, hit) -> None:
        if hit.kind == EV_SATURATE:
            self.drive.saturate(t, hit.body)
        elif hit.kind == EV_UNSATURATE:
            self.drive.unsaturate(t)
        elif hit.kind == EV_BRAKE_SPEED:
            self._drop_brakes(t)
        elif self.stop_time_s is None:  # a limit switch: the stop (its category's)
            which = "upper" if hit.kind == EV_LIMIT_UPPER else "lower"
            self._start_braking(t, "limit_switch", f"{which} limit switch")

    def _next_drive_time(self, t0: float, after: float | None = None) -> float:
        """The drive's next instant later than ``after`` (t0 + time_tolerance(t0))."""
        pending = self._pending_stop[0] if self._pending_stop is not None else None
        if after is None:
            after = t0 + _time_tolerance(t0)
        later = [t for t in self.drive.times(pending) if t > after]
        return min(later) if later else np.inf

    def _handle_due_drive_times(self, t: float) -> None:
        """Act on what is due at the model time t (within round-off): the stop first, then
        power removal and speed commands; make the modes consistent afterwards."""
        tol = _time_tolerance(t)
        acted = False
        if self._pending_stop is not None and self._pending_stop[0] <= t + tol:
            _, source, detail = self._pending_stop
            self._start_braking(t, source, detail)
            acted = True
        if self.drive.act_due(t, tol, self._x, self.stop_time_s is not None) or acted:
            self._settle_modes(t)

    # ------------------------------------------------------------------ actions (apply)

    def _lining_named(self, name: str) -> BrakeLining:
        return lining_named(self._linings, name)

    def _next_boundary(self, t0: float) -> float:
        """The next instant after t0 where something from outside acts: an action, or a
        stop pending while the motion is already integrated (a segment ends there)."""
        t = np.inf
        if self._pending_actions:
            t = self._pending_actions[0][0]
        if self._pending_stop is not None and self.stop_time_s is None:
            t = min(t, self._pending_stop[0])
        return t if t > t0 else np.inf

    def _at_boundary(self, t: float) -> bool:
        """Apply what is due at t (the integrated motion): a pending stop, then the actions.
        True if anything was applied."""
        stop_pending = self._pending_stop is not None and self.stop_time_s is None
        if not (stop_pending or self._pending_actions):
            return False  # (twice a segment: mostly nothing is pending)
        tol = _time_tolerance(t)
        done = False
        if stop_pending and self._pending_stop[0] <= t + tol:
            t_stop, source, detail = self._pending_stop
            self._start_braking(max(t_stop, self.time_s), source, detail)
            done = True
        if self._pending_actions and self._pending_actions[0][0] <= t + tol:
            self._apply_due(t)
            done = True
        return done

    def _apply_due(self, t: float) -> None:
        tol = _time_tolerance(t)
        while self._pending_actions and self._pending_actions[0][0] <= t + tol:
            _, _, action, late = self._pending_actions.pop(0)
            self._act(t, action, late)

    def _act(self, t: float, action: Action, late: str) -> None:
        """One brake action (or a takeover that waited) at the model time t."""
        if isinstance(action, DriveTakeover):
            drive_takeover.act_due(self, t, late)
            return
        lining = self._lining_named(action.brake)
        changed, effect = act_on_lining(lining, action, t, _time_tolerance(t), self.model.i_g)
        kind = "brake_release" if isinstance(action, BrakeRelease) else "brake_fault"
        self._record(t, kind, action.brake, action_detail(action, late),
                     {"action": action_to_dict(action), "effect": effect})
        zero_speed = self._sync_brake(lining)
        if (not self._dynamic and isinstance(action, BrakeRelease) and not action.released
                and changed):
            # a brake drops while the drive runs: the motion leaves the analytic steady
            # state here (the speed loop in equilibrium, drive.py; the limit switches become
            # event functions)
            self._enter_dynamic(t)
        if self._dynamic:
            self._refresh_breakpoints()
            self.drive.settle(t, self._x)
            self._resolve_modes(t, zero_speed)
            self._update_phase(t)

    def _sync_brake(self, lining: BrakeLining) -> set:
        """Keep the crane model's brake (failed or not: telemetry, held) and the friction
        elements in step with a lining that changed; the bodies that join the friction
        elements at rest (for _resolve_modes)."""
        mdl = self.model
        i = self._linings.index(lining)
        bk = mdl.brakes[i]
        if bk.failed != lining.model.failed or bk.capacity_Nm != lining.capacity_Nm:
            new = replace(bk, failed=lining.model.failed, capacity_Nm=lining.capacity_Nm)
            # a new model object (sharing the matrices): the segments already computed keep
            # the brakes they were computed with (their extrema are refined later)
            self.model = mdl = copy.copy(mdl)
            mdl.brakes = mdl.brakes[:i] + (new,) + mdl.brakes[i + 1:]
        # a failed brake stays a friction element with capacity 0 (no torque, no event); one
        # that could not act from the start becomes one when it can
        if lining.model.failed or lining.body in self._brake_of_body:
            return set()
        self._brake_of_body[lining.body] = mdl.brakes[i]
        self._friction_bodies = sorted(set(self._brake_of_body) | {mdl.drum})
        if not self._dynamic:
            return set()
        w = self._x[mdl.w_index(lining.body)]
        self._state[lining.body] = 1 if w >= 0 else -1
        return {lining.body} if w == 0.0 else set()

    def _refresh_breakpoints(self) -> None:
        self._breakpoints = capacity_breakpoints(self._linings, self._brake_of_body)

    # ------------------------------------------------------------------ watches, outcomes

    def _watched_lengths(self) -> list:
        """The rope lengths watched on the integrated motion (outcomes.watched_lengths; built
        once: it is asked for every segment)."""
        cache = self.__dict__.get("_watch_cache")
        if cache is None:
            cache = self.__dict__["_watch_cache"] = watched_lengths(self._limits)
        return cache

    def _judge_segment(self, t0: float, grid_q) -> None:
        """Overload and overspeed on the segment's event grid (outcomes.first_beyond_limits)."""
        facts = self._outcomes.facts
        if "overload" in facts and "runaway" in facts:
            return
        for name, t, what in first_beyond_limits(grid_q, t0, facts, self.model.shaft_names,
                                                 self._limits, kernels.ENABLED):
            self._note_outcome(name, t, what)

    def _after_segment(self, plan: SegmentPlan, t: float, crossing) -> None:
        """What the segment's end brings besides the friction/rope events: a watched rope
        length crossed, a runaway, actions or a stop due at t."""
        if crossing is not None:
            # the rope's end or the ground: the model ends here (its samples repeat this state)
            t_x, _, detail = crossing
            self._record(t_x, "load_dropped", "payload", detail)
            self._note_outcome("load_dropped", t_x, detail)
            self._ended_at = t_x
            return
        mdl = self.model
        if ((self.drive.mode == DRIVE_OFF or drive_takeover.cannot_hold(self.drive))
                and "runaway" not in self._outcomes.facts):
            wi = mdl.w_index(mdl.drum)
            w0, w1 = plan.x0[wi], self._x[wi]
            if w1 < 0.0 and w1 < w0 and not any(
                    ln.can_act_after(t, _time_tolerance(t)) for ln in self._linings
                    if ln.body in self._brake_of_body):
                # since the segment's start, or since the drum turned downwards in it
                t_run = plan.t0
                if w0 >= 0.0:
                    def w_at(tau):
                        X, _, _ = plan.full(plan.evaluate_point(tau))
                        x_dot = plan.data.modal.A @ X[0, plan.keep] + plan.seg_forcing[0] \
                            + tau * plan.seg_forcing[1]
                        k = int(np.flatnonzero(plan.keep == wi)[0])
                        return -X[0, wi], -x_dot[k]
                    t_run = plan.t0 + locate_root(w_at, 0.0, t - plan.t0, -w0, -w1)
                self._note_outcome("runaway", t_run, "no working brake and the drum "
                                   "accelerating downwards" + (
                                       ", the drive at its takeover torque limit"
                                       if self.drive.taken_over_s is not None else ""))
        drive_takeover.judge(self, t)
        self._at_boundary(t)

    def _note_outcome(self, name: str, t: float, detail: str) -> None:
        if self._outcomes.note(name, t, detail):
            self._record(t, "outcome", self.outcome, detail)

    def _run_ended(self, t_end: float) -> tuple | None:
        """After the model ended (load dropped): samples that repeat the state there."""
        while self._pending_actions and self._pending_actions[0][0] <= t_end:
            t, _, action, late = self._pending_actions.pop(0)  # recorded, nothing to act on
            if isinstance(action, DriveTakeover):
                self._record(t, "drive_takeover", "drive", "ignored: the model had ended")
                continue
            self._record(t, "brake_release" if isinstance(action, BrakeRelease) else "brake_fault",
                         action.brake, action_detail(action, late),
                         {"action": action_to_dict(action), "effect": "the model had ended"})
        times = self._samples.take(t_end)
        self.time_s = t_end
        if not times.size:
            return None
        mdl, x, K = self.model, self._x, times.size
        X = np.broadcast_to(x, (K, mdl.size))
        B = len(mdl.brakes)
        hook = self._position_data()["hook_position_m"]
        states = np.array([BRAKE_FAILED if bk.failed else BRAKE_OPEN for bk in mdl.brakes], np.int8)
        return self.assembly.raw_block(times, X[:, mdl.iq], X[:, mdl.iw], X[:, mdl.ivq],
                               X[:, mdl.ia] @ mdl.moment_row, np.full(K, self._theta5),
                               np.full(K, hook), np.zeros(K), np.zeros(K),
                               brake_torque=np.zeros((K, B)), capacity=np.zeros((K, B)),
                               states=np.tile(states, (K, 1)), work=np.tile(self._work, (K, 1)),
                               phase=np.full(K, self.phase_code, np.int8))

def _at_any(t: float, times: list) -> bool:
    """Whether t is one of ``times`` (within time_tolerance(t))."""
    tol = _time_tolerance(t)
    return any(abs(t - tb) <= tol for tb in times)


_UNTIL_HELD_STEP_S = 0.05  # advanced this much at a time while waiting for "held"


def simulate(config: Config, duration_s: float | None = None, sample_rate_hz: float | None = None,
             stop_time_s: float | None = None, *, until_held: bool = False,
             settle_s: float = SETTLE_S, max_duration_s: float = MAX_DURATION_S,
             actions: Iterable[tuple[float, Action]] = ()) -> SimulationResult:
    """Batch run: steady motion for ``simulation.pre_stop_s``, the stop, then ``duration_s``
    (default ``simulation.duration_s``) counted from the stop, however it came (the
    ``stop_time_s`` given, or the limit switch during the steady motion before it).

    The simulation clock starts at -pre_stop_s so that the stop is at t = 0 (unless
    ``stop_time_s`` is given, or the limit switch fires earlier).

    ``until_held``: instead of a fixed duration, run until the mechanism has been held for
    ``settle_s`` without breaking loose again, or until ``max_duration_s`` after the stop
    (the other outcomes: no working brake, a brake too weak to hold the load), or until the
    load dropped (the model ends there, ``sim.ended_at_s``).

    The scenario's ``faults:`` schedule (``config.faults``, model/faults.py) is executed, and
    ``actions`` ((clock time, Action), e.g. a recorded run's) are applied at their instants:
    the brake actions by the simulator, the sensor faults returned in
    ``SimulationResult.actions`` for the sensors.
    """
    from ..model.faults import FaultSchedule
    from ..model.summary import summarize

    pre = config.simulation.pre_stop_s
    duration = config.simulation.duration_s if duration_s is None else duration_s
    sim = BrakingSimulator(config, sample_rate_hz, start_time_s=-pre)
    schedule = FaultSchedule(config, start_time_s=-pre)
    applied: list = []

    def feed(items, source: str) -> None:
        for t, action in items:
            if not isinstance(action, SensorFault):
                t = sim.apply(action, t).time_s  # (late: at the model time)
            applied.append(action_record(action, max(t, sim.time_s), source))

    actions = sorted(actions, key=lambda ta: ta[0])
    feed(actions, "caller")
    feed(schedule.due(np.inf, None), "schedule")  # the entries before the stop
    t_stop = 0.0 if stop_time_s is None else stop_time_s
    sim.trigger_emergency_stop(t_stop, source="batch")
    limit = sim.limit_switch_time_s
    t_first = t_stop if limit is None else min(t_stop, limit)  # the stop, however it comes
    if not until_held and not schedule.pending and not actions:
        # one advance_to through the stop to the end: the samples are joined once (the
        # same samples, extrema and events as stopping there first)
        blocks = [sim.advance_to(t_first + duration)]
    else:
        blocks = [sim.advance_to(t_first)]
        if sim.stop_time_s is None:  # a brake dropped before it moved the limit switch
            blocks.append(sim.advance_to(t_stop))
        t0 = sim.stop_time_s if sim.stop_time_s is not None else t_stop
        feed(schedule.due(np.inf, t0), "schedule")  # the entries after the stop
        if not until_held:
            blocks.append(sim.advance_to(t0 + duration))
        t_end = t0 + max_duration_s
        while until_held and sim.time_s < t_end - time_tolerance(t_end):
            if sim.ended_at_s is not None:  # the load dropped: nothing left to compute
                break
            held_since = sim.held_since_s
            if held_since is None:  # (or the drive holding it: brake-failure takeover)
                held_since = sim.drive_holding_since_s
            if held_since is not None and sim.time_s >= held_since + settle_s - time_tolerance(sim.time_s):
                break
            step = _UNTIL_HELD_STEP_S if held_since is None else held_since + settle_s - sim.time_s
            blocks.append(sim.advance_to(min(t_end, sim.time_s + max(step, 1e-9))))
    tel = Telemetry.concatenate([b for b in blocks if len(b)] or [blocks[0]])
    events = sim.events
    applied.sort(key=lambda record: record["t_s"])  # (stable: ties in the order applied)
    return SimulationResult(tel, events, summarize(tel, events, config), config, applied)
