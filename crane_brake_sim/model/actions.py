"""What a safety controller, a test or a fault schedule can do to a running crane (no ROS).

The node turns messages and parameter updates into these, the CLI turns ``--set`` keys and the
scenario's ``faults:`` schedule into these, and both hand them to the same model code:
:meth:`BrakingSimulator.apply` for the crane (brakes, drive), :meth:`SensorSet.apply` for the
sensors. Each acts at the instant it is given and is recorded, so ``simulate --from`` can apply
the same actions at the same instants again.
"""
from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any, Union

SENSOR_FAULT_MODES = ("none", "stuck", "dropout", "bias")


@dataclass(frozen=True)
class BrakeRelease:
    """Switch one brake's release output: False drops (closes) the brake, True lifts it."""
    brake: str
    released: bool


@dataclass(frozen=True)
class BrakeFault:
    """Change a brake's condition from now on (None: unchanged)."""
    brake: str
    failed: bool | None = None
    capacity_factor: float | None = None
    delay_s: float | None = None


@dataclass(frozen=True)
class SpeedCommand:
    """The drive's speed set-point, rpm on the motor shaft, signed (+ hoisting)."""
    rpm: float


@dataclass(frozen=True)
class DriveTakeover:
    """Brake-failure takeover ("load float"): after a stop whose drive is off, the drive is
    enabled again with its own torque limit (``drive.takeover_torque_limit_Nm``), ramps its
    speed reference from the motor speed to zero and holds the load there; later speed
    commands up to ``drive.creep_speed_rpm`` move it at creep speed. Refused before the stop
    (the drive is on), while the drive still has power, and as a repeat."""


@dataclass(frozen=True)
class SensorFault:
    """A sensor fails (``stuck`` at its last value, ``dropout``: no output, ``bias``: adds
    ``value`` in the sensor's unit) or recovers (``none``)."""
    sensor: str
    mode: str
    value: float = 0.0


Action = Union[BrakeRelease, BrakeFault, SpeedCommand, DriveTakeover, SensorFault]
ACTION_TYPES = {cls.__name__: cls for cls in (BrakeRelease, BrakeFault, SpeedCommand,
                                              DriveTakeover, SensorFault)}
#: the brake settings a BrakeFault changes (also node parameters and faults: keys)
BRAKE_FAULT_SETTINGS = tuple(f.name for f in fields(BrakeFault) if f.name != "brake")
#: what an applied-action record holds besides the action (``applied_actions``)
_RECORD_KEYS = ("t_s", "source", "coalesced")


def action_to_dict(action: Action) -> dict[str, Any]:
    """A JSON-able record of an action (for the MCAP and ``simulate --from``)."""
    out: dict[str, Any] = {"type": type(action).__name__}
    out.update({f.name: getattr(action, f.name) for f in fields(action)})
    return out


def action_record(action: Action, t_s: float, source: str) -> dict[str, Any]:
    """The record of an action that acted at model time ``t_s`` (``applied_actions``, the run
    record, ``SimulationResult.actions``); ``source``: topic, parameter, schedule, caller."""
    return {"t_s": float(t_s), "source": source, **action_to_dict(action)}


def action_of_record(record: dict[str, Any]) -> Action:
    """The action of an :func:`action_record`."""
    return action_from_dict({k: v for k, v in record.items() if k not in _RECORD_KEYS})


def action_from_dict(record: dict[str, Any]) -> Action:
    """The inverse of :func:`action_to_dict`."""
    record = dict(record)
    kind = record.pop("type", None)
    cls = ACTION_TYPES.get(kind)
    if cls is None:
        raise ValueError(f"unknown action type {kind!r}; allowed: {', '.join(ACTION_TYPES)}")
    return cls(**record)

