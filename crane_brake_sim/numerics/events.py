"""Locating events in time: the event functions of a segment and their roots."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .tolerances import ROOT_XTOL  # noqa: F401 - (its users import it from here too)

STUCK = 0  # friction-element state; otherwise the sign of its slip speed (+1 / -1)

# What a slack rope waits for (the rope carries tension only, T = k_w eps + c_w eps' while
# taut). It goes slack where T reaches zero; the elongation is then still positive (the
# damping pulled the tension down first) or, at a landing that bounces, zero.
SLACK_STRETCHED = "stretched"  # elongation > 0: taut again where k_w eps + c_w eps' rises
                               # through zero (tension continuous), loose where eps reaches 0
SLACK_LOOSE = "loose"          # elongation <= 0: taut again only where it rises through zero


@dataclass
class EventFunction:
    """One scalar function of a segment whose upward zero crossing is an event."""

    kind: str   # "zero_speed", "break_loose", "slack", "taut_tension", "taut_elongation", "loose",
                # "refresh_shorter", "refresh_longer"
    body: int   # body index or -1
    row: int    # row in the event-function matrices


def secant_start(a: float, b: float, fa: float, fb: float) -> float:
    """locate_root's first guess in [a, b]: the secant's root where fb > fa, else the
    midpoint (plain Python: kernels.column_root compiles the same function)."""
    x = 0.5 * (a + b)
    if fb > fa:
        x = a + (b - a) * (-fa / (fb - fa))
        if not (a < x < b):
            x = 0.5 * (a + b)
    return x


def newton_bisect_step(a: float, b: float, x: float, fx: float, dfx: float, xtol: float):
    """One step of locate_root's iteration from x (f(x) = fx, f'(x) = dfx): the bracket
    [a, b] narrowed, the next x and whether it is the root (1: a Newton step below xtol
    inside the bracket; 2: the bracket below xtol, x its midpoint; 0: go on). Plain
    Python: kernels.column_root compiles the same function, so that the iteration is
    written once."""
    if fx > 0:
        b = x
    else:
        a = x
    step = fx / dfx if dfx != 0.0 else np.inf
    if abs(step) <= xtol and a <= x - step <= b:
        return a, b, x - step, 1
    x = x - step
    if not (a < x < b):
        x = 0.5 * (a + b)
    if b - a <= xtol:
        return a, b, 0.5 * (a + b), 2
    return a, b, x, 0


def locate_root(f, a: float, b: float, fa: float | None = None, fb: float | None = None) -> float:
    """Root of f in [a, b] with f(a) <= 0 < f(b); f returns (value, derivative).

    Newton steps kept inside the bracket, bisection when a step would leave it (as
    Numerical Recipes' rtsafe): a few evaluations to 1e-12 s. ``fa``, ``fb``: the values
    at a and b where known (from the event grid); the first guess is then the secant's root.
    kernels.column_root is the same iteration on an event function, compiled.
    """
    if fa is None:
        fa = f(a)[0]
    if fa > 0:
        return a
    x = secant_start(a, b, fa, -np.inf if fb is None else fb)
    for _ in range(200):
        fx, dfx = f(x)
        a, b, x, done = newton_bisect_step(a, b, x, fx, dfx, ROOT_XTOL)
        if done:
            return x
    return 0.5 * (a + b)
