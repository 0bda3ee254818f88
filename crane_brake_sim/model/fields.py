"""The schema's building blocks: :class:`Field` (one flat configuration key: type, unit, range,
live or at next reset), :class:`ConfigError`, and the fields of a brake.

A module of its own so that the configuration (:mod:`.parameters`) and the ``faults:`` schedule
(:mod:`.faults`), which parameters validates, both build on it without importing each other.
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Any

import yaml


class ConfigError(ValueError):
    """A configuration value is missing, unknown, of the wrong type or out of range."""


BRAKE_BODIES = ("J1", "J3", "J4", "J6")  # the paper's rule: brakes only on these bodies
BODY_NAMES = ("J1", "J2", "J3", "J4", "J5", "J6")


@dataclass(frozen=True)
class Field:
    """Schema of one flat configuration key."""

    key: str
    kind: type  # float, int, bool or str
    description: str
    minimum: float | None = None
    maximum: float | None = None
    choices: tuple[str, ...] | None = None
    required: bool = True
    default: Any = None
    live: bool = False  # a running node may apply it immediately (else: at next reset)
    exclusive_minimum: bool = False

    def allowed(self) -> str:
        if self.choices is not None:
            return "one of " + ", ".join(self.choices)
        if self.kind is bool:
            return "true or false"
        parts = []
        if self.minimum is not None:
            parts.append(("> " if self.exclusive_minimum else ">= ") + _fmt(self.minimum))
        if self.maximum is not None:
            parts.append("<= " + _fmt(self.maximum))
        kind = {float: "a number", int: "an integer", str: "a string"}[self.kind]
        return kind + (" " + " and ".join(parts) if parts else "")

    def coerce(self, value: Any) -> Any:
        """Return ``value`` as this field's type, or raise ConfigError."""
        if isinstance(value, str) and self.kind is not str:
            if self.kind in (int, float) and _BASE_60.match(value.strip()):
                raise ConfigError(
                    f"{self.key} = {value!r}: a base-60 number (YAML 1.1 would read it as "
                    f"{yaml.safe_load(value.strip())!r}); must be {self.allowed()} written as a "
                    f"plain decimal number ({self.description})")
            value = _parse_scalar(value)
        kind = self.kind
        if kind is bool:
            if not isinstance(value, bool):
                raise self.error(value)
            return value
        if kind is str:
            if not isinstance(value, str):
                raise self.error(value)
            if self.choices is not None and value not in self.choices:
                raise self.error(value)
            return value
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.error(value)
        if kind is int:
            if isinstance(value, float) and not value.is_integer():
                raise self.error(value)
            value = int(value)
        else:
            value = float(value)
            if not math.isfinite(value):
                raise self.error(value)
        if self.minimum is not None and (
            value < self.minimum or (self.exclusive_minimum and value == self.minimum)
        ):
            raise self.error(value)
        if self.maximum is not None and value > self.maximum:
            raise self.error(value)
        return value

    def error(self, value: Any) -> ConfigError:
        return ConfigError(
            f"{self.key} = {value!r}: must be {self.allowed()} ({self.description})"
        )


def _fmt(x: float) -> str:
    return f"{x:g}"


# YAML 1.1's sexagesimal ints and floats (``5:00`` is 300, ``1:2:3`` is 3723): gone in YAML 1.2,
# and on a command line a typo, never meant
_BASE_60 = re.compile(r"^[-+]?[0-9][0-9_]*(?::[0-5]?[0-9])+(?:\.[0-9_]*)?$")


def _parse_scalar(text: str) -> Any:
    """Parse a ``--set`` value the way YAML would (numbers, booleans, strings)."""
    try:
        return float(text) if "." in text or "e" in text.lower() else int(text)
    except ValueError:
        pass
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError:
        return text


def float_field(key, description, lo=None, hi=None, *, gt=False, live=False, required=True, default=None):
    return Field(key, float, description, lo, hi, exclusive_minimum=gt, live=live,
                 required=required, default=default)


# the settings of each brake (brakes.<name>.<setting>); parameters.py generates its keys
BRAKE_FIELDS: dict[str, Field] = {f.key: f for f in [
    Field("body", str, "body the brake acts on", choices=BRAKE_BODIES),
    float_field("capacity_Nm", "braking capacity on the high-speed shaft, N m", 0, 1e7),
    float_field("delay_s", "t_bs: delay from the stop to the start of the capacity rise, s", 0, 60),
    float_field("ramp_s", "t_ba: duration of the capacity rise, s", 0, 60),
    Field("failed", bool, "the brake does not act at all"),
    float_field("capacity_factor", "weakening factor on the capacity (1 = intact)", 0, 1),
]}
