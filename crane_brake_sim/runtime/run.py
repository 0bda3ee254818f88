"""One run of the node: a simulator from steady motion, its summary, its MCAP file, its figures.

:func:`prepare_run` builds a run (the simulator, the summary accumulator, the fast encoder);
:class:`RunRecording` is the one way a run becomes a file: open it with the node's topics and
the run's parameters (:meth:`~RunRecording.open`), add the run record when the run starts,
when it stops and when it ends (:meth:`~RunRecording.write_run_record`), and finish it with the
braking summary (:meth:`~RunRecording.finish`). No ROS here: the node passes its topic table.
"""
from __future__ import annotations

import collections
import json
import math
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from crane_brake_sim.model.parameters import Config
from crane_brake_sim.recording import run_metadata as run_meta
from crane_brake_sim.recording.node_interface import format_value as _fmt
from crane_brake_sim.recording.recorder import RunRecorder

LAG_WINDOW = 1024         # ticks kept for the lag percentiles on status


def flat_summary(summary: dict[str, Any]) -> dict[str, str]:
    """The summary dict flattened to ``key`` / ``key.sub`` text values."""
    out: dict[str, str] = {}
    for key, value in summary.items():
        if isinstance(value, dict):
            for sub, v in value.items():
                out[f"{key}.{sub}"] = _fmt(v)
        else:
            out[key] = _fmt(value)
    return out


@dataclass
class RunStats:
    """The real-time figures of one run (status ``real-time`` and the run record)."""

    ticks: int = 0
    missed_ticks: int = 0
    samples: int = 0
    lag_ns: int = 0
    lag_max_ns: int = 0
    tick_max_ns: int = 0
    behind_ns: int = 0
    behind_max_ns: int = 0
    ahead_ns: int = 0               # model time computed beyond the clock (queued samples)
    ahead_max_ns: int = 0
    lags: np.ndarray = field(default_factory=lambda: np.zeros(LAG_WINDOW, dtype=np.int64))
    stop_requests: int = 0
    repeated_stops: int = 0
    coalesced_commands: int = 0     # superseded within their sample (runtime/commands.py)
    started_monotonic_ns: int = 0

    def lag_p99_ms(self) -> float:
        n = min(self.ticks, LAG_WINDOW)
        lags = self.lags[:n] if self.ticks < LAG_WINDOW else self.lags
        return float(np.percentile(lags, 99)) / 1e6 if n else 0.0

    def record_tick(self, late_ns: int, busy_ns: int) -> None:
        self.ticks += 1
        self.lag_ns = late_ns
        self.lags[self.ticks % LAG_WINDOW] = late_ns
        self.lag_max_ns = max(self.lag_max_ns, late_ns)
        self.tick_max_ns = max(self.tick_max_ns, busy_ns)


