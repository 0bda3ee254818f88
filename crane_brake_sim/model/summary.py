"""Braking summary: the figures a crane engineer reads off one run.

:class:`SummaryAccumulator` takes telemetry blocks as they come (the node) or all at once
(:func:`summarize`, the batch CLI), so both report the same numbers.
"""
from __future__ import annotations

import bisect
import math
from functools import lru_cache
from typing import Iterable

import numpy as np

from ..numerics import kernels
from .parameters import Config, stop_category
from .telemetry import PHASE_HELD, PHASE_NAMES, PHASE_RUNNING, Event, ExactExtrema, Telemetry

_REVERSAL_RPM = 0.5  # motor speed against n0 beyond this counts as a reversal

# The quantities whose largest and smallest values the summary reports, with their instants.
_EXTREME_FIELDS = ("shaft_torque_Nm", "rope_force_N", "girder_moment_Nm", "friction_power_W",
                   "brake_torque_Nm")
_EMPTY = np.zeros(0)  # (no extrema located: the kernels read it, never write it)


class SummaryAccumulator:
    """Running extremes, final values and event counts of one run."""

    def __init__(self, config: Config):
        self.config = config
        self.static_rope_force_N = config.payload_mass_kg * config.gravity_m_s2
        self.n0_sign = math.copysign(1.0, config.motor_speed_rpm) if config.motor_speed_rpm else 0.0
        self.stop_time_s: float | None = None
        self.stop_source = ""
        self.held_time_s: float | None = None
        self.outcome = ""                         # "" while undecided
        self.outcome_time_s: float | None = None
        self.last: Telemetry | None = None
        self.first_time_s: float | None = None
        self.length_at_stop: float | None = None
        self.length_at_held: float | None = None
        self.peaks: dict[str, np.ndarray] = {}   # (a scalar for a field of one column)
        self.mins: dict[str, np.ndarray] = {}
        self.reversed = False
        self.first_grip_s: float | None = None  # first time a brake stuck
        self.brake_bodies = {b.body for b in config.brakes}
        self.events: list[Event] = []
        self.transitions: dict[str, int] = {}
        self.peak_times: dict[str, np.ndarray] = {}
        self.min_times: dict[str, np.ndarray] = {}
        # the same per field as arrays of its columns: (max, min, at, at)
        self._extremes: dict[str, tuple] = {}
        # the largest backward drum (rad/s) and payload (m/s) speeds since the stop as a
        # staircase: (instant, new record) each time one grows; from the samples and the
        # extrema the model located between them
        self._backward_steps: tuple[list, list] = (([], []), ([], []))
        self.stop_position: dict | None = None   # rope length, hook height at the stop
        self.held_position: dict | None = None   # ... at the (last) held instant
        working = [b for b in config.brakes if not b.failed and b.effective_capacity_Nm > 0]
        #: when the first brake torque appears, after the stop
        self.first_brake_torque_after_s = min((b.delay_s for b in working), default=None)
        # stop categories 1 and 2 (numerics/drive.py): the brakes drop at the stop (0), when
        # the drive has slowed down to drive.brake_speed_rpm (1) or not at all (2)
        self.stop_category = stop_category(config)
        self.brakes_dropped_time_s: float | None = None
        self.power_off_time_s: float | None = None
        # a drum speed against n0 beyond this is backward motion: 0.5 rpm at the motor
        self.backward_threshold_rad_s = (_REVERSAL_RPM * 2 * math.pi / 60.0
                                         / config.drivetrain.gear_ratio)

    def update(self, tel: Telemetry, events: Iterable[Event] = ()) -> None:
        for ev in events:
            self.events.append(ev)
            if ev.kind in ("stop", "limit_switch"):
                self.stop_time_s = ev.time_s
                self.stop_source = ev.subject
                self.stop_position = ev.data
            elif ev.kind == "held":
                self.held_time_s = ev.time_s
                self.held_position = ev.data
            elif ev.kind == "braking":
                self.held_time_s = None
                self.held_position = None
            elif ev.kind == "outcome":  # the simulator's verdict (numerics/outcomes.py)
                self.outcome = ev.subject
                self.outcome_time_s = ev.time_s if ev.subject else None
            elif ev.kind == "brakes_dropped":
                self.brakes_dropped_time_s = ev.time_s
            elif ev.kind == "power_off":
                self.power_off_time_s = ev.time_s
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
        exact = self._exact_extrema(tel, after)
        times = np.ascontiguousarray(tel.time_s)
        for name in _EXTREME_FIELDS:
            values = getattr(tel, name)
            columns = np.ascontiguousarray(values if values.ndim == 2 else values[:, None])
            (e_hi, et_hi), (e_lo, et_lo) = exact.get(name) or _none_located(columns.shape[1])
            before = self._extremes.get(name)
            hi, lo, t_hi, t_lo = self._extremes[name] = kernels.block_extremes(
                columns, times, after, e_hi, et_hi, e_lo, et_lo,
                *(before or (e_hi, e_lo, et_hi, et_lo)), before is not None)
            if values.ndim == 1:
                hi, lo, t_hi, t_lo = hi[0], lo[0], t_hi[0], t_lo[0]
            self.peaks[name], self.mins[name] = hi, lo
            self.peak_times[name], self.min_times[name] = t_hi, t_lo
        self._record_motion(tel, times, after, exact)
        # the load drives the mechanism backwards before any brake grips (paper Fig. 12)
        before_grip = after & (times < (self.first_grip_s if self.first_grip_s is not None
                                        else np.inf))
        if self.n0_sign and before_grip.any():
            against = tel.motor_speed_rpm[before_grip] * self.n0_sign < -_REVERSAL_RPM
            self.reversed |= bool(against.any())

    def _exact_extrema(self, tel: Telemetry, after: np.ndarray) -> dict:
        """{field: ((max, at), (min, at))} of the extrema the model located between the
        samples of this block (after the stop), per column as arrays; {} if none."""
        ex = tel.extrema
        if ex is None or not len(ex):
            return {}
        keep = after[ex.sample]
        col, val, t = ex.column[keep], ex.value[keep], ex.time_s[keep]
        layout = _column_layout(tel.shaft_names, tel.brake_names)
        # per column the first of its largest and the first of its smallest values (as an
        # argmax / argmin per column would pick)
        HI, LO, T_HI, T_LO = kernels.located_by_column(
            np.ascontiguousarray(col, dtype=np.int64), np.ascontiguousarray(val, dtype=float),
            np.ascontiguousarray(t, dtype=float), layout["n"])
        out = {}
        for name in _EXTREME_FIELDS:
            idx = layout[name]
            out[name] = ((HI[idx], T_HI[idx]), (LO[idx], T_LO[idx]))
        out["motion"] = [(t[col == c], val[col == c]) for c in layout["motion"]]
        return out

    def _record_motion(self, tel: Telemetry, times: np.ndarray, after: np.ndarray,
                       exact: dict) -> None:
        """Add this block's drum and payload speeds against n0 (the samples where ``after``,
        at ``times``, and the extrema located between them) to the backward-speed
        staircases."""
        if not self.n0_sign:
            return
        drum = tel.body_names.index("J5")
        located = exact.get("motion") or ((_EMPTY, _EMPTY), (_EMPTY, _EMPTY))
        series = ((np.ascontiguousarray(tel.body_speed_rad_s), drum),
                  (np.ascontiguousarray(tel.hook_velocity_m_s[:, None]), 0))
        for (values, column), (t_loc, v_loc), (steps_t, steps_v) in zip(
                series, located, self._backward_steps):
            last = steps_v[-1] if steps_v else 0.0
            new_t, new_v = kernels.staircase_steps(
                values, column, self.n0_sign, times, after, np.ascontiguousarray(t_loc),
                np.ascontiguousarray(v_loc), last)
            if new_t.size:
                steps_t.extend(new_t.tolist())
                steps_v.extend(new_v.tolist())

    def _backward(self, t_until: float | None):
        """Largest drum speed (rad/s) and payload speed (m/s) against n0 after the stop
        and up to ``t_until`` (None: up to now); 0 where there is none. (The speeds are
        continuous: their values at t_until are the limits from before.)"""
        out = []
        for steps_t, steps_v in self._backward_steps:
            if t_until is None:
                out.append(steps_v[-1] if steps_v else 0.0)
            else:
                k = bisect.bisect_right(steps_t, t_until + 1e-12)
                out.append(steps_v[k - 1] if k else 0.0)
        return out[0], out[1]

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
            # = braking_distance_rope_m where the model gave the exact positions
            "braking_distance_m": abs(self.length_at_held - self.length_at_stop)
            if self.length_at_held is not None and self.length_at_stop is not None else None,
            "static_rope_force_N": self.static_rope_force_N,
            # kept for the node's status (motor speed against n0 by more than 0.5 rpm in a
            # sample before the first brake sticks); the fields below say it exactly
            "reversed_before_stop": self.reversed,
            "events": len(self.events),
            "outcome": self.outcome,
            "outcome_time_s": self.outcome_time_s,
            # stop category and, from the stop: when the brakes dropped and power was removed
            # (category 0: both at the stop; 2: neither, the drive keeps holding)
            "stop_category": self.stop_category,
            "brakes_dropped_s": self._since_stop(self._brakes_dropped_at()),
            "power_removed_s": self._since_stop(self.stop_time_s if self.stop_category == 0
                                                else self.power_off_time_s),
        }
        out.update(self._motion_dict())
        if out["braking_distance_rope_m"] is not None:
            out["braking_distance_m"] = out["braking_distance_rope_m"]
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
        # the instant of each peak and minimum (simulation clock; the stop is stop_time_s)
        pt, mt = self.peak_times, self.min_times
        out.update({
            "peak_rope_force_time_s": float(pt["rope_force_N"][()]),
            "min_rope_force_time_s": float(mt["rope_force_N"][()]),
            "peak_girder_moment_time_s": float(pt["girder_moment_Nm"][()]),
            "min_girder_moment_time_s": float(mt["girder_moment_Nm"][()]),
            "peak_shaft_torque_time_s": dict(zip(tel.shaft_names, map(float, pt["shaft_torque_Nm"]))),
            "min_shaft_torque_time_s": dict(zip(tel.shaft_names, map(float, mt["shaft_torque_Nm"]))),
            "peak_brake_torque_time_s": dict(zip(tel.brake_names, map(float, np.where(
                np.abs(pk["brake_torque_Nm"]) >= np.abs(mn["brake_torque_Nm"]),
                pt["brake_torque_Nm"], mt["brake_torque_Nm"])))),
            "peak_friction_power_time_s": dict(zip(tel.brake_names,
                                                   map(float, pt["friction_power_W"]))),
        })
        return out

    def _brakes_dropped_at(self) -> float | None:
        return self.stop_time_s if self.stop_category == 0 else self.brakes_dropped_time_s

    def _since_stop(self, t: float | None) -> float | None:
        return t - self.stop_time_s if t is not None and self.stop_time_s is not None else None

    def _motion_dict(self) -> dict:
        """Backward motion and braking distances, defined so that they cannot be misread."""
        held = self.held_time_s
        stop = self._brakes_dropped_at()  # (the brakes' delay counts from their drop)
        t_first = (stop + self.first_brake_torque_after_s
                   if stop is not None and self.first_brake_torque_after_s is not None else None)
        thr = self.backward_threshold_rad_s
        before_brakes, _ = self._backward(t_first) if t_first is not None else self._backward(None)
        drum, payload = self._backward(held)
        out = {
            # the paper's sense (Fig. 12): the load drives the drum backwards before any
            # brake torque appears (t < t_bs after the stop)
            "drum_reversed_before_brakes_act": bool(self.n0_sign) and before_brakes > thr,
            # the drum turning backwards at any time before the mechanism is held
            "backward_motion_before_held": bool(self.n0_sign) and drum > thr,
            "largest_backward_drum_speed_rad_s": drum,     # drum axis, before held
            "largest_backward_payload_speed_m_s": payload,  # payload against n0, before held
        }
        rope = payload_d = None
        if self.stop_position and self.held_position and held is not None:
            rope = abs(self.held_position["rope_length_m"] - self.stop_position["rope_length_m"])
            payload_d = abs(self.held_position["hook_position_m"]
                            - self.stop_position["hook_position_m"])
        out["braking_distance_rope_m"] = rope          # rope paid out (or wound) on the drum
        out["braking_distance_payload_m"] = payload_d  # payload displacement (paper Fig. 13b)
        return out

    def _transitions_of(self, brake_name: str) -> int:
        body = next(b.body for b in self.config.brakes if b.name == brake_name)
        return self.transitions.get(body, 0)


@lru_cache(maxsize=None)
def _none_located(n_columns: int) -> tuple:
    """No extremum located between the samples, for a field of ``n_columns``: (max, at),
    (min, at) as kernels.block_extremes takes them (it never writes them)."""
    return ((np.full(n_columns, -np.inf), np.full(n_columns, np.nan)),
            (np.full(n_columns, np.inf), np.full(n_columns, np.nan)))


@lru_cache(maxsize=64)
def _column_layout(shaft_names, brake_names) -> dict:
    """Where each Telemetry field's columns sit among ExactExtrema's quantity columns."""
    names = ExactExtrema.column_names(shaft_names, brake_names)
    layout = {name: np.array([i for i, (f, _) in enumerate(names) if f == name], dtype=np.intp)
              for name in _EXTREME_FIELDS}
    layout["n"] = len(names)
    layout["motion"] = (names.index(("drum_speed_rad_s", None)),
                        names.index(("hook_velocity_m_s", None)))
    return layout


def summarize(tel: Telemetry, events: Iterable[Event], config: Config) -> dict:
    acc = SummaryAccumulator(config)
    acc.update(tel, events)
    return acc.as_dict()
