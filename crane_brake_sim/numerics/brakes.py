"""The brakes of one run: their linings (brake_linings.py), which of them work (friction
elements with a capacity), the brake actions waiting for their instant (and the drive
takeovers, which wait in the same queue: takeover.py), and the capacity profile's
breakpoints (segment boundaries).

The simulator asks it for capacities, the next action's instant and the actions due, and
tells it what acted; what an action does to the motion (leaving the steady motion,
resolving the friction states) stays the simulator's.
"""
from __future__ import annotations

import copy
from dataclasses import replace

from ..model.actions import BrakeFault, BrakeRelease, action_to_dict
from ..model.crane import CraneModel
from ..model.parameters import BRAKE_FIELDS, Config
from ..model.telemetry import Event
from .brake_linings import (BrakeLining, act_on_lining, action_detail, capacity_breakpoints,
                            lining_named)


class Brakes:
    """The brakes of a run (``mdl``: the crane model at the start; ``config``: its brakes'
    configured capacities and faults)."""

    def __init__(self, mdl: CraneModel, config: Config):
        #: the working brakes by body (not failed from the start); and the friction
        #: elements' bodies: theirs and the drum's (held by the mechanism's resistance)
        self.brake_of_body = {bk.body: bk for bk in mdl.brakes if not bk.failed}
        self.friction_bodies = sorted(set(self.brake_of_body) | {mdl.drum})
        self.linings = [BrakeLining(bk, cb.capacity_Nm, mdl.i_g, cb.capacity_factor, cb.failed)
                        for bk, cb in zip(mdl.brakes, config.brakes)]
        self.lining_of_body = {ln.body: ln for ln in self.linings}
        self.pending: list = []  # (time, sequence, action, detail), in time order (also
        # DriveTakeover: the simulator hands it to takeover.py when due)
        self.count = 0
        self.breakpoints: list = []  # the capacity profile's: from the brakes' drop

    def named(self, name: str) -> BrakeLining:
        """The lining of brake ``name`` (ValueError naming the brakes there are)."""
        return lining_named(self.linings, name)

    def check(self, action) -> None:
        """ValueError (ConfigError) where a BrakeRelease / BrakeFault names no brake or sets
        a value out of range."""
        self.named(action.brake)
        if isinstance(action, BrakeFault):
            for key in ("capacity_factor", "delay_s"):
                value = getattr(action, key)
                if value is not None:
                    BRAKE_FIELDS[key].coerce(value)  # ConfigError (a ValueError) if out of range

    def apply(self, action, t: float, detail: str) -> Event:
        """BrakingSimulator.apply of a brake action: checked, scheduled at t (the model time
        or later; ``detail``: how late, lateness), its event."""
        self.check(action)
        self.schedule(t, action, detail)
        return Event(t, action_kind(action), action.brake, action_detail(action, detail),
                     {"action": action_to_dict(action)})

    def schedule(self, t: float, action, detail: str) -> None:
        """``action`` to act at t (ties in the order scheduled)."""
        self.count += 1
        self.pending.append((t, self.count, action, detail))
        self.pending.sort(key=lambda p: (p[0], p[1]))

    def next_action_time(self) -> float | None:
        return self.pending[0][0] if self.pending else None

    def due(self, t: float, tol: float) -> list:
        """The actions due at t (within ``tol``), taken from the queue in order:
        [(time, action, detail)]."""
        out = []
        while self.pending and self.pending[0][0] <= t + tol:
            t_a, _, action, late = self.pending.pop(0)
            out.append((t_a, action, late))
        return out

    def act(self, action, t: float, tol: float, i_g: float) -> tuple:
        """act_on_lining of ``action`` at t: (its lining, whether it changed anything, the
        effect as the event reports it)."""
        lining = self.named(action.brake)
        changed, effect = act_on_lining(lining, action, t, tol, i_g)
        return lining, changed, effect

    def capacity(self, body: int, t: float, tol: float) -> tuple[float, float]:
        """(capacity, slope) of the brake on ``body`` at time t (drum axis): its lining's
        profile (from its drop, the stop's or its own release output's); 0 where no
        working brake is."""
        if body not in self.brake_of_body:
            return 0.0, 0.0
        return self.lining_of_body[body].capacity(t, tol)

    def capacities(self, t: float, tol: float) -> dict:
        """:meth:`capacity` of each working brake at t, by body in brake_of_body's order
        (once per segment and per event: one tolerance)."""
        linings = self.lining_of_body
        return {b: linings[b].capacity(t, tol) for b in self.brake_of_body}

    def holding_capacities(self, t: float, tol: float) -> dict:
        """Each working brake's capacity at t, by body (the friction states' resolution)."""
        linings = self.lining_of_body
        return {b: linings[b].capacity(t, tol)[0] for b in self.brake_of_body}

    def drop(self, t: float, tol: float) -> None:
        """Every brake actuator switched off at t (a brake dropped already keeps its
        origin); the breakpoints from there."""
        for lining in self.linings:
            lining.drop(t, tol)
        self.refresh_breakpoints()

    def refresh_breakpoints(self) -> None:
        self.breakpoints = capacity_breakpoints(self.linings, self.brake_of_body)

    def dropped(self) -> list:
        """Per brake: whether its lining is dropped (not lifted)."""
        return [not ln.released for ln in self.linings]

    def any_can_act_after(self, t: float, tol: float) -> bool:
        """Whether a working brake can still give torque after t."""
        return any(ln.can_act_after(t, tol) for ln in self.linings
                   if ln.body in self.brake_of_body)

    def sync(self, mdl: CraneModel, lining: BrakeLining, state: dict | None,
             x) -> tuple[CraneModel, set]:
        """Keep the crane model's brake (failed or not: telemetry, held) and the friction
        elements in step with a lining that changed: (the crane model, a new object where
        its brake changed, sharing the matrices: the segments already computed keep the
        brakes they were computed with; the bodies that join the friction elements at rest).
        A failed brake stays a friction element with capacity 0 (no torque, no event); one
        that could not act from the start becomes one when it can, its friction state in
        ``state`` (by body; None on the analytic steady motion: none yet) from its speed
        in the full state ``x``."""
        i = self.linings.index(lining)
        bk = mdl.brakes[i]
        if bk.failed != lining.model.failed or bk.capacity_Nm != lining.capacity_Nm:
            new = replace(bk, failed=lining.model.failed, capacity_Nm=lining.capacity_Nm)
            mdl = copy.copy(mdl)
            mdl.brakes = mdl.brakes[:i] + (new,) + mdl.brakes[i + 1:]
        if lining.model.failed or lining.body in self.brake_of_body:
            return mdl, set()
        self.brake_of_body[lining.body] = mdl.brakes[i]
        self.friction_bodies = sorted(set(self.brake_of_body) | {mdl.drum})
        if state is None:
            return mdl, set()
        w = x[mdl.w_index(lining.body)]
        state[lining.body] = 1 if w >= 0 else -1
        return mdl, ({lining.body} if w == 0.0 else set())


def lateness(t_s: float, now_s: float) -> tuple[float, str]:
    """An action for t_s at the model time now_s: (its instant, not before now_s; how late
    it is applied, as the event's detail says it, "" if not late)."""
    late = now_s - float(t_s)
    return max(float(t_s), now_s), (f"applied {late * 1e3:.3f} ms late" if late > 0 else "")


def action_kind(action) -> str:
    """The event kind of a brake action."""
    return "brake_release" if isinstance(action, BrakeRelease) else "brake_fault"