@dataclass
class Run:
    """One run (see the module docstring).

    Before the stop the loop advances ``sim`` itself, tick by tick (steady motion is a
    closed-form solution and cheap). Once the stop has been applied nothing from outside can
    change the run's future, so it is computed ahead of the clock, in chunks (``blocks``), by
    the look-ahead process (wall clock) or by the loop (sim and lockstep); the loop publishes
    each sample when the clock reaches it.
    """

    index: int
    config: Config
    sim: Any
    acc: Any
    period_ns: int
    encoder: Any = None             # SampleEncoder, or None: rclpy serialization
    sensors: Any = None             # SensorSet: what the safety controller's sensors read
    sensor_encoder: Any = None      # SensorEncoder
    origin_ns: int = 0
    recording: "RunRecording | None" = None
    blocks: collections.deque = field(default_factory=collections.deque)  # (Telemetry, events)
    cur: Any = None                 # the block being published
    cur_k: int = 0                  # next sample of ``cur`` to publish
    pending_events: list = field(default_factory=list)  # events not yet due
    computed_s: float = 0.0         # model time the queued blocks reach
    ahead: bool = False             # the look-ahead process owns the model
    error: str = ""
    stats: RunStats = field(default_factory=RunStats)
    stop: dict | None = None        # the applied stop: source, times
    last_stop_report: str = ""
    last_block: Any = None          # last published sample (for status)
    last_k: int = -1
    status_ns: int = -1             # stamp of the last status (one status per sample instant)
    status_due: bool = False        # a status was held back for the next sample instant
    published_s: float = -math.inf  # model time of the last published sample
    phase: str = "running"
    finished: bool = False
    start_warning: str = ""         # e.g. the run starts at a limit switch
    record_error: str = ""          # recording asked for, and the file could not be set up
    # after the stop: the simulator pickled at an instant no later than any action still to
    # come (the stop, or the last action); an action re-computes the run from it
    anchor: bytes | None = None
    ahead_id: Any = None            # the look-ahead process's id of this run's model
    released_s: float = -math.inf   # events up to this model time have been released
    actions: list = field(default_factory=list)   # applied actions (dicts, JSON-able)
    schedule: Any = None            # the scenario's faults: schedule (FaultSchedule)
    outcome: str = ""               # held / drive_holding / drive_creeping / runaway /
                                    # load_dropped / rope_slack / overload
    commands: Any = None            # CommandState: set-point and release outputs (refusals)
    finality: Any = None            # FinalityTracker: is the outcome final
    refused: list = field(default_factory=list)   # refused commands (dicts, JSON-able)
    #: stamp of the last published message of each telemetry topic (the sink's order; -1:
    #: none yet): a sensor in dropout publishes nothing, and a step reply says so
    topic_stamps: list | None = None

    @property
    def path(self) -> str:
        return str(self.recording.path) if self.recording is not None else ""

    @property
    def recorder(self) -> RunRecorder | None:
        return self.recording.recorder if self.recording is not None else None

    def stop_time_s(self) -> float | None:
        """Model time of the applied stop (or the limit switch), None before it."""
        if self.stop is not None:
            return float(self.stop["model_time_s"])
        return self.sim.stop_time_s

    @property
    def stopped(self) -> bool:
        """A stop was applied, the model was handed to the look-ahead process (only ever after
        the stop; this process's copy of the simulator then keeps its stop pending for good),
        or the simulator has a stop, pending or applied (a limit switch crossed on the way, not
        yet published). Nothing may advance ``sim`` in this process after the hand-over."""
        return self.stop is not None or self.ahead or self.sim.stopped


def prepare_run(config: Config, index: int, encoder_for) -> Run:
    """A new run from steady motion (the simulator imported lazily: it is heavy)."""
    from crane_brake_sim.model.parameters import limit_switch_at_start
    from crane_brake_sim.model.summary import SummaryAccumulator
    from crane_brake_sim.numerics.simulator import BrakingSimulator
    from crane_brake_sim.recording.cdr import SensorEncoder
    from crane_brake_sim.sensors import SensorSet

    sim = BrakingSimulator(config, sample_rate_hz=config.publish_rate_hz, start_time_s=0.0)
    run = Run(index=index, config=config, sim=sim, acc=SummaryAccumulator(config),
              period_ns=max(1, int(round(1e9 / config.publish_rate_hz))))
    run.encoder = encoder_for(config, BrakingSimulator)
    run.sensors = SensorSet(config, config.publish_rate_hz)
    run.sensor_encoder = SensorEncoder()
    from crane_brake_sim.model.faults import FaultSchedule

    run.schedule = FaultSchedule(config, start_time_s=0.0)  # the run clock starts at 0
    at_limit = limit_switch_at_start(config)
    if at_limit:  # the run would end before a controller could act
        run.start_warning = f"limit switch at start: {at_limit}"
    return run


@dataclass
class RecordingSpec:
    """What the node tells a recording about itself."""

    topics: list[tuple[str, str, Any]]   # (full topic name, type name, offered QoS)
    producer: str                        # "brake_sim_node"
    node: str                            # fully qualified node name
    config_file: str
    package_version: str
    file_prefix: str                     # "<node>_<date>-<time>_<pid>"
    clock: dict[str, Any]                # clock mode and its settings (run metadata)


MESSAGE_OVERHEAD_BYTES = 31 + 16  # an MCAP message record's header and its index entry


