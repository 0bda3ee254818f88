"""The named outcome of a run: what a test of a safety controller asserts on.

Outcomes: ``held``, ``drive_holding``, ``drive_creeping``, ``rope_slack``, ``overload``,
``runaway``, ``load_dropped`` ("" while undecided). Precedence, in three classes:

1. the loss of the load, ``runaway`` or ``load_dropped``: the first of them wins (a runaway
   that ends with the rope paid out stays ``runaway``, the cause; the drop is still an event);
2. otherwise a limit exceeded, ``rope_slack`` or ``overload``: the first of them wins;
3. otherwise ``held`` while the mechanism is held: it goes back to undecided if a brake
   slips again, and any fact of class 1 or 2 overrides it (held with a shaft overloaded on
   the way is ``overload``); else ``drive_holding`` while the drive, taken over after the
   stop (brake-failure takeover, numerics/takeover.py), holds the load at zero speed with no
   brake holding, or ``drive_creeping`` while it moves the load at a creep set-point it has
   reached: undecided again when neither holds.

A drive takeover withdraws a ``runaway`` noted because no working brake was left and the drum
accelerated downwards (a braking means is back; noted again if the drive cannot hold), unless
the drum is beyond the overspeed limit at the takeover: a runaway that passed the speed limit
stays.

A lasting fact (1, 2) keeps its first instant as ``outcome_time_s``. The definitions and the
limits they use are in docs/model.md, section 11 (the ``safety.*`` keys).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import kernels
from .events import locate_root

OUTCOMES = ("held", "drive_holding", "drive_creeping", "rope_slack", "overload", "runaway",
            "load_dropped")
#: the outcomes of the drive after a takeover (class 0, below held)
DRIVEN = ("drive_holding", "drive_creeping")
#: the detail of a runaway for want of braking (a takeover withdraws it; not overspeed)
NO_BRAKING_RUNAWAY = "no working brake and the drum accelerating downwards"
_CLASS = {"rope_slack": 1, "overload": 1, "runaway": 2, "load_dropped": 2}  # (held: 0)


@dataclass(frozen=True)
class SafetyLimits:
    """The limits of the outcomes, in the simulator's units (drum axis where it is)."""

    overspeed_rad_s: float          # drum speed beyond which the run is a runaway
    max_rope_length_m: float        # rope fully paid out: the load is dropped
    ground_rope_length_m: float     # rope length at which the load reaches the ground (inf: none)
    shaft_torque_Nm: float          # any shaft, high-speed side (as the telemetry)
    rope_force_N: float

    @classmethod
    def of(cls, config, drum_speed_per_rpm: float) -> "SafetyLimits":
        s = config.safety
        return cls(overspeed_rad_s=s.overspeed_factor * config.drivetrain.rated_speed_rpm
                   * drum_speed_per_rpm,
                   max_rope_length_m=s.max_rope_length_m,
                   ground_rope_length_m=(s.ground_rope_length_m if s.ground_rope_length_m > 0
                                         else float("inf")),
                   shaft_torque_Nm=s.shaft_torque_limit_Nm, rope_force_N=s.rope_force_limit_N)


class OutcomeTracker:
    """The outcome so far from the facts the simulator reports (see the module doc)."""

    def __init__(self):
        self.facts: dict[str, tuple[float, str]] = {}  # lasting facts: first (time, why)
        self.held: tuple[float, str] | None = None      # held since (time, why)
        self.driven: tuple[str, float, str] | None = None  # (DRIVEN name, since, why)

    @property
    def outcome(self) -> str:
        return self._current()[0]

    @property
    def time_s(self) -> float | None:
        return self._current()[1]

    @property
    def detail(self) -> str:
        return self._current()[2]

    def _current(self) -> tuple[str, float | None, str]:
        if self.facts:
            # the highest class, the first fact within it
            name = min(self.facts, key=lambda n: (-_CLASS[n], self.facts[n][0]))
            return (name, *self.facts[name])
        if self.held is not None:
            return ("held", *self.held)
        if self.driven is not None:
            return self.driven
        return ("", None, "")

    def note(self, name: str, t: float, detail: str = "") -> bool:
        """A fact happened at t; True if the outcome changed."""
        before = self.outcome
        if name == "held":
            if self.held is None:
                self.held = (t, detail)
        elif name in DRIVEN:
            if self.driven is None or self.driven[0] != name:
                self.driven = (name, t, detail)
        elif name not in self.facts:
            self.facts[name] = (t, detail)
        return self.outcome != before

    def unheld(self) -> bool:
        """The mechanism is no longer held; True if the outcome changed."""
        before = self.outcome
        self.held = None
        return self.outcome != before

    def on_event(self, kind: str, t: float) -> str:
        """What a simulator event of ``kind`` at t says of the outcome (``held``: held, noted;
        ``braking``: no longer held; ``slack``: rope_slack): the outcome event's detail where
        it changed the outcome, else ""."""
        if kind == "held":
            detail = "every working brake holds its drum"
            return detail if self.note("held", t, detail) else ""
        if kind == "braking":
            return "no longer held" if self.unheld() else ""
        if kind == "slack":
            detail = "the rope went slack"
            return detail if self.note("rope_slack", t, detail) else ""
        return ""

    def undriven(self) -> bool:
        """The drive neither holds nor creeps the load; True if the outcome changed."""
        before = self.outcome
        self.driven = None
        return self.outcome != before

    def withdraw_no_braking_runaway(self) -> bool:
        """A braking means is back (drive takeover): the runaway for want of one is withdrawn
        (not one for overspeed); True if the outcome changed."""
        before = self.outcome
        fact = self.facts.get("runaway")
        if fact is not None and fact[1].startswith(NO_BRAKING_RUNAWAY):
            del self.facts["runaway"]
        return self.outcome != before


