"""Each brake's capacity on the simulation clock, as its release output and faults make it.

A brake is dropped (its lining closes) by the emergency stop or by its own release output
(:class:`~crane_brake_sim.model.actions.BrakeRelease` with ``released=False``), lifted again
by ``released=True``, and changed by a :class:`~crane_brake_sim.model.actions.BrakeFault`.
The capacity M_bs(t) stays piecewise linear in time, so the simulator's exact solution between
events holds; the instants where its slope changes are segment boundaries (breakpoints).

Chosen semantics (docs/model.md, section 5):

* **drop** at t_d: capacity 0 until t_d + t_bs, then a linear rise to the full capacity over
  t_ba (the paper's profile, from the brake's own drop instead of the common stop time);
* **lift** at t_l: the lining keeps its capacity for the same delay t_bs (the armature must
  be pulled in), then the capacity falls linearly at the rate it rises (full to 0 in t_ba);
  dropping again while it lifts starts a rise from the value it has then, again after t_bs;
* **failed** from t: no torque from t on (the capacity is 0; a stuck drum breaks loose);
  ``failed=False`` restores it;
* **capacity_factor** from t: the capacity is the intact capacity times the factor from t on
  (a jump where the brake already acts);
* **delay_s** from t: the new t_bs applies to the engagement in progress only while its rise
  has not begun (if the new delay has already elapsed, the rise starts at t); once the
  capacity is rising or full, or after a lift, it applies to the next drop / lift.

Without any of these the capacity is computed exactly as the paper's profile from the stop,
with the same arithmetic as :class:`~crane_brake_sim.model.crane.BrakeModel` (a run without
actions gives the same numbers as before actions existed).
"""
from __future__ import annotations

import bisect
from dataclasses import replace

from ..model.actions import BrakeRelease
from ..model.crane import BrakeModel


class BrakeLining:
    """The capacity M_bs(t) of one brake on the drum axis, absolute clock."""

    def __init__(self, model: BrakeModel, high_speed_capacity_Nm: float, gear_ratio: float,
                 capacity_factor: float, failed: bool):
        self.name = model.name
        self.body = model.body
        self.high_speed_capacity_Nm = high_speed_capacity_Nm  # intact, as configured
        self.gear_ratio = gear_ratio
        self.capacity_factor = capacity_factor
        self.failed = failed
        self.delay_s = model.delay_s
        self.ramp_s = model.ramp_s
        self.model = model        # the paper's profile with the capacity as it is now
        self.origin_s: float | None = None   # drop instant of the plain profile (None: open)
        # after a lift (or a re-drop, or a delay change): [(time, fraction of the capacity)],
        # linear in between, constant outside; None while the plain profile holds
        self.knots: list[tuple[float, float]] | None = None
        self.released = True      # the release output: True = lining lifted (or lifting)
        self._last_capacity: tuple | None = None  # (capacity's memo)

    # ------------------------------------------------------------------ the profile

    @property
    def capacity_Nm(self) -> float:
        """The full capacity now (drum axis): 0 if failed."""
        return self.model.capacity_Nm

    def capacity(self, t: float, tol: float) -> tuple[float, float]:
        """(capacity, slope) at time t on the interval that starts there (drum axis); times
        within ``tol`` of a breakpoint count as the breakpoint."""
        # the simulator asks several times per instant (the friction states, then the
        # segment): the last answer, while the profile is the same objects (every change
        # replaces self.model or self.knots, or sets origin_s)
        last = self._last_capacity
        if (last is not None and last[0] == t and last[1] == tol and last[2] is self.model
                and last[3] is self.knots and last[4] == self.origin_s):
            return last[5]
        result = self._capacity_at(t, tol)
        self._last_capacity = (t, tol, self.model, self.knots, self.origin_s, result)
        return result

    def _capacity_at(self, t: float, tol: float) -> tuple[float, float]:
        if self.model.failed:
            return 0.0, 0.0
        if self.knots is None:
            if self.origin_s is None:
                return 0.0, 0.0
            ta = self._plain_time(t, tol)
            return self.model.capacity(ta), self.model.capacity_slope(ta)
        s, slope = self._knot_shape(t, tol)
        C = self.capacity_Nm
        return C * s, C * slope

    def _plain_time(self, t: float, tol: float) -> float:
        ta = t - self.origin_s
        for tb in self.model.breakpoints():  # t_stop + t_bs - t_stop need not round to t_bs
            if abs(ta - tb) < tol:
                ta = tb
        return ta

    def _knot_shape(self, t: float, tol: float) -> tuple[float, float]:
        """(fraction of the capacity, its slope) of the knot profile at t."""
        times = [k[0] for k in self.knots]
        for tk in times:
            if abs(t - tk) < tol:
                t = tk
        i = bisect.bisect_right(times, t) - 1  # the last knot at or before t
        if i < 0:
            return self.knots[0][1], 0.0
        if i == len(times) - 1:
            return self.knots[-1][1], 0.0
        (t0, s0), (t1, s1) = self.knots[i], self.knots[i + 1]
        slope = (s1 - s0) / (t1 - t0)
        return s0 + slope * (t - t0), slope

    def _shape(self, t: float, tol: float) -> float:
        """Where the lining is at t, as a fraction of closed (whatever the capacity)."""
        if self.knots is not None:
            return self._knot_shape(t, tol)[0]
        if self.origin_s is None:
            return 0.0
        ta, d, r = self._plain_time(t, tol), self.model.delay_s, self.model.ramp_s
        if ta < d:
            return 0.0
        return 1.0 if r <= 0.0 or ta >= d + r else (ta - d) / r

    def breakpoints(self) -> list[float]:
        """The instants where the capacity's slope changes (absolute clock)."""
        if self.model.failed:
            return []
        if self.knots is not None:
            return [k[0] for k in self.knots if k[0] > float("-inf")]
        if self.origin_s is None:
            return []
        return [self.origin_s + tb for tb in self.model.breakpoints()]

    def can_act_after(self, t: float, tol: float) -> bool:
        """Whether the brake has, or gets without a new command, a capacity after t."""
        if self.model.failed:
            return False
        if self.knots is None:
            return self.origin_s is not None
        s, slope = self._knot_shape(t, tol)
        return s > 0.0 or slope > 0.0 or any(v > 0.0 for tk, v in self.knots if tk > t)

    def _to_knots(self) -> None:
        """Express the plain profile as knots (before the profile changes shape)."""
        if self.knots is not None:
            return
        if self.origin_s is None:
            self.knots = [(float("-inf"), 0.0)]
        else:
            d = self.origin_s + self.model.delay_s
            self.knots = [(d, 0.0), (d + self.model.ramp_s, 1.0)]

    def _move_to(self, t_start: float, target: float, tol: float) -> None:
        """From t_start on, move the lining linearly at the ramp's rate (closed to open in
        t_ba) to ``target`` (0: lifted, 1: closed), from where it is then."""
        s = self._shape(t_start, tol)
        self._to_knots()
        kept = [k for k in self.knots if k[0] < t_start - tol]
        kept.append((t_start, s))
        kept.append((t_start + self.ramp_s * abs(target - s), target))
        self.knots = kept

    # ------------------------------------------------------------------ commands

    def drop(self, t: float, tol: float) -> bool:
        """The release output drops at t (the lining closes); False if already dropped."""
        if not self.released:
            return False
        self.released = False
        if self.knots is None and self.origin_s is None:
            self.origin_s = t  # the paper's profile from t: the same arithmetic as before
        else:
            self._move_to(t + self.delay_s, 1.0, tol)
        return True

    def lift(self, t: float, tol: float) -> bool:
        """The release output is set at t (the lining lifts after t_bs); False if already."""
        if self.released:
            return False
        self.released = True
        self._move_to(t + self.delay_s, 0.0, tol)
        return True

    def set_capacity(self, failed: bool | None, factor: float | None) -> None:
        """Failure / weakening from now on (the profile's shape is kept, its height changes)."""
        if failed is not None:
            self.failed = bool(failed)
        if factor is not None:
            self.capacity_factor = float(factor)
        # (as CraneModel: the high-speed capacity times the factor, times i_g)
        effective = (0.0 if self.failed else
                     self.high_speed_capacity_Nm * self.capacity_factor * self.gear_ratio)
        self.model = replace(self.model, capacity_Nm=effective, failed=effective == 0.0)

    def set_delay(self, t: float, delay_s: float, tol: float) -> str:
        """A new t_bs from t; returns what it changed (for the event's detail)."""
        new = float(delay_s)
        if self.knots is None and self.origin_s is not None:
            if t < self.origin_s + self.model.delay_s - tol:
                # the rise of this engagement has not begun: after the new delay, or now
                self.delay_s = new
                self.model = replace(self.model, delay_s=max(new, t - self.origin_s))
                return "applies to this engagement (its rise had not begun)"
            self._to_knots()  # the engagement in progress keeps its delay
        self.delay_s = new
        if self.knots is None:  # not dropped yet
            self.model = replace(self.model, delay_s=new)
            return "applies when the brake drops"
        return "the brake already engaged: applies from its next drop or lift"


