"""Brake feedback contacts: what each brake's microswitch reports (lifted / dropped).

The contact follows the armature, and reaches the controller ``switch_delay_s`` after it (the
microswitch's own travel and bounce, the input filter of the controller's card). The armature
is taken as dropped where the lining acts (``brake_capacity_Nm > 0``), and, for a brake whose
lining has failed (``brake_state`` failed: no torque, the armature drops all the same), from
``delay_s`` (t_bs) after the instant it was told to drop (the stop, or its release output
set to 0) until it is told to lift. So a failed brake reports "dropped" while its drum keeps
turning: what a brake monitor has to find with the drum encoder.
"""
from __future__ import annotations

import math

import numpy as np

from crane_brake_sim.model.telemetry import BRAKE_FAILED


class BrakeContacts:
    """The contacts of a run's brakes (see the module docstring); feed samples in time order."""

    def __init__(self, brake_names, delays_s, switch_delay_s: float):
        self.names = tuple(brake_names)
        self._delays = [float(d) for d in delays_s]
        self._switch = max(float(switch_delay_s), 0.0)
        n = len(self.names)
        self.lifted = [True] * n          # what the contact reports now (a run starts lifted)
        self._target = [True] * n         # the armature's state
        self._switch_at = [math.inf] * n  # when the contact follows the armature
        self._index_of: tuple | None = None  # the telemetry's brake names, their columns
        self._index: dict[str, int] = {}

    def _commanded_drop(self, b: int, t: float, stop_s: float | None, actions) -> bool:
        """Told to drop by ``t`` and its t_bs has passed (failed linings only)."""
        name = self.names[b]
        dropped_at = stop_s if stop_s is not None else None
        lifted_at = None
        for a in actions:
            if a.get("type") == "BrakeRelease" and a.get("brake") == name and a["t_s"] <= t:
                if a.get("released"):
                    lifted_at = a["t_s"]
                elif dropped_at is None or a["t_s"] < dropped_at:
                    dropped_at = a["t_s"]
        if dropped_at is None or (lifted_at is not None and lifted_at > dropped_at):
            return False
        return t >= dropped_at + self._delays[b]

    def update(self, tel, k0: int, k1: int, stop_s: float | None, actions) -> None:
        """Samples k0..k1-1 of a telemetry block (the next ones in time)."""
        if k1 <= k0:
            return
        if tel.brake_names is not self._index_of:
            self._index = {n: j for j, n in enumerate(tel.brake_names)}
            self._index_of = tel.brake_names
        index = self._index
        if k1 - k0 == 1:     # (a node's tick at the publish rate: on floats, the same rule)
            t = float(tel.time_s[k0])
            capacity = tel.brake_capacity_Nm[k0].tolist()
            state = tel.brake_state[k0].tolist()
            for b, name in enumerate(self.names):
                j = index.get(name)
                if j is None:
                    continue
                dropped = capacity[j] > 0
                if not dropped and state[j] == BRAKE_FAILED:
                    dropped = self._commanded_drop(b, t, stop_s, actions)
                self._follow_one(b, t, not dropped)
            return
        times = tel.time_s[k0:k1]
        for b, name in enumerate(self.names):
            j = index.get(name)
            if j is None:
                continue
            dropped = tel.brake_capacity_Nm[k0:k1, j] > 0
            failed = tel.brake_state[k0:k1, j] == BRAKE_FAILED
            if failed.any():   # a failed lining: its armature drops when it is told to
                dropped = dropped.copy()
                for k in np.flatnonzero(failed & ~dropped):
                    dropped[k] = self._commanded_drop(b, float(times[k]), stop_s, actions)
            self._follow(b, times, ~dropped)

    def _follow_one(self, b: int, t: float, lifted: bool) -> None:
        """:meth:`_follow` for one sample."""
        if lifted != self._target[b]:
            self._target[b] = lifted
            self._switch_at[b] = t + self._switch
        if t + 1e-12 >= self._switch_at[b]:
            self.lifted[b] = self._target[b]
            self._switch_at[b] = math.inf

    def _follow(self, b: int, times, lifted) -> None:
        """The armature's states ``lifted`` at ``times`` (in order): where it changes the
        contact is due ``switch_delay_s`` later, and follows at the first sample from then
        (the samples between two changes are one segment: only its last time matters)."""
        prev = np.empty(len(lifted), dtype=bool)
        prev[0] = self._target[b]
        prev[1:] = lifted[:-1]
        changes = np.flatnonzero(lifted != prev)
        bounds = list(changes) + [len(lifted)]
        if bounds[0] != 0:
            bounds.insert(0, 0)
        change_set = set(changes.tolist())
        for s, e in zip(bounds[:-1], bounds[1:]):
            if s in change_set:
                self._target[b] = bool(lifted[s])
                self._switch_at[b] = float(times[s]) + self._switch
            if float(times[e - 1]) + 1e-12 >= self._switch_at[b]:
                self.lifted[b] = self._target[b]
                self._switch_at[b] = math.inf