def watched_lengths(lim: SafetyLimits) -> list:
    """(rope length, +1 paying out / -1 winding up through it, what, detail) watched on the
    integrated motion (the limit switches are the drive's event functions, drive.py)."""
    out = [(lim.max_rope_length_m, 1, "load_dropped",
            f"the rope is fully paid out (rope length {lim.max_rope_length_m:g} m, "
            "safety.max_rope_length_m)")]
    if np.isfinite(lim.ground_rope_length_m):
        out.append((lim.ground_rope_length_m, 1, "load_dropped",
                    f"the load reached the ground (rope length {lim.ground_rope_length_m:g} m, "
                    "safety.ground_rope_length_m)"))
    return out


def steady_overload(x_run: np.ndarray, mdl, lim: SafetyLimits) -> bool:
    """Whether the steady motion's constant loads are beyond the design limits."""
    torques = np.abs(x_run[mdl.iq] * mdl.k / mdl.i_g)
    return bool(torques.max(initial=0.0) > lim.shaft_torque_Nm or mdl.m_Q * mdl.g > lim.rope_force_N)


def first_beyond_limits(grid_q, t0: float, facts, shaft_names, lim: SafetyLimits) -> list:
    """Overload and overspeed on a segment's event grid (spacing <= event_step_s): the
    first grid instant beyond a limit, (outcome, clock time, what) of those not in
    ``facts`` yet. ``grid_q``: [(tau since t0, quantities)] (ExactExtrema's columns:
    shaft torques, rope force, ..., drum speed, payload velocity)."""
    S = len(shaft_names)
    out, facts = [], set(facts)
    for tau, Q in grid_q:
        if not tau.size:
            continue
        if kernels.within_limits(Q, S, lim.shaft_torque_Nm, lim.rope_force_N,
                                 lim.overspeed_rad_s):
            continue  # (the common case, in one pass)
        if "overload" not in facts:
            shaft = np.abs(Q[:, :S]) > lim.shaft_torque_Nm
            rope = Q[:, S] > lim.rope_force_N
            over = shaft.any(axis=1) | rope
            if over.any():
                k = int(np.argmax(over))
                if rope[k]:
                    what = (f"rope force {Q[k, S]:.0f} N beyond "
                            f"safety.design_limits.rope_force_N = {lim.rope_force_N:g}")
                else:
                    j = int(np.argmax(shaft[k]))
                    what = (f"shaft {shaft_names[j]} torque {Q[k, j]:.1f} N m beyond "
                            f"safety.design_limits.shaft_torque_Nm = {lim.shaft_torque_Nm:g}")
                out.append(("overload", t0 + float(tau[k]), what))
                facts.add("overload")
        if "runaway" not in facts:
            fast = np.abs(Q[:, -2]) > lim.overspeed_rad_s
            if fast.any():
                k = int(np.argmax(fast))
                out.append(("runaway", t0 + float(tau[k]),
                            f"drum speed {Q[k, -2]:.3f} rad/s beyond "
                            f"safety.overspeed_factor x n_e = {lim.overspeed_rad_s:.3f} rad/s"))
                facts.add("runaway")
    return out


def runaway_start(plan, t: float, x_end: np.ndarray) -> float | None:
    """Where a segment [plan.t0, t] shows the load running away (the drive off, no working
    brake able to act, checked by the caller): the drum turning downwards faster at the
    end (``x_end``) than at the start, since the start or since the drum turned downwards
    in it (located on the exact solution); None if it does not."""
    mdl = plan.mdl
    wi = mdl.w_index(mdl.drum)
    w0, w1 = plan.x0[wi], x_end[wi]
    if not (w1 < 0.0 and w1 < w0):
        return None
    if w0 < 0.0:
        return plan.t0

    def w_at(tau):
        X, _, _ = plan.full(plan.evaluate_point(tau))
        x_dot = plan.data.modal.A @ X[0, plan.keep] + plan.seg_forcing[0] \
            + tau * plan.seg_forcing[1]
        k = int(np.flatnonzero(plan.keep == wi)[0])
        return -X[0, wi], -x_dot[k]
    return plan.t0 + locate_root(w_at, 0.0, t - plan.t0, -w0, -w1)


def held_now(stopped: bool, dropped: list, brakes, state: dict, stuck) -> bool | None:
    """Whether every working brake holds its drum (a phase: held, else braking); None while
    the motion runs (no stop, no brake dropped: on the dynamic path, a speed command).
    The working brakes are those dropped and not failed: after the stop every brake
    (unless lifted again or not yet dropped by a controlled stop); before it, the ones a
    controller dropped while the drive runs (``brakes``: the crane model's, ``state``:
    the friction states by body, ``stuck``: their STUCK)."""
    if not stopped and not any(dropped):
        return None
    working = [b.body for b, d in zip(brakes, dropped) if d and not b.failed]
    return bool(working) and all(state[b] == stuck for b in working)


def turning_against(drum_state: int, w0: float) -> bool:
    """Whether the drum turns against the direction of the motion before the stop (the
    summary's backward motion; a held or resting drum does not): ``drum_state`` its
    friction state (STUCK = 0 or the slip sign), ``w0`` the steady drum speed."""
    w0_sign = int(w0 > 0) - int(w0 < 0)
    return bool(drum_state) and w0_sign != 0 and drum_state == -w0_sign