def lining_named(linings: list, name: str) -> BrakeLining:
    """The lining of brake ``name`` (ValueError naming the brakes there are)."""
    for lining in linings:
        if lining.name == name:
            return lining
    raise ValueError(f"unknown brake {name!r}; allowed: " + ", ".join(ln.name for ln in linings))


def act_on_lining(lining: BrakeLining, action, t: float, tol: float, i_g: float) -> tuple:
    """A BrakeRelease or BrakeFault on its lining at the model time t: (whether it changed
    anything, the effect as the event reports it)."""
    if isinstance(action, BrakeRelease):
        changed = lining.lift(t, tol) if action.released else lining.drop(t, tol)
        effect = ("" if changed else "no change: already " +
                  ("released" if action.released else "dropped"))
        return changed, effect
    notes = []
    if action.failed is not None or action.capacity_factor is not None:
        lining.set_capacity(action.failed, action.capacity_factor)
        notes.append(f"capacity {lining.capacity_Nm / i_g:.1f} N m from here")
    if action.delay_s is not None:
        notes.append("delay_s " + lining.set_delay(t, action.delay_s, tol))
    return True, "; ".join(notes)


def capacity_breakpoints(linings: list, working) -> list:
    """The capacity profiles' breakpoints of the working brakes' linings (bodies in
    ``working``), in time order."""
    return sorted({t for ln in linings if ln.body in working for t in ln.breakpoints()})


def action_detail(action, late: str) -> str:
    """The event detail of an action: what it sets, and how late it was applied."""
    if isinstance(action, BrakeRelease):
        text = "released (lifted)" if action.released else "dropped"
    else:
        text = ", ".join(f"{k}={getattr(action, k)!r}" for k in ("failed", "capacity_factor",
                                                                "delay_s")
                         if getattr(action, k) is not None)
    return text + (f", {late}" if late else "")