class RunRecording:
    """A run's MCAP file (see the module docstring)."""

    def __init__(self, run: Run, spec: RecordingSpec, log):
        self.run = run
        self.spec = spec
        self.log = log
        self.directory = Path(run.config.record_dir).expanduser()
        self.part = 0                    # file index within the run (rosbag2-style splits)
        self.file_start_s = 0.0          # model time of the file's first sample
        self._max_bytes = float(run.config.values.get("record_max_size_mb") or 0) * 1e6
        self._max_s = float(run.config.values.get("record_max_duration_s") or 0)
        self.samples_in_file = 0
        self.last_sample_s = 0.0
        self._closing_bytes = 0
        self._open_file()

    def _file_name(self, part: int) -> str:
        base = f"{self.spec.file_prefix}_run{self.run.index:03d}"
        return f"{base}.mcap" if part == 0 else f"{base}_{part}.mcap"

    def _open_file(self) -> None:
        self.path = self.directory / self._file_name(self.part)
        self.recorder = RunRecorder(self.path)
        try:
            for topic, type_name, qos in self.spec.topics:
                self.recorder.add_topic(topic, type_name, qos)
            run_meta.write_parameters(self.recorder, self.run.config.values,
                                      config_file=self.spec.config_file,
                                      producer=self.spec.producer,
                                      package_version_=self.spec.package_version,
                                      extra={"node": self.spec.node, "run": self.run.index,
                                             "file_index": self.part, **self.spec.clock})
        except BaseException:
            self.recorder.discard()   # no half-set-up (header-only) file left behind
            raise
        self.samples_in_file = 0
        # the closing section repeats the schemas and channels and adds the indexes and the
        # run's records: reserve twice what the opening section took
        self._closing_bytes = 2 * self.recorder.size_estimate()

    def write_sample(self, topics, datas, stamp_ns: int, t_s: float, summary) -> None:
        """One sample into the current file, or into the next one if this sample would take
        the current file past ``record_max_duration_s`` or ``record_max_size_mb`` (checked
        before every sample, so a lockstep step of many samples splits as often as needed, and
        a new file is only opened for a sample: none ends with a status alone). ``summary``:
        a callable giving the summary so far (for the finished file)."""
        if self.samples_in_file and self._split_due(datas, t_s):
            self.split(summary(), t_s)
            if self.run.recording is not self:  # the next file could not be opened
                return
        self.recorder.write_sample(topics, datas, stamp_ns)
        self.samples_in_file += 1
        self.last_sample_s = t_s

    def _split_due(self, datas, t_s: float) -> bool:
        if self._max_s and t_s - self.file_start_s > self._max_s + 1e-9:
            return True
        if self._max_bytes:
            sample = sum(len(d) + MESSAGE_OVERHEAD_BYTES for d in datas if d is not None)
            # what the file holds, this sample, and its closing section (summary, indexes,
            # the run's records: about what its opening section took)
            need = self.recorder.size_estimate() + sample + self._closing_bytes
            return need > self._max_bytes
        return False

    def split(self, summary: dict[str, str], next_start_s: float) -> None:
        """Finish the current file (complete, with the run's metadata so far) and go on in the
        next one; called between samples, so a sample's topics are all in one file."""
        nxt = self._file_name(self.part + 1)
        self.finish("split", summary, {"continued_in": nxt})
        self.part += 1
        self.file_start_s = next_start_s
        try:
            self._open_file()
        except Exception as exc:  # noqa: BLE001 - telemetry goes on without a file
            self.run.record_error = (f"recording failed: cannot open {self.directory / nxt}: "
                                     f"{exc}")
            self.log.error(self.run.record_error)
            self.run.recording = None
            return
        self.record_event("split")

    @classmethod
    def open(cls, run: Run, spec: RecordingSpec, log) -> "RunRecording | None":
        if not run.config.record:
            return None
        try:
            return cls(run, spec, log)
        except Exception as exc:  # noqa: BLE001 - keep simulating without a recording
            run.record_error = (f"recording failed: cannot write run {run.index} to "
                                f"record_dir {run.config.record_dir}: {exc}")
            log.error(run.record_error)
            return None

    def write_run_record(self, extra: dict[str, Any] | None = None) -> None:
        """A ``crane_brake_sim.run`` record (stop instant, sample grid, clock origin): when the
        run starts (no stop yet), when the stop is applied (a killed node still has them) and
        again, with the run's figures, when the run ends (the last one counts)."""
        run = self.run
        stop = run.stop or {}
        data: dict[str, Any] = {"node": self.spec.node, "run": run.index, **self.spec.clock}
        for key, value in stop.items():
            if key == "detail":
                data["stop_detail"] = value
            elif key not in ("source", "model_time_s"):
                data[f"stop.{key}"] = value
        if run.actions:
            data["actions"] = json.dumps(run.actions, sort_keys=True)
        if run.refused:
            data["refused"] = json.dumps(run.refused, sort_keys=True)
        if run.outcome:
            data["outcome"] = run.outcome
            if run.finality is not None:
                data["outcome_final"] = ("true" if run.finality.is_final(run.outcome)
                                         else "false")   # (as status says it)
        data.update(extra or {})
        run_meta.write_run(self.recorder, stop_time_s=stop.get("model_time_s"),
                           stop_source=stop.get("source", ""),
                           sample_rate_hz=run.config.publish_rate_hz, start_time_s=0.0,
                           origin_ns=run.origin_ns, producer=self.spec.producer,
                           package_version_=self.spec.package_version,
                           extra={k: v for k, v in data.items()
                                  if not (isinstance(v, float) and not math.isfinite(v))})

    def record_event(self, what: str) -> None:
        """The run started or stopped: its record goes to the file at once."""
        try:
            self.write_run_record()
        except Exception as exc:  # noqa: BLE001 - written again at the end
            self.log.error(f"run {self.run.index}: run record ({what}) not written: {exc!r}")

    def finish(self, reason: str, summary: dict[str, str],
               extra: dict[str, Any] | None = None) -> None:
        run, stats = self.run, self.run.stats
        try:
            self.write_run_record({
                **(extra or {}), "file_index": self.part,
                "finished_by": reason,
                "model_time_s": max(run.published_s, self.last_sample_s),
                "ticks": stats.ticks, "missed_ticks": stats.missed_ticks,
                "lag_max_ms": stats.lag_max_ns / 1e6, "tick_max_ms": stats.tick_max_ns / 1e6,
                "stop_requests": stats.stop_requests, "repeated_stops": stats.repeated_stops})
        except Exception as exc:  # noqa: BLE001 - still finish the file
            self.log.error(f"run metadata of {self.path} not written: {exc!r}")
        try:
            self.recorder.close({"braking_summary": summary})
            self.log.info(f"run {run.index} recorded: {self.path} "
                          f"({self.recorder.messages_written} messages, {reason})")
        except Exception as exc:  # noqa: BLE001
            self.log.error(f"finishing {self.path} failed: {exc!r}")


