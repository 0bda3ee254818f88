"""Grid axes and their expansion into points (no ROS).

Axis syntax (``--grid`` and grid files)::

    motor_speed_rpm=712,-712,356,-356        a list of values
    rope_length_m=2:43:21                    start:stop:count (linspace, ends included)
    brakes.brake4.ramp_s+brakes.brake6.ramp_s=0.1,0.2,0.3   linked keys, same value

The points are the Cartesian product of the axes (first axis slowest). A grid file is YAML::

    scenario: scenarios/one_brake_failed_lowering.yaml   # optional, relative to the file
    set: {simulation.duration_s: 2.0}                    # optional fixed overrides
    grid:                                                # the axes, in order
      motor_speed_rpm: [712, -712]
      rope_length_m: "2:43:21"                           # or {start: 2, stop: 43, count: 21}

(a file without ``grid:`` is read as the axes alone).
"""
from __future__ import annotations

import itertools
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from crane_brake_sim.model.parameters import ConfigError, field_for, flatten

from . import StudyError, read_study_yaml


MAX_AXIS_VALUES = 1_000_000


@dataclass(frozen=True)
class Axis:
    keys: tuple[str, ...]          # linked keys (all get the same value)
    values: tuple[Any, ...]        # typed values

    @property
    def name(self) -> str:
        return "+".join(self.keys)


def _field(key: str):
    try:
        return field_for(key)
    except ConfigError as exc:
        raise StudyError(f"grid: {exc}") from None


def coerce(key: str, raw: Any) -> Any:
    """``raw`` (text or value) as the typed value of parameter ``key``."""
    f = _field(key)
    try:
        return f.coerce(raw)
    except ConfigError as exc:
        raise StudyError(f"grid: {exc}") from None


def _range_values(start: Any, stop: Any, count: Any, what: str) -> list[float]:
    try:
        a, b, n = float(start), float(stop), int(count)
    except (TypeError, ValueError):
        raise StudyError(f"grid {what}: start:stop:count needs two numbers and an integer "
                       "count") from None
    if n < 1 or (n == 1 and a != b):
        raise StudyError(f"grid {what}: count must be >= 2 (or 1 with start == stop)")
    if n > MAX_AXIS_VALUES:  # refused before 10 million values are made and checked
        raise StudyError(f"grid {what}: count {n:,} is more than the {MAX_AXIS_VALUES:,} values "
                         "an axis may have")
    return [float(f"{v:.12g}") for v in np.linspace(a, b, n)]


def _raw_values(spec: Any, what: str) -> list:
    if isinstance(spec, Mapping):
        if set(spec) >= {"start", "stop", "count"}:
            return _range_values(spec["start"], spec["stop"], spec["count"], what)
        raise StudyError(f"grid {what}: a mapping must have start, stop and count")
    if isinstance(spec, (list, tuple)):
        if not spec:
            raise StudyError(f"grid {what}: no values")
        if len(spec) > MAX_AXIS_VALUES:
            raise StudyError(f"grid {what}: {len(spec):,} values, more than the "
                             f"{MAX_AXIS_VALUES:,} an axis may have")
        return list(spec)
    if isinstance(spec, str):
        text = spec.strip()
        parts = text.split(":")
        if len(parts) == 3 and "," not in text:
            return _range_values(*parts, what)
        if text.count(",") >= MAX_AXIS_VALUES:
            raise StudyError(f"grid {what}: {text.count(',') + 1:,} values, more than the "
                             f"{MAX_AXIS_VALUES:,} an axis may have")
        values = [v.strip() for v in text.split(",")]
        if any(v == "" for v in values):
            raise StudyError(f"grid {what}: empty value in {text!r}")
        return values
    return [spec]


def make_axis(keys_text: str, spec: Any) -> Axis:
    keys = tuple(k.strip() for k in str(keys_text).split("+"))
    if not all(keys):
        raise StudyError(f"grid {keys_text!r}: empty key")
    raw = _raw_values(spec, keys_text)
    values = []
    for r in raw:
        typed = [coerce(k, r) for k in keys]
        if len({repr(v) for v in typed}) > 1:
            raise StudyError(f"grid {keys_text}: linked keys take {r!r} differently")
        values.append(typed[0])
    if len({repr(v) for v in values}) != len(values):
        raise StudyError(f"grid {keys_text}: repeated value")
    return Axis(keys, tuple(values))


def parse_grid_arg(text: str) -> Axis:
    if "=" not in text:
        raise StudyError(f"--grid {text!r}: expected KEY=v1,v2,... or KEY=start:stop:count")
    key, spec = text.split("=", 1)
    return make_axis(key.strip(), spec)


def load_grid_file(path: str | os.PathLike) -> tuple[list[Axis], str | None, dict]:
    path = Path(path)
    tree = read_study_yaml(path, "--grid-file")
    if not isinstance(tree, Mapping):
        raise StudyError(f"--grid-file {path}: top level must be a mapping")
    tree = dict(tree)
    scenario = tree.pop("scenario", None)
    fixed = tree.pop("set", None) or {}
    if not isinstance(fixed, Mapping):
        raise StudyError(f"--grid-file {path}: 'set' must be a mapping of keys to values")
    grid = tree.pop("grid", None)
    if grid is None:
        grid, tree = tree, {}
    if tree:
        raise StudyError(f"--grid-file {path}: unknown top-level keys {', '.join(map(str, tree))} "
                       "(allowed: scenario, set, grid)")
    if not isinstance(grid, Mapping) or not grid:
        raise StudyError(f"--grid-file {path}: 'grid' must map parameter keys to values")
    axes = [make_axis(str(k), v) for k, v in grid.items()]
    if scenario is not None:
        scenario = str((path.parent / str(scenario)).resolve()) if not Path(
            str(scenario)).is_absolute() else str(scenario)
    fixed_flat = flatten(dict(fixed))
    return axes, scenario, fixed_flat


def expand(axes: Sequence[Axis]) -> list[dict[str, Any]]:
    points = []
    for combo in itertools.product(*[a.values for a in axes]):
        point: dict[str, Any] = {}
        for axis, value in zip(axes, combo):
            for key in axis.keys:
                point[key] = value
        points.append(point)
    return points


def grid_keys(axes: Sequence[Axis]) -> list[str]:
    return [k for a in axes for k in a.keys]
