"""Braking summary: the figures a crane engineer reads off one run.

:class:`SummaryAccumulator` takes telemetry blocks as they come (the node) or all at once
(:func:`summarize`, the batch CLI), so both report the same numbers.
"""
from __future__ import annotations

import math
from typing import Iterable

import numpy as np

from .parameters import Config
from .telemetry import PHASE_HELD, PHASE_NAMES, PHASE_RUNNING, Event, Telemetry

_REVERSAL_RPM = 0.5  # motor speed against n0 beyond this counts as a reversal


class SummaryAccumulator:
    """Running extremes, final values and event counts of one run."""

    def __init__(self, config: Config):
        self.config = config
        self.static_rope_force_N = config.payload_mass_kg * config.gravity_m_s2
        self.n0_sign = math.copysign(1.0, config.motor_speed_rpm) if config.motor_speed_rpm else 0.0
        self.stop_time_s: float | None = None
        self.stop_source = ""
        self.held_time_s: float | None = None
        self.last: Telemetry | None = None
        self.first_time_s: float | None = None
        self.length_at_stop: float | None = None
        self.length_at_held: float | None = None
        self.peaks: dict[str, np.ndarray] = {}
        self.mins: dict[str, np.ndarray] = {}
        self.reversed = False
        self.first_grip_s: float | None = None  # first time a brake stuck
        self.brake_bodies = {b.body for b in config.brakes}
        self.events: list[Event] = []
        self.transitions: dict[str, int] = {}

    def update(self, tel: Telemetry, events: Iterable[Event] = ()) -> None:
        for ev in events:
            self.events.append(ev)
            if ev.kind in ("stop", "limit_switch"):
                self.stop_time_s = ev.time_s
                self.stop_source = ev.subject
            elif ev.kind == "held":
                self.held_time_s = ev.time_s
            elif ev.kind == "braking":
                self.held_time_s = None
            if ev.kind in ("stick", "slip"):
                self.transitions[ev.subject] = self.transitions.get(ev.subject, 0) + 1
            if ev.kind == "stick" and ev.subject in self.brake_bodies and self.first_grip_s is None:
                self.first_grip_s = ev.time_s
        if not len(tel):
            return
        if self.first_time_s is None:
            self.first_time_s = float(tel.time_s[0])
        self.last = tel
        after = tel.phase != PHASE_RUNNING
        if self.stop_time_s is None and tel.stop_time_s is not None:
            self.stop_time_s = tel.stop_time_s
        if self.length_at_stop is None and after.any():
            self.length_at_stop = float(tel.rope_length_m[np.argmax(after)])
        held = tel.phase == PHASE_HELD
        if held.any():
            if self.length_at_held is None or not (tel.phase[0] == PHASE_HELD):
                self.length_at_held = float(tel.rope_length_m[np.argmax(held)])
        elif after.any():
            self.length_at_held = None
        if not after.any():
            return
        sl = slice(int(np.argmax(after)), None) if after[int(np.argmax(after)):].all() else after
        for name in ("shaft_torque_Nm", "rope_force_N", "girder_moment_Nm", "friction_power_W",
                     "brake_torque_Nm"):
            hi, lo = _column_extremes(getattr(tel, name)[sl])
            self.peaks[name] = hi if name not in self.peaks else np.maximum(self.peaks[name], hi)
            self.mins[name] = lo if name not in self.mins else np.minimum(self.mins[name], lo)
        # the load drives the mechanism backwards before any brake grips (paper Fig. 12)
        times = tel.time_s[sl]
        before_grip = times < (self.first_grip_s if self.first_grip_s is not None else np.inf)
        if self.n0_sign and before_grip.any():
            against = tel.motor_speed_rpm[sl][before_grip] * self.n0_sign < -_REVERSAL_RPM
            self.reversed |= bool(against.any())

    def as_dict(self) -> dict:
        """The summary; keys with units. Values are None where not (yet) defined."""
        tel = self.last
        out: dict = {
            "stop_time_s": self.stop_time_s,
            "stop_source": self.stop_source,
            "final_phase": PHASE_NAMES[int(tel.phase[-1])] if tel is not None and len(tel) else None,
            "simulated_time_s": (float(tel.time_s[-1]) - (self.stop_time_s if self.stop_time_s is not None
                                                          else self.first_time_s))
            if tel is not None and len(tel) else 0.0,
            "braking_time_s": (self.held_time_s - self.stop_time_s)
            if self.held_time_s is not None and self.stop_time_s is not None else None,
            "braking_distance_m": abs(self.length_at_held - self.length_at_stop)
            if self.length_at_held is not None and self.length_at_stop is not None else None,
            "static_rope_force_N": self.static_rope_force_N,
            "reversed_before_stop": self.reversed,
            "events": len(self.events),
        }
        if tel is None or not self.peaks:
            return out
        pk, mn = self.peaks, self.mins
        out.update({
            "peak_rope_force_N": float(pk["rope_force_N"][()]),
            "min_rope_force_N": float(mn["rope_force_N"][()]),
            "dynamic_factor": float(pk["rope_force_N"][()]) / self.static_rope_force_N,
            "peak_girder_moment_Nm": float(pk["girder_moment_Nm"][()]),
            "min_girder_moment_Nm": float(mn["girder_moment_Nm"][()]),
            "peak_shaft_torque_Nm": dict(zip(tel.shaft_names, map(float, pk["shaft_torque_Nm"]))),
            "min_shaft_torque_Nm": dict(zip(tel.shaft_names, map(float, mn["shaft_torque_Nm"]))),
            "shaft_torque_range_Nm": dict(zip(tel.shaft_names, map(float, pk["shaft_torque_Nm"]
                                                                   - mn["shaft_torque_Nm"]))),
            "final_shaft_torque_Nm": dict(zip(tel.shaft_names, map(float, tel.shaft_torque_Nm[-1]))),
            "final_brake_torque_Nm": dict(zip(tel.brake_names, map(float, tel.brake_torque_Nm[-1]))),
            "peak_brake_torque_Nm": dict(zip(tel.brake_names, map(float, np.maximum(
                np.abs(pk["brake_torque_Nm"]), np.abs(mn["brake_torque_Nm"]))))),
            "friction_work_J": dict(zip(tel.brake_names, map(float, tel.friction_work_J[-1]))),
            "peak_friction_power_W": dict(zip(tel.brake_names, map(float, pk["friction_power_W"]))),
            "stick_slip_transitions": {name: self._transitions_of(name) for name in tel.brake_names},
            "final_resistance_torque_Nm": float(tel.resistance_torque_Nm[-1]),
            "final_rope_force_N": float(tel.rope_force_N[-1]),
        })
        return out

    def _transitions_of(self, brake_name: str) -> int:
        body = next(b.body for b in self.config.brakes if b.name == brake_name)
        return self.transitions.get(body, 0)


def _column_extremes(values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Max and min of each column of (K,) or (K, C) samples.

    Columns are reduced as contiguous rows of the transpose: numpy's reduction over
    axis 0 of a narrow (K, C) array runs an inner loop of length C, ten times slower.
    """
    if values.ndim == 1:
        return values.max(), values.min()
    cols = np.ascontiguousarray(values.T)
    return cols.max(axis=1), cols.min(axis=1)


def summarize(tel: Telemetry, events: Iterable[Event], config: Config) -> dict:
    acc = SummaryAccumulator(config)
    acc.update(tel, events)
    return acc.as_dict()
