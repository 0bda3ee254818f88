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
        index = {n: j for j, n in enumerate(tel.brake_names)}
        times = tel.time_s[k0:k1]
        for b, name in enumerate(self.names):
            j = index.get(name)
            if j is None:
                continue
            acting = tel.brake_capacity_Nm[k0:k1, j] > 0
            failed = tel.brake_state[k0:k1, j] == BRAKE_FAILED
            for k in range(len(times)):
                t = float(times[k])
                if failed[k]:
                    dropped = bool(acting[k]) or self._commanded_drop(b, t, stop_s, actions)
                else:
                    dropped = bool(acting[k])
                if (not dropped) != self._target[b]:
                    self._target[b] = not dropped
                    self._switch_at[b] = t + self._switch
                if t + 1e-12 >= self._switch_at[b]:
                    self.lifted[b] = self._target[b]
                    self._switch_at[b] = math.inf
