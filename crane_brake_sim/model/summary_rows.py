"""The braking summary as flat rows: per-brake and per-shaft groups, dotted columns, CSV cells.

One definition for the CLI's outputs (``--json``, ``--csv``, the MCAP summary) and for the
studies' tables (sweep, Monte Carlo, worst case). No ROS, no CLI.
"""
from __future__ import annotations

import math
from typing import Any, Iterable, Mapping


def extend_summary(summary: Mapping[str, Any], config) -> dict[str, Any]:
    """The model's summary plus per-brake and per-shaft dicts and a few derived scalars."""
    s = dict(summary)
    brakes = {}
    for b in config.brakes:
        name = b.name
        brakes[name] = {
            "body": b.body,
            "failed": b.failed,
            "capacity_Nm": b.effective_capacity_Nm,
            "final_torque_Nm": _get(s, "final_brake_torque_Nm", name),
            "peak_torque_Nm": _get(s, "peak_brake_torque_Nm", name),
            "friction_work_J": _get(s, "friction_work_J", name),
            "peak_friction_power_W": _get(s, "peak_friction_power_W", name),
            "stick_slip_transitions": _get(s, "stick_slip_transitions", name),
            "peak_torque_time_s": _get(s, "peak_brake_torque_time_s", name),
            "peak_friction_power_time_s": _get(s, "peak_friction_power_time_s", name),
        }
    s["brakes"] = brakes
    shafts = {}
    for name in (s.get("peak_shaft_torque_Nm") or {}):
        shafts[name] = {
            "peak_Nm": _get(s, "peak_shaft_torque_Nm", name),
            "min_Nm": _get(s, "min_shaft_torque_Nm", name),
            "range_Nm": _get(s, "shaft_torque_range_Nm", name),
            "final_Nm": _get(s, "final_shaft_torque_Nm", name),
            "peak_time_s": _get(s, "peak_shaft_torque_time_s", name),
            "min_time_s": _get(s, "min_shaft_torque_time_s", name),
        }
    s["shafts"] = shafts
    peaks = [max(abs(v["peak_Nm"]), abs(v["min_Nm"])) for v in shafts.values()
             if v["peak_Nm"] is not None and v["min_Nm"] is not None]
    s["max_abs_shaft_torque_Nm"] = max(peaks) if peaks else None
    powers = [v["peak_friction_power_W"] for v in brakes.values()
              if v["peak_friction_power_W"] is not None]
    s["max_peak_friction_power_W"] = max(powers) if powers else None
    works = [v["friction_work_J"] for v in brakes.values() if v["friction_work_J"] is not None]
    s["max_friction_work_J"] = max(works) if works else None
    return s


def _get(summary: Mapping[str, Any], key: str, name: str):
    table = summary.get(key)
    if isinstance(table, Mapping):
        return table.get(name)
    return None


def flatten_summary(summary: Mapping[str, Any], skip: Iterable[str] = ("brakes", "shafts",
                                                                      "event_log",
                                                                      "operating_point")) -> dict:
    """Scalars only: nested dicts become ``key.sub`` (the table columns of a sweep)."""
    out: dict[str, Any] = {}
    skip = set(skip)
    for key, value in summary.items():
        if key in skip:
            continue
        if isinstance(value, Mapping):
            for sub, v in value.items():
                if not isinstance(v, Mapping):
                    out[f"{key}.{sub}"] = v
        elif isinstance(value, (list, tuple)):
            continue
        else:
            out[key] = value
    return out


def csv_value(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if hasattr(value, "item") and not isinstance(value, (str, bytes)):
        value = value.item()
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else "nan"
    return str(value)