def finish_run(run: Run, reason: str) -> str:
    """Finish the run's MCAP file with the summary metadata; returns a one-line summary."""
    if run.finished:
        return ""
    run.finished = True
    try:
        summary = run.acc.as_dict()
    except Exception as exc:  # noqa: BLE001
        summary = {"error": repr(exc)}
    if run.recording is not None:
        run.recording.finish(reason, flat_summary(summary))
    bt = summary.get("braking_time_s")
    bd = summary.get("braking_distance_m")
    braking = (f"braking_time_s = {_fmt(bt)}, braking_distance_m = {_fmt(bd)}"
               if bt is not None else f"not held (phase {summary.get('final_phase')})")
    return f"run {run.index} finished ({reason}): {braking}, mcap {run.path or 'off'}"


def outcome_geometry(run: Run) -> dict[str, Any]:
    """The true drum angle and hook position at the stop and at held (exact, from the
    model's events), and the geometry that relates them: hook travel = r x drum rotation,
    r = drum radius / reeving."""
    rope = run.config.rope
    r = rope.drum_radius_m / rope.reeving
    out: dict[str, Any] = {"drum_radius_m": rope.drum_radius_m, "reeving": rope.reeving,
                           "hook_travel_per_drum_rad_m": repr(r)}
    acc = run.acc
    for name, pos in (("stop", getattr(acc, "stop_position", None)),
                      ("held", getattr(acc, "held_position", None))):
        if pos:
            # the rope paid out since the start, over r: the drum's rotation (+ hoisting)
            out[f"{name}_drum_angle_rad"] = repr(
                (run.config.rope_length_m - float(pos["rope_length_m"])) / r)
            out[f"{name}_hook_position_m"] = repr(float(pos["hook_position_m"]))
    return out


