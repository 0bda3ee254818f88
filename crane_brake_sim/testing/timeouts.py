"""How long the test bench waits, from one setting: ``timeout_scale``.

Every wait of :class:`~crane_brake_sim.testing.CraneSim` (the node's start-up, a step, a
service call, a command's delivery, an attached node's matching and samples) is a wait on a
condition with a limit; the limit is its base value below times the scale. A wait that is met
returns at once, so a generous limit costs nothing on a fast machine; it only decides how long a
test that is really stuck takes to fail.

The scale is, in order of precedence: the ``timeout_scale`` key of the ``crane_sim`` marker (or
``CraneSim(timeout_scale=...)``), the environment variable ``CRANE_SIM_TIMEOUT_SCALE``, else 1.
The bases are chosen for a machine loaded several times over (a load average of 5 on 2 cores:
the node's start-up, importing rclpy, numpy, scipy and the model and discovering its peers,
then takes a minute or more).
"""
from __future__ import annotations

import math
import os
import threading
import time
from dataclasses import dataclass
from typing import Any, Callable

ENV_VAR = "CRANE_SIM_TIMEOUT_SCALE"

#: base limits in seconds (scale 1)
BASE_S = {
    "start": 300.0,      # the node process up, its services and topics discovered
    "step": 600.0,       # one step: the node's reply and every sample of it delivered here
                         # (after the stop a step may compute the model for minutes on a
                         # loaded machine: a chattering stick-slip)
    "service": 120.0,    # any other service call (stop, reset, parameters, endpoints)
    "command": 60.0,     # a command's delivery acknowledged by the node's reader
    "match": 120.0,      # an attached node's publishers and subscriptions matched both ways
    "seen": 120.0,       # an attached node has taken the samples of a step
}


def scale_from_env(environ=None) -> float:
    """The scale in ``CRANE_SIM_TIMEOUT_SCALE`` (1 if unset); ValueError naming the value."""
    text = (os.environ if environ is None else environ).get(ENV_VAR, "").strip()
    return check_scale(text, ENV_VAR) if text else 1.0


def check_scale(value, where: str = "timeout_scale") -> float:
    try:
        scale = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{where} = {value!r}: must be a positive number (a factor on every "
                         "wait of the crane_sim fixture)") from None
    if not math.isfinite(scale) or scale <= 0:
        raise ValueError(f"{where} = {value!r}: must be a positive, finite number")
    return scale


@dataclass(frozen=True)
class Timeouts:
    """The limits of one :class:`CraneSim` (seconds), each ``BASE_S[name] * scale``."""

    scale: float = 1.0

    @classmethod
    def resolve(cls, scale: float | None = None) -> "Timeouts":
        """``scale`` if given (the marker's key), else the environment's, else 1."""
        return cls(check_scale(scale) if scale is not None else scale_from_env())

    def __getattr__(self, name: str) -> float:
        # start, step, service, command, match, seen
        try:
            return BASE_S[name] * self.scale
        except KeyError:
            raise AttributeError(name) from None

    def note(self) -> str:
        """For failure messages: where the limit came from and how to raise it."""
        return (f"(timeout_scale = {self.scale:g}; raise it with the crane_sim marker's "
                f"timeout_scale key or {ENV_VAR})")


def wait_on_condition(cond: threading.Condition, pred: Callable[[], Any], timeout: float,
                      what: str, state: Callable[[], str] | None = None) -> Any:
    """Wait, woken by every ``cond.notify_all()``, until ``pred()`` (called under the lock) is
    true, and return its value; AssertionError after ``timeout`` s naming ``what`` (and
    ``state()``, if given)."""
    end = time.monotonic() + timeout
    with cond:
        while True:
            value = pred()
            if value:
                return value
            left = end - time.monotonic()
            if left <= 0:
                detail = f" ({state()})" if state is not None else ""
                raise AssertionError(f"timed out after {timeout:g} s waiting for {what}{detail}")
            cond.wait(min(left, 0.5))
