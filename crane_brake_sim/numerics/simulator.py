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

import math

import numpy as np

from ..model.actions import (Action, BrakeFault, BrakeRelease, DriveTakeover, SensorFault,
                             SpeedCommand, action_to_dict)
from ..model.parameters import Config, stop_category
from ..model.telemetry import (PHASE_BRAKING, PHASE_HELD,
                               PHASE_NAMES, PHASE_RUNNING, Event, ExactExtrema, Telemetry)
from .brake_linings import action_detail
from .brakes import Brakes, action_kind, lateness
from .drive import (DRIVE_EVENT_KINDS, DRIVE_OFF, EV_BRAKE_SPEED,
                    EV_LIMIT_UPPER, EV_SATURATE, EV_UNSATURATE, RPM, DriveControl)
from .events import STUCK
from .extrema import ExtremaTracker
from .friction import ChatterWatch, FrictionElements, describe as describe_friction
from .grid import EventGrid, SampleCounter
from .modes import (RunModes, crane_model, crane_parts,
                    clear_mode_cache)  # noqa: F401 - (clear_mode_cache: the public API here too)
from .outcomes import (OutcomeTracker, SafetyLimits, held_now, runaway_start, steady_overload,
                       turning_against)
from .segment import SegmentPlan, SegmentStart
from .rope import ROPE_EVENT_KINDS
from .segment_loop import SegmentLoop, at_any
from .steady import SteadyMotion, position_data
from .takeover import Takeover
from .telemetry import TelemetryAssembly, TelemetryBuffer
from .tolerances import time_tolerance
from . import kernels

_CHATTER_EVENTS = 500   # this many switching events ...
_CHATTER_WINDOW = 1e-3  # ... within this time (s) is reported as chattering


_time_tolerance = time_tolerance  # (the module's name for it)


