"""The batch run: steady motion, the stop, the braking, the fault schedule and the caller's
actions applied at their instants, until a duration or until held (the CLI's ``simulate``,
the studies', the benchmarks')."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Iterable

import numpy as np

from ..model.actions import Action, SensorFault, action_of_record, action_record
from ..model.parameters import Config
from ..model.telemetry import Telemetry
from .run_length import MAX_DURATION_S, SETTLE_S
from .simulator import BrakingSimulator
from .tolerances import time_tolerance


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
