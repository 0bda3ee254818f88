"""Sensor faults during a run: a reading that freezes, drops out or is offset.

A fault acts on the delivered reading (after the measurement chain), from the first sample at or
after the instant it was applied, until another fault (or ``none``) replaces it:

=========  ==========================================================================
``stuck``   the reading stays at the last value delivered before the fault
``dropout`` no reading at all: the sensor's topic publishes nothing (NaN in tables)
``bias``    ``value`` is added, in the sensor's unit: N (load cell), m (hook position),
            rad/s on an encoder's speed, whose angle then drifts by value x time, as a
            slipping encoder wheel's would
``none``    the sensor delivers its true conditioned reading again
=========  ==========================================================================

The sensor itself keeps measuring underneath (its lag and window go on), so a recovered
sensor reads what a healthy one would.
"""
from __future__ import annotations

import numpy as np

from crane_brake_sim.model.actions import SENSOR_FAULT_MODES, SensorFault
from crane_brake_sim.model.faults import SENSOR_NAMES
ENCODERS = ("motor_encoder", "drum_encoder")


def check_sensor_fault(fault: SensorFault) -> None:
    """ValueError naming what is wrong with ``fault``."""
    if fault.sensor not in SENSOR_NAMES:
        raise ValueError(f"sensor {fault.sensor!r} is not a sensor; allowed: "
                         f"{', '.join(SENSOR_NAMES)}")
    if fault.mode not in SENSOR_FAULT_MODES:
        raise ValueError(f"sensor fault mode {fault.mode!r} for {fault.sensor} is not allowed; "
                         f"allowed: {', '.join(SENSOR_FAULT_MODES)}")
    if not np.isfinite(fault.value):
        raise ValueError(f"sensor fault value {fault.value!r} for {fault.sensor} must be finite")


def _ns(t_s: float) -> int:
    return int(round(float(t_s) * 1e9))


def sensor_fault_of_json(text: str) -> SensorFault:
    """The SensorFault of a ``sensor_fault`` message; ValueError naming what is wrong."""
    import json

    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"not JSON ({exc}): {text!r}") from None
    if not isinstance(data, dict) or set(data) - {"sensor", "mode", "value"} \
            or not {"sensor", "mode"} <= set(data):
        raise ValueError(f"{text!r}: must be an object with sensor, mode and optionally value")
    try:
        fault = SensorFault(str(data["sensor"]), str(data["mode"]), float(data.get("value", 0.0)))
    except (TypeError, ValueError):
        raise ValueError(f"{text!r}: value must be a number") from None
    check_sensor_fault(fault)
    return fault


class _SensorFaultTrack:
    """The faults of one sensor over time, and the last value it delivered."""

    def __init__(self, n_outputs: int, encoder: bool):
        self.changes: list[tuple[float, SensorFault]] = []
        self.current = SensorFault("", "none")
        self.since_s = 0.0
        self.last = [np.nan] * n_outputs      # last delivered (finite) reading of each output
        self.held: list[float] | None = None  # what a stuck sensor delivers
        self.encoder = encoder

    def add(self, t_s: float, fault: SensorFault) -> None:
        self.changes.append((t_s, fault))
        self.changes.sort(key=lambda c: c[0])

    def filter(self, times: np.ndarray, outputs: list[np.ndarray]) -> list[np.ndarray]:
        outs = [np.array(o, dtype=float, copy=True) for o in outputs]
        n = len(times)
        # instants compared on the sample grid in integer nanoseconds (the stamps' rule): a
        # fault at 0.31 + 0.1 s acts on the sample at 0.41 s, whatever the round-off
        times_ns = np.rint(np.asarray(times, dtype=float) * 1e9).astype(np.int64)
        k = 0
        while k < n:
            # the fault in force at sample k: take every change at or before its instant
            while self.changes and _ns(self.changes[0][0]) <= times_ns[k]:
                t_change, fault = self.changes.pop(0)
                before = [o[k - 1] if k else np.nan for o in outs]
                self._enter(fault, t_change, before, [o[k] for o in outs])
            k_end = n if not self.changes else int(np.searchsorted(
                times_ns, _ns(self.changes[0][0]), side="left"))
            k_end = max(k_end, k + 1)
            self._act(times[k:k_end], [o[k:k_end] for o in outs])
            k = k_end
        for i, o in enumerate(outs):
            finite = o[np.isfinite(o)]
            if finite.size:
                self.last[i] = float(finite[-1])
        return outs

    def _enter(self, fault: SensorFault, t_s: float, before: list[float],
               first: list[float]) -> None:
        self.current, self.since_s = fault, t_s
        self.held = None
        if fault.mode == "stuck":
            # the last value delivered before the fault: earlier in this block, else in an
            # earlier block, else (a fault at the very first sample) that sample's reading
            self.held = [next((v for v in (b, last, f) if np.isfinite(v)), np.nan)
                         for b, last, f in zip(before, self.last, first)]

    def _act(self, t: np.ndarray, parts: list[np.ndarray]) -> None:
        mode, value = self.current.mode, self.current.value
        if mode == "stuck":
            for p, h in zip(parts, self.held):
                p[:] = h
        elif mode == "dropout":
            for p in parts:
                p[:] = np.nan
        elif mode == "bias":
            if self.encoder:             # (angle, speed): the speed offset, the angle drifting
                parts[0] += value * (t - self.since_s)
                parts[1] += value
            else:
                parts[0] += value


class SensorFaults:
    """Every sensor's fault track; :meth:`apply` schedules, :meth:`filter` acts."""

    def __init__(self):
        self._tracks = {name: _SensorFaultTrack(2 if name in ENCODERS else 1, name in ENCODERS)
                        for name in SENSOR_NAMES}
        self.applied: list[tuple[float, SensorFault]] = []

    def apply(self, fault: SensorFault, t_s: float) -> None:
        check_sensor_fault(fault)
        self._tracks[fault.sensor].add(float(t_s), fault)
        self.applied.append((float(t_s), fault))

    def current(self, sensor: str) -> SensorFault:
        return self._tracks[sensor].current

    def filter(self, sensor: str, times: np.ndarray, outputs: list[np.ndarray]):
        track = self._tracks[sensor]
        if not track.changes and track.current.mode == "none":
            for i, o in enumerate(outputs):     # healthy: only remember the last reading
                if len(o):
                    track.last[i] = float(o[-1])
            return outputs
        return track.filter(times, outputs)
