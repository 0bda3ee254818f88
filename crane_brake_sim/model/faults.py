"""The scenario's ``faults:`` schedule: what goes wrong when, for the CLI and the node alike.

A scenario YAML may list faults (and brake release outputs) at fixed instants::

    faults:
      - at_s: 0.35            # seconds after the emergency stop
        brake: brake4
        capacity_factor: 0.0  # and/or failed: true, delay_s: 0.3
      - at_s: -2.0            # negative: before the stop, at run time pre_stop_s + at_s
        sensor: motor_encoder
        mode: stuck           # stuck / dropout / bias (with value) / none
      - at_s: -1.0
        brake: brake6
        released: false       # the brake's release output (drops it while the motor runs)

``at_s >= 0`` counts from the emergency stop, however it came (an entry becomes due only
once the stop time is known); ``at_s < 0`` is an instant of the run, ``pre_stop_s + at_s``
after its start (``simulation.pre_stop_s``): in a batch run, where the stop is at
``pre_stop_s``, that is ``at_s`` before the stop; in the node it is the same run time,
whenever the controller sends the stop. The list is validated when the configuration is
loaded (:func:`parse_faults`); it is not a ROS parameter (``Config.faults``, not
``Config.values``). :class:`FaultSchedule` hands each entry out once, as the
:mod:`~crane_brake_sim.model.actions` the simulator and the sensors apply.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any, Mapping, Sequence

from .actions import (BRAKE_FAULT_SETTINGS as _BRAKE_FAULT_KEYS, SENSOR_FAULT_MODES, Action,
                      BrakeFault, BrakeRelease, SensorFault)
from .fields import BRAKE_FIELDS, ConfigError, Field

SENSOR_NAMES = ("motor_encoder", "drum_encoder", "load_cell", "hook_position")
_ENTRY_KEYS = ("at_s", "brake", "released", *_BRAKE_FAULT_KEYS, "sensor", "mode", "value")


@dataclass(frozen=True)
class ScheduledFault:
    """One entry of ``faults:``: ``action`` at ``at_s`` (see the module doc)."""

    at_s: float
    action: Action
    index: int  # position in the list (the order of entries at the same instant)

    @property
    def relative_to_stop(self) -> bool:
        return self.at_s >= 0.0


def parse_faults(raw: Any, brake_names: Sequence[str], pre_stop_s: float) -> tuple[ScheduledFault, ...]:
    """Validate the YAML ``faults:`` list; ConfigError naming the entry's key, the value and
    what is allowed."""
    if raw is None:
        return ()
    if not isinstance(raw, (list, tuple)):
        raise ConfigError(f"faults = {raw!r}: must be a list of entries (each with at_s and "
                          "brake or sensor)")
    out = []
    for i, entry in enumerate(raw):
        where = f"faults[{i}]"
        if not isinstance(entry, Mapping):
            raise ConfigError(f"{where} = {entry!r}: must be a mapping with at_s and brake or sensor")
        for key in entry:
            if key not in _ENTRY_KEYS:
                raise ConfigError(f"{where}.{key}: unknown key; allowed: {', '.join(_ENTRY_KEYS)}")
        if "at_s" not in entry:
            raise ConfigError(f"{where}.at_s: missing (seconds after the emergency stop, negative: "
                              f"before it; must be a number >= -simulation.pre_stop_s = "
                              f"{-pre_stop_s:g})")
        at = Field(f"{where}.at_s", float, "seconds after the emergency stop, negative: at run "
                   "time simulation.pre_stop_s + at_s", -pre_stop_s, 1e7).coerce(entry["at_s"])
        if ("brake" in entry) == ("sensor" in entry):
            raise ConfigError(f"{where}: needs exactly one of brake (one of {', '.join(brake_names)}) "
                              f"or sensor (one of {', '.join(SENSOR_NAMES)})")
        if "brake" in entry:
            action = _brake_action(entry, where, brake_names, BRAKE_FIELDS, ConfigError, Field)
        else:
            action = _sensor_action(entry, where, ConfigError, Field)
        out.append(ScheduledFault(at, action, i))
    _refuse_conflicts(out, ConfigError)
    return tuple(out)


def _changes(action: Action) -> tuple[str, tuple[str, ...]]:
    """(what it acts on, the settings it changes) of a scheduled action."""
    if isinstance(action, SensorFault):
        return f"sensor {action.sensor}", ("mode",)
    if isinstance(action, BrakeRelease):
        return f"brake {action.brake}", ("released",)
    return f"brake {action.brake}", tuple(k for k in _BRAKE_FAULT_KEYS
                                          if getattr(action, k) is not None)


def _refuse_conflicts(entries: Sequence[ScheduledFault], ConfigError) -> None:
    """Two entries that change one setting of one brake or sensor at the same instant: which
    one wins would be the list's order, silently (both used to be applied without a word)."""
    seen: dict[tuple, int] = {}
    for e in entries:
        subject, settings = _changes(e.action)
        for setting in settings:
            key = (e.at_s, subject, setting)
            if key in seen:
                raise ConfigError(
                    f"faults[{e.index}]: {subject} {setting} at at_s = {e.at_s:g} again "
                    f"(faults[{seen[key]}] changes it at the same instant); allowed: one change "
                    "of a setting per instant (merge the entries, or give them different at_s)")
            seen[key] = e.index


