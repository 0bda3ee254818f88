"""Config keys <-> ROS parameters: descriptors from the schema, values back to config values.

Every flat key of the configuration (``config.values``) is a ROS parameter of the same name.
Types follow the schema (float -> DOUBLE, int -> INTEGER, bool -> BOOL, str -> STRING); the
schema's minimum/maximum become an inclusive ``FloatingPointRange`` / ``IntegerRange`` (an
exclusive minimum is enforced by the node's on-set callback through the schema). The
description names the unit (it is in the schema text) and says whether a change applies at once
or at the next reset.

A floating-point parameter also takes an integer (``-p motor_speed_rpm:=-712``,
``ros2 param set ... motor_speed_rpm -712``, ``motor_speed_rpm: -712`` in a params file or a
launch file), as every ROS user types it: rclpy alone refuses it ("expecting type 'DOUBLE'",
the limitation of ros2/rclcpp#979), at start-up as well as later. Two hooks make it a
``DOUBLE`` before rclpy checks the type:

* start-up overrides are applied inside ``declare_parameters``, where no callback runs, so
  :func:`declare_config_parameters` checks each override of a config key against the schema
  first (an integer for a float key becomes a float; a string, a NaN, an infinity or a value
  out of range raises :class:`ConfigError` naming the key, the value and what is allowed);
* later changes (parameter services, ``set_parameters``) go through the pre-set callback
  :func:`integers_as_floats`, which rclpy calls before its type check. Whatever it leaves
  alone is checked as before: rclpy's type and range check, then the node's on-set callback.
"""
from __future__ import annotations

import math
from typing import Any, Mapping

from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                ParameterType)
from rclpy.parameter import Parameter

from crane_brake_sim.model.parameters import ConfigError, Field, field_for

NEXT_RESET_NOTE = "applies at next reset"
LIVE_NOTE = "applies at once"

_TYPES = {
    float: ParameterType.PARAMETER_DOUBLE,
    int: ParameterType.PARAMETER_INTEGER,
    bool: ParameterType.PARAMETER_BOOL,
    str: ParameterType.PARAMETER_STRING,
}


def descriptor_for(key: str, field: Field | None = None) -> ParameterDescriptor:
    """The ParameterDescriptor of config key ``key``."""
    f = field or field_for(key)
    d = ParameterDescriptor()
    d.name = key
    d.type = _TYPES[f.kind]
    d.description = f"{f.description} ({LIVE_NOTE if f.live else NEXT_RESET_NOTE})"
    d.additional_constraints = "must be " + f.allowed()
    d.read_only = False
    if f.kind is float and (f.minimum is not None or f.maximum is not None):
        r = FloatingPointRange()
        r.from_value = float(f.minimum) if f.minimum is not None else -math.inf
        r.to_value = float(f.maximum) if f.maximum is not None else math.inf
        r.step = 0.0
        d.floating_point_range = [r]
    elif f.kind is int and (f.minimum is not None or f.maximum is not None):
        r = IntegerRange()
        r.from_value = int(f.minimum) if f.minimum is not None else -(2 ** 63)
        r.to_value = int(f.maximum) if f.maximum is not None else 2 ** 63 - 1
        r.step = 1
        d.integer_range = [r]
    return d


def ros_value(key: str, value: Any) -> Any:
    """A config value as the Python type its ROS parameter holds."""
    kind = field_for(key).kind
    if kind is float:
        return float(value)
    if kind is int:
        return int(value)
    if kind is bool:
        return bool(value)
    return str(value)


def parameter_value(key: str, value: Any) -> Any:
    """``value`` given for the parameter of config key ``key``, as the type that parameter
    holds: an integer is taken for a floating-point key; anything else must have the key's
    type and be allowed by the schema (finite, in range, one of the choices).
    Raises :class:`ConfigError` naming the key, the value and what is allowed."""
    f = field_for(key)
    if f.kind is float and isinstance(value, int) and not isinstance(value, bool):
        value = float(value)
    if type(value) is not f.kind:  # no "712" or True for a number, no 1 for a bool
        raise f.error(value)
    return f.coerce(value)


#: floating-point parameters of the node itself (not config keys), for the integer coercion
NODE_FLOAT_PARAMETERS: set[str] = set()


def _takes_float(name: str) -> bool:
    if name in NODE_FLOAT_PARAMETERS:
        return True
    try:
        return field_for(name).kind is float
    except ConfigError:  # not a config key (config_file, use_sim_time, ...)
        return False


def integer_overrides_as_floats(node, names) -> None:
    """Start-up overrides of the floating-point parameters ``names`` given as integers become
    floats (see :func:`declare_config_parameters` for why this reaches into rclpy)."""
    overrides = getattr(node, "_parameter_overrides", None)
    if isinstance(overrides, dict):
        for name in names:
            given = overrides.get(name)
            if given is not None and given.type_ == Parameter.Type.INTEGER:
                overrides[name] = Parameter(name, value=float(given.value))


def declare_config_parameters(node, values: Mapping[str, Any]) -> None:
    """Declare every key of ``values`` (flat config key -> value) as a parameter of ``node``,
    with its descriptor; start-up overrides of these keys are checked first (module
    docstring). Raises :class:`ConfigError` for an override the schema does not allow."""
    # rclpy keeps the overrides from the command line, params files and launch in
    # Node._parameter_overrides and applies them in declare_parameters without any hook, so
    # the integer must become a float there; if a future rclpy renames it, integers are
    # refused again as before (test/test_param_bridge.py would show it).
    overrides = getattr(node, "_parameter_overrides", None)
    if isinstance(overrides, dict):
        for key in values:
            given = overrides.get(key)
            if given is None or given.type_ == Parameter.Type.NOT_SET:
                continue
            value = parameter_value(key, given.value)
            if type(value) is not type(given.value):
                overrides[key] = Parameter(key, value=value)
    node.declare_parameters("", [(key, ros_value(key, values[key]), descriptor_for(key))
                                 for key in sorted(values)])


def integers_as_floats(parameters: list[Parameter]) -> list[Parameter]:
    """Pre-set parameters callback: an INTEGER value for a floating-point config key becomes
    the DOUBLE of the same value; every other parameter is passed on unchanged."""
    return [Parameter(p.name, Parameter.Type.DOUBLE, float(p.value))
            if p.type_ == Parameter.Type.INTEGER and _takes_float(p.name) else p
            for p in parameters]


def is_live(key: str) -> bool:
    try:
        return field_for(key).live
    except Exception:  # noqa: BLE001 - unknown keys are not live
        return False