class SimulationError(RuntimeError):
    """The simulation cannot continue (e.g. chattering between friction states)."""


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
        self._friction = FrictionElements()  # (friction.py)
        self._chatter = ChatterWatch(_CHATTER_EVENTS, _CHATTER_WINDOW)  # (friction.py)
        self._tol = config.simulation.rope_length_tolerance
        self._grid = EventGrid(self.start_time_s, self.sample_rate_hz,
                               config.simulation.event_step_s)
        self._samples = SampleCounter(self._grid)  # the samples taken so far (grid.py)
        self.phase_code = PHASE_RUNNING
        # steady motion before the stop
        self._steady = SteadyMotion(mdl, config, self.start_time_s)  # (steady.py)
        self._w0 = self._steady.w0
        self._limit_time = self._steady.limit_time
        # friction elements: working brakes and the resistance on J5
        self._work = np.zeros(len(mdl.brakes))
        # set to a list to keep (times, full states, drum angle) of every braking sample:
        # for energy checks and debugging, not needed for the outputs
        self.state_log: list | None = None
        if "outputs" not in crane:  # (the same for every simulator of this crane)
            crane.update(crane_parts(config, mdl))
        #: how samples become Telemetry (telemetry.py)
        self.assembly = TelemetryAssembly(mdl, config.rope_length_m, crane["outputs"],
                                          crane["twist_to_angle"], crane["own_shaft"])
        # (writable copies of the read-only model's rows: the kernels take writable arrays)
        shaft_rows = mdl.body_torque_rows(np.zeros(mdl.size))  # (the shafts' alone: no rope)
        self._init_drive()
        # brake commands and faults (apply): each brake's capacity on the clock, the actions
        # waiting for their instant (brakes.py); the exact integration starts at the stop,
        # or earlier where a brake drops while the motor runs (_dynamic)
        self.brakes = Brakes(mdl, config)
        # the outcome of the run (outcomes.py) and where the model ended (load dropped)
        self._outcomes = OutcomeTracker()
        self._limits = SafetyLimits.of(config, 2 * np.pi / 60.0 / mdl.i_g)
        #: the braking's segments (segment_loop.py)
        self._loop = SegmentLoop(self._grid, self._samples, self.assembly, self._limits,
                                 config.rope_length_m, np.array(shaft_rows[:, mdl.iq]),
                                 np.array(shaft_rows[:, mdl.iw]))
        self._ended_at: float | None = None
        #: the brake-failure takeover: the drive enabled again after a stop (takeover.py)
        self._takeover = Takeover(self.drive, self.brakes, self._outcomes, self._limits,
                                  self._record, self._note_outcome)
        if steady_overload(self._steady.x, mdl, self._limits):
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
        rope_slack, overload, runaway or load_dropped (outcomes.py: the most severe so far;
        held only while held)."""
        return self._outcomes.outcome

    @property
    def outcome_time_s(self) -> float | None:
        """When the outcome happened (clock time; None while undecided)."""
        return self._outcomes.time_s

    @property
    def drive_holding_since_s(self) -> float | None:
        """Since when the drive, taken over, holds the load (None: not now; takeover.py)."""
        return self.outcome_time_s if self.outcome == "drive_holding" else None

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

        * ``BrakeRelease(brake, released=False / True)`` drops / lifts that brake at t, and
          ``BrakeFault`` (failed, capacity_factor, delay_s) changes it from t: the capacity
          profiles of brake_linings.py. A drop before the stop leaves the analytic steady
          motion (the motor keeps its torque; the phase is braking, then held); the stop
          drops the others (a brake dropped already keeps its origin).
        * ``SpeedCommand``: the drive's speed set-point (drive.py): at the model time it
          acts at once and returns its event.
        * ``DriveTakeover``: the drive enabled again after a stop (takeover.py): at the model
          time it acts at once (ValueError with the reason where it cannot act).
        * ``SensorFault``: not the crane's (TypeError: SensorSet.apply takes it).

        Unknown brake names and out-of-range values raise ValueError.
        """
        if isinstance(action, SensorFault):
            raise TypeError(f"{action!r} is a sensor fault: the sensors apply it "
                            "(SensorSet.apply), not the crane model")
        if isinstance(action, SpeedCommand):
            return self._apply_speed_command(action, t_s)
        if isinstance(action, DriveTakeover):  # brake-failure takeover (takeover.py)
            t, late_text = lateness(t_s, self.time_s)
            if t > self.time_s or self._stop_due_by(t):  # (later: it waits for its instant)
                return self._takeover.schedule(action, t, late_text)
            self._takeover.check_now(self.stop_time_s is not None, self._ended_at)
            return self._take_over(t, late_text)
        if not isinstance(action, (BrakeRelease, BrakeFault)):
            raise TypeError(f"{action!r}: not an action of the crane model (BrakeRelease, "
                            "BrakeFault, SpeedCommand)")
        return self.brakes.apply(action, *lateness(t_s, self.time_s))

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
        changed = self._outcomes.on_event(kind, t)  # (held, no longer held, the rope slack)
        if changed:
            self._record(t, "outcome", self.outcome, changed)
        return ev

    # ------------------------------------------------------------------ steady motion

    _pending_stop: tuple | None = None
    _extrema: ExtremaTracker | None = None  # (from the stop on)
    _buffer: "TelemetryBuffer | None" = None  # (the arrays of the advance_to under way)

    def _run_steady(self, t_end: float) -> tuple | None:
        t_to, what, stop = self._steady.stretch(  # (steady.py: to a stop, a command, an action)
            self._pending_stop, self._limit_time, t_end, self.drive,
            self.brakes.next_action_time(), self.stop_time_s is not None)
        times = self._samples.take(t_to)
        block = (self._steady.telemetry(self.model, self.assembly, times, self._work)
                 if times.size else None)
        self.time_s = t_to
        if what == "act":
            self._apply_due(t_to)
        elif what == "leave":
            self._enter_dynamic(t_to)
            self._handle_due_drive_times(t_to)
        elif what == "stop":
            self._start_braking(*stop)
        return block

    # ------------------------------------------------------------------ braking

    def _start_braking(self, t_stop: float, source: str, detail: str) -> None:
        """The stop at t_stop, from the analytic steady motion or on the dynamic path (a
        speed command before it); what the drive and the brakes do: stop_category."""
        mdl = self.model
        self._pending_stop = None
        self.stop_time_s = t_stop
        self.stop_source = source or "unknown"
        kind = "limit_switch" if source == "limit_switch" else "stop"
        position = (self._position_data() if self._dynamic
                    else self._steady.position(mdl, t_stop))
        self._record(t_stop, kind, self.stop_source, detail, position)  # subject: its source
        if not self._dynamic:
            self._enter_dynamic(t_stop)
        # the braking's exact extrema (extrema.py)
        self._extrema = ExtremaTracker.of_model(mdl)
        if self.drive.stop(t_stop, self._x):
            self._drop_brakes(t_stop)
        self._resolve_modes(t_stop, set())
        self._update_phase(t_stop)

    def _enter_dynamic(self, t: float) -> None:
        """Leave the analytic steady motion at t (a stop, a speed command): the modal
        solution from the steady state there on, the drive's PI loop in equilibrium (its
        integrator at the steady motor torque) until the stop says otherwise."""
        self.time_s = t
        self._x, self._theta5, self._hook_const, self._rope, modes_key = self._steady.leave(
            self.model, t, self._tol)
        # the modes depend on the crane, the rope length at the stop and c_w (from it)
        self._run_modes = RunModes((self._crane_parts["modes_key"], *modes_key))
        sign = int(np.sign(self._w0))
        self._state = {b: (sign if sign else STUCK) for b in self.brakes.friction_bodies}
        self.brakes.breakpoints = []  # the capacity profile: from the brakes' drop
        self._drum_backward = False
        self._limit_time = None  # the limit switches are event functions from here on
        self._dynamic = True
        self.drive.settle(t, self._x)

    def _segment_start(self, t0: float, tol: float) -> SegmentStart:
        """What the segment from t0 starts from (segment_loop.SegmentLoop.start; ``tol``:
        time_tolerance(t0))."""
        return self._loop.start(
            t0, tol, mdl=self.model, brakes=self.brakes, state=self._state,
            run_modes=self._run_modes, stopped=self.stop_time_s is not None, x=self._x, theta5=self._theta5, work=self._work,
            phase_code=self.phase_code, hook_const=self._hook_const, rope=self._rope,
            drive=self.drive, state_log=self.state_log)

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
        for tb in self.brakes.breakpoints:
            if tb > after:
                t_seg = min(t_seg, tb)
                break
        done = self._loop.run(plan, t0, t_seg, self._extrema, self._outcomes.facts,
                              self._buffer)
        self._adopt_end(plan)
        for name, t, what in done.beyond:
            self._note_outcome(name, t, what)
        self._end_segment(plan, done.t_new, done.found, done.crossing)
        return done.block

    def _end_segment(self, plan: SegmentPlan, t_new: float, found, crossing) -> None:
        """The model at the segment's end t_new: the event ``found`` (tau, functions) or a
        capacity breakpoint switches the mode; then the drive's due times and
        :meth:`_after_segment`."""
        self.time_s = t_new
        if found is not None:
            self._switch(t_new, found[1])
        elif self.brakes.breakpoints and at_any(t_new, self.brakes.breakpoints):
            self._record(t_new, "capacity", "brakes", "capacity profile breakpoint")
            self._resolve_modes(t_new, set())
            self._update_phase(t_new)
        if found is None:
            self._handle_due_drive_times(t_new)
        self._after_segment(plan, t_new, crossing)

    # ------------------------------------------------------------------ switching

    def _switch(self, t: float, hits: list) -> None:
        """The mode switched at the event functions ``hits`` at t (the segment's end)."""
        mdl = self.model
        chatter = self._chatter.switch(t)
        if chatter:
            self._record(t, "chatter", "mechanism", chatter)
            raise SimulationError(f"chattering at t = {t:.6f} s: {_CHATTER_EVENTS} friction/rope "
                                  f"switches within {_CHATTER_WINDOW * 1e3:g} ms")
        zero_speed = set()
        for h in hits:
            if h.kind == "zero_speed":
                self._x[mdl.w_index(h.body)] = 0.0
                zero_speed.add(h.body)
            elif h.kind == "break_loose":
                tq = float(self._rope.rows(mdl)[1][h.body] @ self._x)  # (but brake's)
                self._state[h.body] = 1 if tq > 0 else -1
                self._record(t, "slip", mdl.body_names[h.body], f"holding torque {tq:.1f} N m (drum)")
            elif h.kind in ROPE_EVENT_KINDS:  # (rope.py)
                hook_change, event = self._rope.at_event(h.kind, self._x, mdl.idelta,
                                                         self._theta5)
                self._hook_const += hook_change
                if event is not None:
                    self._record(t, *event)
            elif h.kind in DRIVE_EVENT_KINDS:
                self._drive_event(t, h)
        self._resolve_modes(t, zero_speed)
        self._update_phase(t)

    def _resolve_modes(self, t: float, zero_speed: set) -> None:
        """Make the friction states consistent with the state at time t (friction.py)."""
        mdl = self.model
        rows = self._rope.rows(mdl)  # (tension row, bodies' torque rows, resistance's)
        if self._rope.taut and rows[0] @ self._x < 0.0:
            self._record(t, *self._rope.at_event("slack", self._x, mdl.idelta, self._theta5)[1])
            rows = self._rope.rows(mdl)  # (the slack rope's)
        # (the rope's rows as it is now: the same throughout, only friction states change)
        brake_caps = self.brakes.holding_capacities(t, _time_tolerance(t))
        for kind, body, tq, cap in self._friction.resolve(
                mdl, self._state, self._x, self.brakes.friction_bodies, brake_caps, rows[1],
                rows[2], zero_speed):
            self._record(t, kind, mdl.body_names[body], describe_friction(kind, tq, cap))

    def _update_phase(self, t: float) -> None:
        """The phase (braking, held; outcomes.held_now) and the drum's direction at t."""
        mdl = self.model
        held = held_now(self.stop_time_s is not None, self.brakes.dropped(), mdl.brakes,
                        self._state, STUCK)
        if held is None:
            return  # running (on the dynamic path: a speed command)
        new = PHASE_HELD if held else PHASE_BRAKING
        if new != self.phase_code:
            self.phase_code = new
            self._record(t, "held" if held else "braking", "mechanism", "",
                         self._position_data() if held else None)
        against = turning_against(self._state[mdl.drum], self._w0)
        if against != self._drum_backward:
            self._drum_backward = against
            self._record(t, "backward" if against else "forward", "J5",
                         "drum turning against n0" if against else "drum no longer turning against n0")

    def _position_data(self) -> dict:
        """Rope length and payload height now (exact; for the braking distances)."""
        return position_data(self.model, self._x, self._theta5, self._hook_const,
                             self.config.rope_length_m)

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
            return self._steady.motor_torque / self.model.i_g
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
        #: the drive's state machine (drive.py)
        self.drive = DriveControl(self._crane_parts["drive"], stop_category(self.config),
                                  self.start_time_s, self._w0, self.model,
                                  self._steady.limit_angles, self._record)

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

    def _take_over(self, t: float, late_text: str) -> Event:
        self._x, event = self._takeover.take_over(t, self._x, late_text)  # (x: a new copy)
        self._settle_modes(t)
        return event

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
        self.brakes.drop(t, _time_tolerance(t))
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

    def _next_boundary(self, t0: float) -> float:
        """The next instant after t0 where something from outside acts: an action, or a
        stop pending while the motion is already integrated (a segment ends there)."""
        t = np.inf
        if self.brakes.pending:
            t = self.brakes.next_action_time()
        if self._pending_stop is not None and self.stop_time_s is None:
            t = min(t, self._pending_stop[0])
        return t if t > t0 else np.inf

    def _at_boundary(self, t: float) -> bool:
        """Apply what is due at t (the integrated motion): a pending stop, then the actions.
        True if anything was applied."""
        stop_pending = self._pending_stop is not None and self.stop_time_s is None
        if not (stop_pending or self.brakes.pending):
            return False  # (twice a segment: mostly nothing is pending)
        tol = _time_tolerance(t)
        done = False
        if stop_pending and self._pending_stop[0] <= t + tol:
            t_stop, source, detail = self._pending_stop
            self._start_braking(max(t_stop, self.time_s), source, detail)
            done = True
        if self.brakes.pending and self.brakes.pending[0][0] <= t + tol:
            self._apply_due(t)
            done = True
        return done

    def _apply_due(self, t: float) -> None:
        for _, action, late in self.brakes.due(t, _time_tolerance(t)):
            if not isinstance(action, DriveTakeover):
                self._act(t, action, late)
            elif self._takeover.acts_when_due(t, late, self.stop_time_s is not None):
                self._take_over(t, late)  # (a takeover that waited for its instant)

    def _act(self, t: float, action: Action, late: str) -> None:
        """One brake action at the model time t."""
        lining, changed, effect = self.brakes.act(action, t, _time_tolerance(t), self.model.i_g)
        self._record(t, action_kind(action), action.brake, action_detail(action, late),
                     {"action": action_to_dict(action), "effect": effect})
        self.model, zero_speed = self.brakes.sync(
            self.model, lining, self._state if self._dynamic else None,
            self._x if self._dynamic else None)
        if (not self._dynamic and isinstance(action, BrakeRelease) and not action.released
                and changed):
            # a brake drops while the drive runs: the motion leaves the analytic steady
            # state here (the speed loop in equilibrium, drive.py; the limit switches become
            # event functions)
            self._enter_dynamic(t)
        if self._dynamic:
            self.brakes.refresh_breakpoints()
            self.drive.settle(t, self._x)
            self._resolve_modes(t, zero_speed)
            self._update_phase(t)

    # ------------------------------------------------------------------ watches, outcomes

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
        if ((self.drive.mode == DRIVE_OFF or self._takeover.cannot_hold())
                and "runaway" not in self._outcomes.facts):
            wi = self.model.w_index(self.model.drum)
            if (self._x[wi] < 0.0 and self._x[wi] < plan.x0[wi]
                    and not self.brakes.any_can_act_after(t, _time_tolerance(t))):
                self._note_outcome("runaway", runaway_start(plan, t, self._x),
                                   self._takeover.runaway_detail())
        self._takeover.judge(t, self._x, self._state)
        self._at_boundary(t)

    def _note_outcome(self, name: str, t: float, detail: str) -> None:
        if self._outcomes.note(name, t, detail):
            self._record(t, "outcome", self.outcome, detail)

    def _run_ended(self, t_end: float) -> tuple | None:
        """After the model ended (load dropped): samples that repeat the state there."""
        for t, action, late in self.brakes.due(t_end, 0.0):  # recorded, nothing to act on
            if isinstance(action, DriveTakeover):
                self._takeover.ignored_after_end(t)
                continue
            self._record(t, action_kind(action), action.brake, action_detail(action, late),
                         {"action": action_to_dict(action), "effect": "the model had ended"})
        times = self._samples.take(t_end)
        self.time_s = t_end
        return self.assembly.ended_block(self.model, times, self._x, self._theta5,
                                         self._position_data()["hook_position_m"], self._work,
                                         self.phase_code) if times.size else None