def _brake_action(entry, where, brake_names, brake_fields, ConfigError, Field) -> Action:
    name = entry["brake"]
    if name not in brake_names:
        raise ConfigError(f"{where}.brake = {name!r}: unknown brake; allowed: {', '.join(brake_names)}")
    for key in ("mode", "value"):
        if key in entry:
            raise ConfigError(f"{where}.{key}: a sensor setting in a brake entry; allowed with "
                              f"brake: released or {', '.join(_BRAKE_FAULT_KEYS)}")
    given = [k for k in _BRAKE_FAULT_KEYS if k in entry]
    if "released" in entry:
        if given:
            raise ConfigError(f"{where}: released and {given[0]} in one entry; allowed: the "
                              "release output or a fault per entry")
        released = Field(f"{where}.released", bool, "the brake's release output (false drops "
                         "the brake, true lifts it)").coerce(entry["released"])
        return BrakeRelease(name, released)
    if not given:
        raise ConfigError(f"{where}: brake {name} without a change; allowed: released, "
                          + ", ".join(_BRAKE_FAULT_KEYS))
    values = {k: replace(brake_fields[k], key=f"{where}.{k}").coerce(entry[k]) for k in given}
    return BrakeFault(name, **values)


def _sensor_action(entry, where, ConfigError, Field) -> Action:
    name = entry["sensor"]
    if name not in SENSOR_NAMES:
        raise ConfigError(f"{where}.sensor = {name!r}: unknown sensor; allowed: {', '.join(SENSOR_NAMES)}")
    for key in ("released", *_BRAKE_FAULT_KEYS):
        if key in entry:
            raise ConfigError(f"{where}.{key}: a brake setting in a sensor entry; allowed with "
                              "sensor: mode, value")
    if "mode" not in entry:
        raise ConfigError(f"{where}.mode: missing (must be one of {', '.join(SENSOR_FAULT_MODES)})")
    mode = Field(f"{where}.mode", str, "sensor fault", choices=SENSOR_FAULT_MODES).coerce(entry["mode"])
    if mode == "bias" and "value" not in entry:
        raise ConfigError(f"{where}.value: missing (mode bias adds value, a number in the "
                          f"sensor's unit, to {name})")
    if mode != "bias" and "value" in entry and entry["value"] not in (0, 0.0):
        # (0 is what a recording of an older version wrote for every mode: harmless)
        raise ConfigError(f"{where}.value = {entry['value']!r}: only with mode bias (mode {mode} "
                          "takes no value)")
    value = Field(f"{where}.value", float, "bias in the sensor's unit").coerce(entry.get("value", 0.0))
    if not math.isfinite(value):  # (coerce refuses it too)
        raise ConfigError(f"{where}.value = {value!r}: must be a finite number")
    return SensorFault(name, mode, value)


def grid_ns(t_s: float) -> int:
    """An instant in integer nanoseconds (the node's stamps and sample grid): instants are
    compared here, so float round-off (0.31 + 0.1) never puts a fault after its sample."""
    return int(round(float(t_s) * 1e9))


class FaultSchedule:
    """Hands out the entries of ``config.faults`` once each, at their instants.

    ``start_time_s`` is the clock time of the run's start (the batch: -pre_stop_s; the node:
    its run clock origin). Entries with ``at_s < 0`` act at ``start_time_s + pre_stop_s +
    at_s``; the others at ``stop_time_s + at_s`` once the stop time is known.
    """

    def __init__(self, config, start_time_s: float = 0.0):
        self.entries = tuple(getattr(config, "faults", ()) or ())
        self.run_origin_s = float(start_time_s) + config.simulation.pre_stop_s
        self._given: set[int] = set()

    def time_of(self, entry: ScheduledFault, stop_time_s: float | None) -> float | None:
        """The clock time of an entry (None: relative to a stop that has not happened)."""
        if entry.relative_to_stop:
            return None if stop_time_s is None else stop_time_s + entry.at_s
        return self.run_origin_s + entry.at_s

    def due(self, *when: float | None) -> list[tuple[float, Action]]:
        """``due(t_to, stop_time_s)`` or ``due(t_from, t_to, stop_time_s)``: the entries not
        handed out yet whose instant is at or before ``t_to``, as (clock time, action) in
        time order. An entry is due by its instant alone (``t_from``, where the caller is,
        changes nothing: an instant before it is late and the caller applies it at once);
        each entry is handed out once; ``stop_time_s`` None: the stop has not happened."""
        if len(when) == 2:
            t_to, stop_time_s = when
        elif len(when) == 3:
            _, t_to, stop_time_s = when
        else:
            raise TypeError("due(t_to, stop_time_s) or due(t_from, t_to, stop_time_s)")
        out = []
        to_ns = grid_ns(t_to) if math.isfinite(t_to) else None
        for entry in self.entries:
            if entry.index in self._given:
                continue
            t = self.time_of(entry, stop_time_s)
            # on the sample grid, in integer nanoseconds: 0.31 + 0.1 is the 0.41 s sample's
            # instant, not 0.41000000000000003 s after it
            if t is not None and (to_ns is None or grid_ns(t) <= to_ns):
                out.append((t, entry.index, entry.action))
                self._given.add(entry.index)
        out.sort(key=lambda x: (x[0], x[1]))
        return [(t, a) for t, _, a in out]

    @property
    def pending(self) -> bool:
        """Entries not handed out yet."""
        return len(self._given) < len(self.entries)
