"""Per-tick timing of the simulation loop for the benchmarks (the node's ``timing_log``
parameter: written as ``.npz`` when the node ends): ticks, stops and applied actions."""
from __future__ import annotations

import array
import math
from pathlib import Path

import numpy as np

from crane_brake_sim.runtime.clock import Tick
from crane_brake_sim.runtime.commands import ApplyAction


class TimingLog:
    """Per-tick timing for ``bench/node_timing.py`` (written as ``.npz`` at shutdown)."""

    FIELDS = ("scheduled_ns", "wake_ns", "done_ns", "samples", "run", "node_ns",
              "first_stamp_ns")

    def __init__(self, path: str):
        self.path = Path(path)
        self.columns = {name: array.array("q") for name in self.FIELDS}
        self.stops: list[dict] = []
        self.actions: list[tuple] = []

    def action(self, cmd: ApplyAction, action, applied_mono_ns: int) -> None:
        """An action applied in the model: its source, set-point (a speed command's rpm, a
        brake release 1/0, else NaN) and instants (bench/fieldbus_latency.py matches them
        to the writes that caused them)."""
        value = getattr(action, "rpm", None)
        if value is None:
            value = float(getattr(action, "released", math.nan))
        self.actions.append((cmd.source, type(action).__name__, float(value),
                             cmd.received_mono_ns, cmd.mono_ns, applied_mono_ns))

    def tick(self, tick: Tick, done_ns: int, samples: int, run: int, first_stamp: int) -> None:
        c = self.columns
        c["scheduled_ns"].append(tick.wake_ns - tick.late_ns)
        c["wake_ns"].append(tick.wake_ns)
        c["done_ns"].append(done_ns)
        c["samples"].append(samples)
        c["run"].append(run)
        c["node_ns"].append(tick.now_ns)
        c["first_stamp_ns"].append(first_stamp)

    def write(self, period_ns: int) -> None:
        arrays = {k: np.frombuffer(v, dtype=np.int64) for k, v in self.columns.items()}
        for key in ("source_timestamp_ns", "received_ns", "rmw_received_ns", "stamp_ns",
                    "applied_monotonic_ns"):
            arrays["stop_" + key] = np.array([s.get(key, -1) for s in self.stops],
                                             dtype=np.int64)
        for key in ("model_time_s", "apply_delay_ms", "requested_model_time_s"):
            arrays["stop_" + key] = np.array([s.get(key, math.nan) for s in self.stops])
        acts = self.actions
        arrays["action_source"] = np.array([a[0] for a in acts], dtype=str)
        arrays["action_type"] = np.array([a[1] for a in acts], dtype=str)
        arrays["action_value"] = np.array([a[2] for a in acts], dtype=float)
        for i, key in enumerate(("received_mono_ns", "queued_mono_ns", "applied_mono_ns"), 3):
            arrays["action_" + key] = np.array([a[i] for a in acts], dtype=np.int64)
        arrays["period_ns"] = np.array([period_ns])
        self.path.parent.mkdir(parents=True, exist_ok=True)
        np.savez(self.path, **arrays)