def file_prefix(node_name: str, started: str) -> str:
    return f"{node_name}_{started}_{os.getpid()}"


def realtime_status(run: Run, clock_status: dict[str, Any], lookahead: str,
                    pending: str) -> dict[str, Any]:
    """The ``real-time`` entry of status: clock, run, timing, look-ahead, MCAP, stops."""
    s = run.stats
    wall = clock_status.get("clock_mode") == "wall"
    rt: dict[str, Any] = {
        "level": 1 if (wall and s.missed_ticks) else 0,
        "message": (f"{s.missed_ticks} missed ticks" if (wall and s.missed_ticks) else
                    "real time held" if wall else f"{clock_status['clock_mode']} time"),
        **clock_status,
        "run": run.index,
        "run_origin_ns": run.origin_ns,
        "publish_rate_hz": run.config.publish_rate_hz,
        "ticks": s.ticks,
        "missed_ticks": s.missed_ticks,
        "samples": s.samples,
        "lag_ms": s.lag_ns / 1e6,
        "lag_p99_ms": s.lag_p99_ms(),
        "lag_max_ms": s.lag_max_ns / 1e6,
        "tick_max_ms": s.tick_max_ns / 1e6,
        "model_behind_ms": s.behind_ns / 1e6,
        "model_behind_max_ms": s.behind_max_ns / 1e6,
        "model_ahead_ms": s.ahead_ns / 1e6,
        "model_ahead_max_ms": s.ahead_max_ns / 1e6,
        "queued_blocks": len(run.blocks) + (run.cur is not None),
        "mcap_file": run.path,
        "mcap_messages": run.recorder.messages_written if run.recorder else 0,
        "lookahead": lookahead,
        "stop_requests": s.stop_requests,
        "repeated_stops": s.repeated_stops,
        "last_stop_report": run.last_stop_report,
        "applied_actions": len(run.actions),
        "coalesced_commands": s.coalesced_commands,
        "last_action": "",
        "refused_actions": len(run.refused),
        "last_refused": (f"{run.refused[-1]['type']} ({run.refused[-1]['source']}) at t = "
                         f"{run.refused[-1]['t_s']:.6f} s: {run.refused[-1]['reason']}"
                         if run.refused else ""),
        "outcome": run.outcome,
    }
    if run.finality is not None:
        rt.update(run.finality.status(run.outcome))
    rt.update(outcome_geometry(run))
    if run.actions:
        last = run.actions[-1]
        rt["last_action"] = (f"{last['type']} ({last['source']}) at t = {last['t_s']:.6f} s: "
                             + ", ".join(f"{k} = {v}" for k, v in sorted(last.items())
                                         if k not in ("type", "source", "t_s")
                                         and v is not None))
    if not wall:
        elapsed = (time.monotonic_ns() - s.started_monotonic_ns) * 1e-9
        rt["achieved_real_time_factor"] = (max(run.published_s, 0.0) / elapsed
                                           if elapsed > 0 else 0.0)
    if run.stop:
        for k, v in run.stop.items():  # floats in full (repr) so readers get the instant
            rt[f"stop.{k}"] = repr(v) if isinstance(v, float) else v
    rt["pending_until_reset"] = pending
    if run.start_warning:
        rt["start_warning"] = run.start_warning
        if rt["level"] < 1:
            rt["level"], rt["message"] = 1, run.start_warning
    if run.record_error:    # asked for and not written: an error every run until it works
        rt["level"], rt["message"] = 2, run.record_error
    if run.recorder is not None and run.recorder.error is not None:
        rt["level"] = 2
        rt["message"] = (f"recording failed: MCAP writer of {run.path} failed: "
                         f"{run.recorder.error!r}")
    if run.error:
        rt["level"] = 2
        rt["message"] = run.error
    return rt
