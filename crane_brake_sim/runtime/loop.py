"""The simulation loop: one thread that owns the current run, its model and its publishing.

Each :class:`~.clock.Tick` the loop handles the commands taken with it (each at the instant it
was taken), advances the model to the tick's instant, publishes the samples that became due
and the status, and, in ``sim`` and ``lockstep``, ``/clock``; a lockstep step is answered only
after all of that. Who computes the model:

* before the stop, the loop, tick by tick (steady motion is closed-form: about 50 us a tick);
* after the stop the rest is computed ahead of the clock in chunks (an action that comes
  later, e.g. a brake fault, discards the computed future and re-computes the run from the
  instant it acts: :meth:`SimulationLoop._rewind_and_apply`): in ``wall`` mode by the look-ahead child process (:mod:`.lookahead`; big
  steps cost a fraction of tick-by-tick stepping and a separate process does not compete for
  the GIL), in ``sim`` and ``lockstep`` by the loop itself (no sample may come late there: the
  loop never publishes ahead of what it has computed, so it computes what it needs first).
"""
from __future__ import annotations

import json
import math
import pickle
import threading
import time
import traceback
from typing import Any, Callable

from crane_brake_sim.runtime.clock import WALL, Tick
from crane_brake_sim.model.actions import (BrakeFault, SensorFault, action_record,
                                           action_to_dict)
from crane_brake_sim.model.parameters import check_action
from crane_brake_sim.numerics.tolerances import time_tolerance
from crane_brake_sim.recording.cdr import encode_string
from crane_brake_sim.runtime.commands import (ApplyAction, Command, CommandQueue, EmergencyStop,
                                              Reset, Step, StopReleased, command_slot,
                                              same_sample, sample_of)
from crane_brake_sim.runtime.finality import DEFAULT_SETTLE_S, FinalityTracker
from crane_brake_sim.runtime.lookahead import LookaheadWorker
from crane_brake_sim.runtime.refusals import CommandState
from crane_brake_sim.recording.node_interface import sample_stamp_ns
from crane_brake_sim.runtime.publishing import Publisher
from crane_brake_sim.runtime.realtime import REFUSED, check_priority, use_priority
from crane_brake_sim.runtime.run import Run, finish_run
from crane_brake_sim.runtime.timing_log import TimingLog

MAX_CATCHUP_S = 0.5             # wall: at most this much model time per tick after a stall
INLINE_CHUNK_S = 0.05           # sim/lockstep after the stop: compute this far ahead at a time
CLOCK_UPDATE_NS = 200_000_000   # node clock -> look-ahead process, this often


