"""Stick, slip and reversal of the friction elements at an instant.

The friction elements are the working brakes and the drum J5 held by the mechanism's
resistance (capacity (1 - eta) r T). At an event (a body's speed reaching zero, a stuck
body's holding torque reaching its capacity) and wherever the modes are made consistent,
each element's state, STUCK or the sign of its slip speed, is resolved against the torque
that would hold it: a stuck body whose holding torque exceeds its capacity slips, a body
at zero speed sticks if the torque is within the capacity and otherwise reverses (or goes
on), a direction change not seen as an event is taken. The loop repeats (at most four
times) until nothing changes: one element's change changes the others' torques.
"""
from __future__ import annotations

from collections import deque

import numpy as np

from . import kernels

_KINDS = {kernels.SLIP: "slip", kernels.STICK: "stick", kernels.REVERSE: "reverse"}


def describe(kind: str, tq: float, cap: float) -> str:
    """The event detail of a friction state change (f-strings: str.format with keywords
    costs several times as much, at every friction event)."""
    if kind == "slip":
        return f"holding torque {tq:.1f} > capacity {cap:.1f} N m"
    if kind == "stick":
        return f"holding torque {tq:.1f} <= capacity {cap:.1f} N m"
    return f"torque {tq:.1f} N m beyond capacity {cap:.1f}"


class ChatterWatch:
    """Too many switching events too close together: ``events`` within ``window_s``."""

    def __init__(self, events: int = 500, window_s: float = 1e-3):
        self.events, self.window_s = events, window_s
        self.recent: deque = deque(maxlen=events)

    def switch(self, t: float) -> str:
        """A switching event at t: a description where it makes the run chatter, else ""."""
        self.recent.append(t)
        if len(self.recent) == self.events and t - self.recent[0] < self.window_s:
            return f"{self.events} switching events within {self.window_s * 1e3:g} ms"
        return ""


class FrictionElements:
    """Resolves the friction states of a run (and keeps the compiled loop's rows per rope
    state: the torque rows it is given are kept by the caller, RopeState.rows)."""

    def __init__(self):
        self._parts_of: dict = {}

    def resolve(self, mdl, state: dict, x: np.ndarray, bodies: list, brake_caps: dict,
                torque_rows: np.ndarray, resist_row: np.ndarray, zero_speed: set) -> list:
        """Make ``state`` (by body) consistent with the full state ``x`` (a body that sticks
        gets speed 0 in x): ``bodies`` the friction elements, ``brake_caps`` the brakes'
        capacities now (by body; the others are held by the resistance, ``resist_row`` x),
        ``torque_rows`` the bodies' holding-torque rows, ``zero_speed`` the bodies whose
        speed reached zero. Returns the changes (kind "slip",
        "stick" or "reverse", body, holding torque, capacity) in order. The loop is one
        compiled call (kernels.resolve_friction)."""
        key = (id(torque_rows), tuple(bodies))  # (the rope rows are kept by the caller)
        parts = self._parts_of.get(key)
        if parts is None:
            n = len(bodies)
            parts = self._parts_of[key] = (
                np.ascontiguousarray(torque_rows[bodies]), np.array(resist_row),
                np.array([b in brake_caps for b in bodies], dtype=bool),
                np.array([mdl.w_index(b) for b in bodies], dtype=np.intp),
                torque_rows,  # (kept alive with its parts, so that its id stays its own)
                # the kernel's inputs and outputs, filled at each call (no arrays built
                # per call: a switch resolves the friction states at least once)
                np.zeros(n, dtype=np.int64), np.zeros(n), np.zeros(n, dtype=bool),
                np.empty((4 * n, 4)))
        rows, resist, is_brake, wi, _, states, caps, zero, out = parts
        for j, b in enumerate(bodies):
            states[j] = state[b]
            caps[j] = brake_caps.get(b, 0.0)
            zero[j] = b in zero_speed
        n = kernels.resolve_friction(states, x, rows, resist, caps, is_brake, wi, zero, out)
        for b, s in zip(bodies, states.tolist()):
            state[b] = s
        return [(_KINDS.get(kind, "reverse"), bodies[int(j)], tq, cap)
                for kind, j, tq, cap in out[:n].tolist()]
