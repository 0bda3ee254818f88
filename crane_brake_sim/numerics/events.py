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


def first_crossing(H: np.ndarray):
    """Index i >= 1 of the first grid row where some column goes from <= 0 to > 0, and
    the columns that do there; (None, None) if none does. H: (K, F)."""
    cross = (H[:-1] <= 0.0) & (H[1:] > 0.0)
    # the first crossing in row-major order is in the first row that has one (one pass
    # over the flat array, not a reduction along each short row)
    flat = cross.reshape(-1)
    j = int(np.argmax(flat)) if flat.size else 0
    if not flat.size or not flat[j]:
        return None, None
    i = j // cross.shape[1]
    return i + 1, np.nonzero(cross[i])[0]


def locate_root(f, a: float, b: float, fa: float | None = None, fb: float | None = None) -> float:
    """Root of f in [a, b] with f(a) <= 0 < f(b); f returns (value, derivative).

    Newton steps kept inside the bracket, bisection when a step would leave it (as
    Numerical Recipes' rtsafe): a few evaluations to 1e-12 s. ``fa``, ``fb``: the values
    at a and b where known (from the event grid); the first guess is then the secant's root.
    """
    if fa is None:
        fa = f(a)[0]
    if fa > 0:
        return a
    x = 0.5 * (a + b)
    if fb is not None and fb > fa:
        x = a + (b - a) * (-fa / (fb - fa))
        if not (a < x < b):
            x = 0.5 * (a + b)
    for _ in range(200):
        fx, dfx = f(x)
        if fx > 0:
            b = x
        else:
            a = x
        step = fx / dfx if dfx else np.inf
        if abs(step) <= ROOT_XTOL and a <= x - step <= b:
            return x - step
        x = x - step
        if not (a < x < b):
            x = 0.5 * (a + b)
        if b - a <= ROOT_XTOL:
            break
    return 0.5 * (a + b)