class SimulationLoop:
    """The simulation thread (see the module docstring)."""

    def __init__(self, *, clock, queue: CommandQueue, sink, log, start_recording: Callable,
                 runtime_status: Callable, on_fatal: Callable[[str], None],
                 use_lookahead: bool = True, timing_log: str = "",
                 realtime_priority: int = 0):
        self.clock = clock
        self.queue = queue
        self.sink = sink
        self.log = log
        self._start_recording = start_recording    # run -> RunRecording | None
        self._held: dict = {}   # output -> the command to it not yet applied (_hold)
        self._acted_in: dict = {}   # output -> the sample period a command to it last acted in
        self._on_fatal = on_fatal
        self.publisher = Publisher(sink, log, runtime_status)
        self.run: Run | None = None
        self._shutdown = threading.Event()
        self._thread: threading.Thread | None = None
        self._next_status_ns = 0
        self._next_lookahead_clock_ns = 0
        self.status_period_ns = 100_000_000
        self.settle_s = DEFAULT_SETTLE_S        # a held outcome is final after this (s)
        self._input_refusals: list[str] = []    # refused before they became commands
        self.worker: LookaheadWorker | None = None
        if use_lookahead and clock.mode == WALL:
            self.worker = LookaheadWorker()
            try:
                self.worker.start()
            except Exception as exc:  # noqa: BLE001 - the loop steps the model itself then
                log.warning(f"no look-ahead process ({exc!r}); stepping the model inline")
                self.worker = None
        self.timing = TimingLog(timing_log) if timing_log else None
        self.realtime_priority = check_priority(realtime_priority)
        self.realtime = "off"   # what the thread got of it (runtime/realtime.py): status

    # ------------------------------------------------------------------ lifecycle
    def start(self, run: Run) -> None:
        self._begin(run)
        self._thread = threading.Thread(target=self._main, name="brake-sim", daemon=True)
        self._thread.start()

    def _begin(self, run: Run) -> None:
        """Put model time 0 of ``run`` at the clock's current instant and open its file."""
        run.recording = self._start_recording(run)
        run.origin_ns = self.clock.restart(self.queue, run.period_ns,
                                           run.config.publish_rate_hz)
        run.stats.started_monotonic_ns = time.monotonic_ns()
        run.commands = CommandState(run.config)
        run.finality = FinalityTracker(self.settle_s)
        self._acted_in.clear()
        self._next_status_ns = run.origin_ns
        self.run = run
        if run.recording is not None:
            # clock origin and sample grid at once: a node killed before the stop still
            # leaves a file whose samples have their model times
            run.recording.record_event("start")
        if self.clock.mode != WALL:
            self.sink.publish_clock(run.origin_ns)   # simulated time starts again from 0

    def shutdown(self, reason: str = "shutdown") -> str:
        """Stop the thread, finish the current run's file (idempotent); the summary line."""
        self._shutdown.set()
        with self.queue.cond:
            self.queue.notify_locked()
        thread = self._thread
        if thread is not None and thread.is_alive() and thread is not threading.current_thread():
            thread.join(timeout=10.0)
        if self.worker is not None:
            self.worker.close()
        line = ""
        if self.run is not None and not self.run.finished:
            line = finish_run(self.run, reason)
        if self.timing is not None and self.run is not None:
            self.timing.write(self.run.period_ns)
            self.timing = None
        return line

    @property
    def alive(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    # ------------------------------------------------------------------ the thread
    def _main(self) -> None:
        if self.realtime_priority:
            self.realtime = use_priority(self.realtime_priority)
            if self.realtime.startswith(REFUSED):
                self.log.warning(f"realtime_priority {self.realtime_priority}: "
                                 f"{self.realtime}; the simulation thread runs on the "
                                 "normal scheduler")
            else:
                self.log.info(f"simulation thread: {self.realtime}")
        try:
            while not self._shutdown.is_set():
                tick = self.clock.wait(self.queue, self._shutdown)
                if tick is None:
                    break
                self._tick(tick)
        except Exception as exc:  # noqa: BLE001
            if self._shutdown.is_set():
                return  # publishing failed because the process is shutting down
            self._on_fatal(f"simulation thread failed: {exc!r}\n{traceback.format_exc()}")

    def _tick(self, tick: Tick) -> None:
        run = self.run
        run.stats.missed_ticks += tick.missed
        while self._input_refusals:   # (appended by the executor's thread)
            self._refuse(run, None, self._input_refusals.pop(0), "topic",
                         (self.clock.now_ns() - run.origin_ns) / 1e9)
        for i, cmd in enumerate(tick.commands):
            if command_slot(cmd) is not None:   # a brake release or the speed set-point
                self._hold(run, cmd)
                continue
            self._apply_held(run)               # (commands act in the order they came)
            if isinstance(cmd, Reset):
                self._reset(run, cmd)
                later = tick.commands[i + 1:]
                for c in later:   # taken in the old run: they apply at the new run's start
                    c.t_ns = self.run.origin_ns
                self.queue.push_front(later)
                if tick.step is not None:
                    self.queue.push_front([tick.step])
                return
            self._handle(run, cmd)
        if not tick.advanced:
            return
        self._apply_held(run)
        now_ns = tick.now_ns
        now_s = (now_ns - run.origin_ns) / 1e9
        self._run_schedule(run, now_s)
        self._advance_model(run, now_ns, now_s)
        first_stamp = self.publisher.publish_due(run, now_s)
        if self.clock.mode != WALL:
            self.sink.publish_clock(now_ns)
            if self.publisher.mirror is not None:
                self.publisher.mirror.clock(now_ns)
        stats = run.stats
        # against the clock now, not at the tick's start: the look-ahead process may have
        # computed a block after this tick read the clock (its own clock is then later)
        ahead = int(run.computed_s * 1e9) - (self.clock.now_ns() - run.origin_ns)
        stats.ahead_ns = ahead
        stats.ahead_max_ns = max(stats.ahead_max_ns, ahead)
        if run.recorder is not None:   # (files are split before a sample: publishing)
            run.recorder.tick(tick.wake_ns)
        periodic = now_ns >= self._next_status_ns
        if periodic or run.status_due:
            self.publisher.publish_status(run, now_ns)
        if periodic:
            self._next_status_ns = max(self._next_status_ns + self.status_period_ns,
                                       now_ns - self.status_period_ns)
        done = time.monotonic_ns()
        stats.record_tick(tick.late_ns, done - tick.wake_ns)
        behind = now_ns - run.origin_ns - int(run.published_s * 1e9) if stats.samples else 0
        stats.behind_ns = behind
        if stats.ticks > 1:
            stats.behind_max_ns = max(stats.behind_max_ns, behind)
        if self.timing is not None:
            self.timing.tick(tick, done, self.publisher.tick_samples, run.index, first_stamp)
        self.publisher.tick_samples = 0
        if tick.step is not None:
            self._answer_step(run, tick.step, now_ns, now_s)

    @staticmethod
    def _answer_step(run: Run, step: Step, now_ns: int, now_s: float) -> None:
        """The reply names the new time, the last sample and the last status published, so
        that a client can wait until it has received them."""
        last = sample_stamp_ns(run.origin_ns, run.published_s) if run.stats.samples else -1
        stamps = ",".join(map(str, run.topic_stamps or ()))
        msg = (f"t = {now_s:.9f} s ({now_ns} ns); last sample {last} ns; "
               f"status {run.status_ns} ns; phase {run.phase}; actions {len(run.actions)}; "
               f"refused {len(run.refused)}; topics {stamps}")
        if run.error:
            msg += f"; model failed: {run.error}"
        step.finish(not run.error, msg)

    # ------------------------------------------------------------------ the model
    def _advance_model(self, run: Run, now_ns: int, now_s: float) -> None:
        if run.ahead:
            self._take_lookahead(run, now_ns, now_s)
        elif run.error:
            return
        elif self.clock.mode == WALL:
            if now_s > run.sim.time_s:
                self._compute_inline(run, min(now_s, run.sim.time_s + MAX_CATCHUP_S))
        elif run.sim.stopped:
            # nothing from outside changes the run now: compute ahead in chunks
            if run.computed_s < now_s + 1e-9:
                self._compute_inline(run, now_s + INLINE_CHUNK_S)
        elif now_s > run.sim.time_s:
            self._compute_inline(run, now_s)
            if run.sim.stopped and run.computed_s < now_s + 1e-9:  # (a limit switch)
                self._compute_inline(run, now_s + INLINE_CHUNK_S)

    def _compute_inline(self, run: Run, t_s: float) -> None:
        """Advance the model on this thread and queue the block; hand over after the stop."""
        sim = run.sim
        if sim.stop_time_s is not None and run.anchor is None:   # (after a limit switch)
            run.anchor = _pickled(sim)
        try:
            tel = sim.advance_to(t_s)
            events = sim.pop_events()
        except Exception as exc:  # noqa: BLE001 - e.g. chattering: report, keep the node up
            run.error = f"model failed at t = {sim.time_s:.6f} s: {exc}"
            self.log.error(f"run {run.index}: {run.error}; call reset to start a new run")
            return
        run.blocks.append((tel, events))
        run.computed_s = float(sim.time_s)
        if sim.stop_time_s is not None:
            self._hand_over(run)

    def _hand_over(self, run: Run) -> None:
        """The stop is in: let the look-ahead process compute the rest of the run (wall)."""
        if run.anchor is None:
            run.anchor = _pickled(run.sim)
        worker = self.worker
        if run.ahead or worker is None or not worker.available:
            return
        self._send_to_worker(run)

    def _send_to_worker(self, run: Run) -> None:
        """The look-ahead process continues from ``run.anchor`` under a new id."""
        now_s = (self.clock.now_ns() - run.origin_ns) * 1e-9
        run.ahead_id = (run.index, len(run.actions))
        # if it fails, this thread computes the run from run.sim (the anchor's twin)
        run.ahead = self.worker is not None and self.worker.available and \
            self.worker.hand_over(run.ahead_id, run.anchor, now_s)
        self._next_lookahead_clock_ns = 0

    def _take_lookahead(self, run: Run, now_ns: int, now_s: float) -> None:
        worker = self.worker
        for msg in worker.poll():
            if msg[1] != run.ahead_id:
                continue  # a cancelled run, or a future an action has discarded
            if msg[0] == "block":
                _, _, tel, events, computed = msg
                run.blocks.append((tel, events))
                run.computed_s = computed
            elif msg[0] == "error":
                run.error = msg[2]
                self.log.error(f"run {run.index}: {run.error}; call reset to start a new run")
        if worker.error and not run.error and not run.finished:
            run.error = worker.error
            self.log.error(f"run {run.index}: {run.error}")
        if now_ns >= self._next_lookahead_clock_ns:
            worker.clock(run.ahead_id, now_s)
            self._next_lookahead_clock_ns = now_ns + CLOCK_UPDATE_NS

    # ------------------------------------------------------------------ commands
    def _handle(self, run: Run, cmd: Command) -> None:
        if isinstance(cmd, EmergencyStop):
            self._apply_stop(run, cmd)
        elif isinstance(cmd, StopReleased):
            self._record_stop_msg(run, cmd)
            self.log.info("emergency_stop with data = false received: no action "
                          "(use the reset service to start a new run)")
            cmd.finish(True, "no action")
        elif isinstance(cmd, ApplyAction):
            self._apply_action(run, cmd)
        elif isinstance(cmd, Step):   # a step taken with other commands: the clock's job
            cmd.finish(False, "internal: step outside lockstep")
        else:
            cmd.finish(False, f"unknown command {type(cmd).__name__}")

    # ------------------------------------------------------------------ actions
    def _run_schedule(self, run: Run, now_s: float) -> None:
        """Apply the scenario's faults that are due by ``now_s``, each at its own instant."""
        if run.schedule is None or run.error:
            return
        for t_s, action in run.schedule.due(now_s, run.stop_time_s()):
            cmd = ApplyAction(action=action, source="schedule")
            cmd.t_ns = run.origin_ns + int(round(t_s * 1e9))
            self._apply_action(run, cmd)

    def _apply_action(self, run: Run, cmd: ApplyAction) -> None:
        """Apply one action at its instant, record it (``applied_actions``) and answer."""
        action = cmd.action
        t_s = (cmd.t_ns - run.origin_ns) / 1e9
        if run.error:
            cmd.finish(False, f"{type(action).__name__} not applied: {run.error}; call reset")
            return
        if not isinstance(action, (SensorFault, BrakeFault)):
            if not run.stopped and t_s > run.sim.time_s:
                self._compute_inline(run, t_s)   # the samples up to it (a limit switch?)
            stop_s = run.stop_time_s()
            if stop_s is not None and t_s >= stop_s - time_tolerance(stop_s):
                run.commands.on_stop(stop_s, (run.stop or {}).get("source", "limit_switch"))
            reason = run.commands.refusal(action)
            if reason:
                cmd.finish(False, self._refuse(run, action, reason, cmd.source, t_s))
                return
        try:
            check_action(action)
            if isinstance(action, SensorFault):
                run.sensors.apply(action, t_s)   # acts on the samples published from t_s on
                detail = ""
            else:
                ev = self._apply_model_action(run, action, t_s)
                detail = ev.detail if ev is not None else ""
                if ev is not None:
                    t_s = float(ev.time_s)
        except (ValueError, TypeError, NotImplementedError) as exc:
            # a value no crane can take, or one the model cannot act on: counted like the rest
            cmd.finish(False, self._refuse(run, action, str(exc), cmd.source, t_s))
            return
        cmd.applied_mono_ns = time.monotonic_ns()
        if self.timing is not None:
            self.timing.action(cmd, action, cmd.applied_mono_ns)
        run.commands.on_applied(action)
        if not isinstance(action, SensorFault):
            run.finality.restart()   # the crane changed: it has to settle again
        record = action_record(action, t_s, cmd.source)
        run.actions.append(record)
        stamp = sample_stamp_ns(run.origin_ns, t_s)
        self._emit_action_record(run, record, stamp)
        msg = (f"{type(action).__name__} ({cmd.source}) applied at t = {t_s:.6f} s: "
               f"{json.dumps(action_to_dict(action), sort_keys=True)}"
               + (f" ({detail})" if detail else ""))
        self.log.info(msg)
        cmd.finish(True, msg)

    def _emit_action_record(self, run: Run, record: dict, stamp: int) -> None:
        """An ``applied_actions`` record: published, recorded, and mirrored (Foxglove)."""
        data = encode_string(json.dumps(record, sort_keys=True))
        self.sink.publish_action(data)
        if run.recorder is not None:
            run.recorder.write(self.sink.actions_topic_name, data, stamp, stamp)
        if self.publisher.mirror is not None:
            self.publisher.mirror.write(self.sink.actions_topic_name, data, stamp)

    def _hold(self, run: Run, cmd: ApplyAction) -> None:
        """A command to an output (a brake's release, the speed set-point). In wall mode
        before the stop, the first to its output in a sample period acts when it comes (the
        model advanced to its instant, then applied). Any other is held until the model next
        advances, and a later one to the same output in the same period replaces it (the
        replaced one is recorded as coalesced). So a flood of commands reaches the model as
        about two changes per output and sample before the stop, about one after it (where
        each action re-computes the future from its instant: _rewind_and_apply), and commands act
        in the order they came: while one is held, every command to an output is held. The
        model is not advanced to a held command before it acts (it may yet be coalesced):
        it breaks its motion only where something acts, as a replay of the run does. In
        ``sim`` and ``lockstep`` every command is held to the next advance (runtime/
        commands.py)."""
        slot = command_slot(cmd)
        period = sample_of(cmd, run.origin_ns, run.period_ns)
        if (self.clock.mode == WALL and not run.stopped and not self._held
                and self._acted_in.get(slot) != period):
            self._acted_in[slot] = period
            self._apply_action(run, cmd)
            return
        held = self._held.get(slot)
        if held is not None:
            if same_sample(held, cmd, run.origin_ns, run.period_ns):
                self._record_coalesced(run, held)
            else:
                self._apply_action(run, held)
        self._held[slot] = cmd

    def _apply_held(self, run: Run) -> None:
        if self._held:
            held = sorted(self._held.values(), key=lambda c: c.t_ns)
            self._held.clear()
            for cmd in held:
                self._acted_in[command_slot(cmd)] = sample_of(cmd, run.origin_ns,
                                                              run.period_ns)
                self._apply_action(run, cmd)

    def _record_coalesced(self, run: Run, cmd: ApplyAction) -> None:
        """A command superseded within its sample by a later one to the same output: on
        ``applied_actions`` and in the file with ``coalesced: true``, not applied."""
        t_s = (cmd.t_ns - run.origin_ns) / 1e9
        record = {**action_record(cmd.action, t_s, cmd.source), "coalesced": True}
        run.stats.coalesced_commands += 1
        stamp = sample_stamp_ns(run.origin_ns, max(t_s, 0.0))
        self._emit_action_record(run, record, stamp)
        cmd.finish(True, f"{type(cmd.action).__name__} ({cmd.source}) at t = {t_s:.6f} s "
                         "coalesced: a later command to the same output in the same sample "
                         "period acts instead (recorded, not applied)")

    def note_refused(self, reason: str) -> None:
        """A command refused before it became one (e.g. a malformed message), from any
        thread: counted on the next tick."""
        self._input_refusals.append(reason)

    def _refuse(self, run: Run, action, reason: str, source: str, t_s: float) -> str:
        """Count a command that cannot act (status refused_actions, the run record)."""
        record = {"t_s": float(t_s), "source": source, "reason": reason,
                  **(action_to_dict(action) if action is not None else {"type": "message"})}
        run.refused.append(record)
        msg = (f"{record['type']} ({source}) refused at t = {t_s:.6f} s: {reason}"
               + (f": {json.dumps(action_to_dict(action), sort_keys=True)}"
                  if action is not None else ""))
        self.log.warning(msg)
        run.status_due = True
        return msg

    def _apply_model_action(self, run: Run, action, t_s: float):
        """The simulator applies ``action`` at ``t_s``. Before the stop the model is not
        ahead of the clock: advance it to the instant and apply. After it, the future computed
        so far is void from ``t_s`` on: re-compute from the anchor."""
        sim = run.sim
        if not run.stopped:
            if t_s > sim.time_s:
                self._compute_inline(run, t_s)     # the samples up to the instant
            if not run.stopped:                     # (no limit switch on the way)
                return sim.apply(action, t_s)
        return self._rewind_and_apply(run, action, t_s)

    def _rewind_and_apply(self, run: Run, action, t_s: float):
        """Re-compute the run from ``run.anchor`` to ``t_s``, apply ``action`` there, and put
        that in place of the queued future (the samples before ``t_s`` come out the same: the
        model is deterministic); the look-ahead process, if it had the run, gets the new one."""
        sim = pickle.loads(run.anchor)
        t_s = max(t_s, run.published_s)
        tel = sim.advance_to(t_s) if t_s > sim.time_s else None
        events = sim.pop_events()
        ev = sim.apply(action, t_s)
        if run.ahead:
            self.worker.cancel(run.ahead_id)
        run.blocks.clear()
        run.cur = None
        run.pending_events = []
        if tel is not None:
            new = tel.take(tel.time_s > run.published_s + time_tolerance(run.published_s))
            run.blocks.append((new, [e for e in events if e.time_s > run.released_s]))
        run.anchor = _pickled(sim)
        run.computed_s = float(sim.time_s)
        run.sim = sim
        if run.ahead:
            self._send_to_worker(run)
        return ev

    def _record_stop_msg(self, run: Run, cmd) -> None:
        if run.recorder is not None and cmd.data is not None:
            src = (cmd.info or {}).get("source_timestamp") or cmd.t_ns
            run.recorder.write(self.sink.stop_topic_name, cmd.data, cmd.t_ns, int(src))
        if self.publisher.mirror is not None and cmd.data is not None:
            self.publisher.mirror.write(self.sink.stop_topic_name, cmd.data, cmd.t_ns)

    def _apply_stop(self, run: Run, cmd: EmergencyStop) -> None:
        self._record_stop_msg(run, cmd)
        run.stats.stop_requests += 1
        t_s = (cmd.t_ns - run.origin_ns) / 1e9
        ev = None
        applied_wall = time.monotonic_ns()
        sim = run.sim
        stopped = run.stopped
        if not stopped and not run.error:
            if t_s > sim.time_s:
                self._compute_inline(run, t_s)        # the samples up to the stop instant
            if sim.stop_time_s is None:               # no limit switch on the way
                ev = sim.trigger_emergency_stop(t_s, source=cmd.source)
                applied_wall = time.monotonic_ns()
                if ev is not None:
                    run.computed_s = float(sim.time_s)
                    run.anchor = _pickled(sim)
                    self._hand_over(run)
        if ev is None and run.error and not stopped:
            msg = f"emergency stop ({cmd.source}) not applied: {run.error}; call reset"
            run.last_stop_report = msg
            self.log.error(msg)
            cmd.finish(False, msg)
        elif ev is None:
            run.stats.repeated_stops += 1
            first = run.stop or {"source": "limit_switch", "model_time_s": sim.stop_time_s}
            model_s = first.get("model_time_s")
            msg = (f"emergency stop ({cmd.source}) at t = {t_s:.6f} s changed nothing: the run "
                   f"is already stopped ({first.get('source', '?')} at t = "
                   f"{(model_s if model_s is not None else math.nan):.6f} s, "
                   f"phase {run.phase})")
            run.last_stop_report = msg
            # a flood of repeated stops would flood the log: once a second at most
            self.log.warning(msg, throttle_duration_sec=1.0)
            cmd.finish(True, msg)
            return   # counted on the periodic status; no status of its own (a flood)
        else:
            run.stop = self._stop_record(run, cmd, ev, t_s, applied_wall)
            run.commands.on_stop(float(ev.time_s), cmd.source)
            late = float(ev.time_s) - t_s
            msg = (f"emergency stop ({cmd.source}) applied at t = {float(ev.time_s):.6f} s "
                   f"(clock {run.stop['stamp_ns']} ns)")
            if late > 1e-9:
                msg += f", {late * 1e3:.3f} ms after it was received ({ev.detail})"
            run.last_stop_report = msg
            self.log.info(msg)
            if run.recording is not None:
                run.recording.record_event("stop")
            if self.timing is not None:
                self.timing.stops.append({**run.stop, "applied_monotonic_ns": applied_wall,
                                          "run": run.index})
            cmd.finish(True, msg)
        self.publisher.publish_status(run)

    @staticmethod
    def _stop_record(run: Run, cmd: EmergencyStop, ev, t_s: float, applied_wall: int) -> dict:
        info = cmd.info or {}
        stop: dict[str, Any] = {
            "source": cmd.source,
            "model_time_s": float(ev.time_s),
            "requested_model_time_s": t_s,
            "received_ns": cmd.t_ns,
            "stamp_ns": sample_stamp_ns(run.origin_ns, ev.time_s),
            "apply_delay_ms": (applied_wall - cmd.mono_ns) / 1e6 if cmd.mono_ns else 0.0,
        }
        if info.get("source_timestamp"):
            stop["source_timestamp_ns"] = int(info["source_timestamp"])
            # sender's system clock -> ours (both the system clock, whatever the clock mode)
            stop["latency_ms"] = (cmd.wall_ns - int(info["source_timestamp"])) / 1e6
        if info.get("received_timestamp"):
            stop["rmw_received_ns"] = int(info["received_timestamp"])
        return stop

    def _reset(self, run: Run, cmd: Reset) -> None:
        if run.ahead and self.worker is not None:
            self.worker.cancel(run.ahead_id)
        summary = finish_run(run, "reset")
        new = cmd.run
        self._begin(new)
        mcap = new.path or ("FAILED" if new.record_error else "off")
        msg = (f"run {new.index} started from steady motion at motor_speed_rpm = "
               f"{new.config.motor_speed_rpm:g} (mcap {mcap}); {summary}")
        if new.record_error:   # the reset happened, the recording asked for did not
            msg = f"{new.record_error}; {msg}"
            self.log.error(msg)
        else:
            self.log.info(msg)
        cmd.finish(not new.record_error, msg)


def _pickled(sim) -> bytes:
    """A run's anchor: the simulator as the look-ahead process receives it."""
    return pickle.dumps(sim, protocol=pickle.HIGHEST_PROTOCOL)
