"""Whether a run's outcome is final, from the samples as they are published (no ROS).

The model's outcome (:mod:`crane_brake_sim.numerics.outcomes`) says what the run is now:
``held`` goes back to undecided when a brake slips again (the rope still swinging after the
drum stuck, a brake whose torque is still rising). A test that stops at the first ``held``
may read a braking time that is not the run's. The outcome is **final** when:

* it is ``runaway`` or ``load_dropped``: the loss of the load is a lasting fact that nothing
  later overrides; or
* the mechanism has been *settled* for ``settle_s`` of simulated time: every sample held,
  every working brake stuck with a constant capacity (its torque has risen fully; a failed
  brake counts as failed), whatever the outcome's name then is (``held``, or ``overload`` /
  ``rope_slack`` met on the way).

With the drive taken over after a stop (brake-failure takeover, outcome ``drive_holding``),
*settled* is the drive holding zero speed instead: every sample's motor speed within
``HOLD_SPEED_TOLERANCE_RPM`` (numerics/takeover.py) for ``settle_s``.

Final means final unless something acts on the crane again: an applied action (a brake
lifted, a brake fault) starts the settle time again. The stick margin (1 - the largest
torque / capacity of a stuck brake over the settled window) says how close the holding
brakes came to slipping in it.
"""
from __future__ import annotations

import numpy as np

from crane_brake_sim.model.telemetry import BRAKE_FAILED, BRAKE_STUCK, PHASE_HELD
from crane_brake_sim.numerics.takeover import HOLD_SPEED_TOLERANCE_RPM

DEFAULT_SETTLE_S = 0.5
LASTING = ("runaway", "load_dropped")


class FinalityTracker:
    """Follows the published samples of one run (see the module docstring)."""

    def __init__(self, settle_s: float = DEFAULT_SETTLE_S):
        self.settle_s = float(settle_s)
        self.since_s: float | None = None       # settled since (model time)
        self.final_s: float | None = None       # settled for settle_s at (model time)
        self.peak_ratio = 0.0                   # largest torque / capacity while settled
        self._last_capacity: np.ndarray | None = None
        self.driven = False                     # settled by the drive holding (takeover)

    def restart(self) -> None:
        """Not settled (an action acted, a sample is not settled): the run has to settle
        again."""
        self.since_s = self.final_s = None
        self.peak_ratio = 0.0

    def update(self, tel, drive_holding: bool = False) -> bool:
        """Feed published samples (a Telemetry block); True if ``final_s`` was set now.
        ``drive_holding``: the outcome is ``drive_holding`` (the drive, taken over, holds the
        load): a sample is settled where the motor is at zero speed."""
        n = len(tel)
        if not n:
            return False
        was_final = self.final_s is not None
        held = np.asarray(tel.phase) == PHASE_HELD
        if not drive_holding and not self.driven and not held.any():
            # nothing held: no sample is settled (the common case before the stop and while
            # braking, every tick: the same result as the loop below, without it)
            self.restart()
            self._last_capacity = np.array(tel.brake_capacity_Nm[-1:], dtype=float)
            return False
        state = np.asarray(tel.brake_state)
        cap = np.asarray(tel.brake_capacity_Nm, dtype=float)
        torque = np.abs(np.asarray(tel.brake_torque_Nm, dtype=float))
        prev = self._last_capacity if self._last_capacity is not None else cap[:1]
        # capacity constant since the sample before (a rising torque is not settled yet)
        steady_cap = np.all(np.isclose(cap, np.vstack([prev, cap[:-1]]), rtol=1e-12,
                                       atol=1e-9), axis=1)
        stuck = state == BRAKE_STUCK
        brakes_ok = np.all(stuck | (state == BRAKE_FAILED), axis=1) & np.any(stuck, axis=1)
        settled = held & brakes_ok & steady_cap
        if drive_holding:
            settled = np.abs(np.asarray(tel.motor_speed_rpm)) <= HOLD_SPEED_TOLERANCE_RPM
        if drive_holding != self.driven:  # (held and driven settle separately)
            self.driven = drive_holding
            self.restart()
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.where(stuck & (cap > 0), torque / np.where(cap > 0, cap, 1.0), 0.0)
        times = np.asarray(tel.time_s, dtype=float)
        for k in range(n):
            if not settled[k]:
                self.restart()
                continue
            if self.since_s is None:
                self.since_s = float(times[k])
            self.peak_ratio = max(self.peak_ratio, float(ratio[k].max(initial=0.0)))
            if self.final_s is None and times[k] - self.since_s >= self.settle_s - 1e-9:
                self.final_s = float(times[k])
        self._last_capacity = cap[-1:].copy()
        return self.final_s is not None and not was_final

    def is_final(self, outcome: str) -> bool:
        return outcome in LASTING or (bool(outcome) and self.final_s is not None)

    def status(self, outcome: str) -> dict[str, object]:
        """The ``real-time`` status keys: outcome_final, outcome_final_reason, margins."""
        out: dict[str, object] = {"outcome_final": self.is_final(outcome)}
        if outcome in LASTING:
            out["outcome_final_reason"] = f"{outcome}: the loss of the load is lasting"
        elif self.final_s is not None and outcome and self.driven:
            out["outcome_final_reason"] = (
                f"settled for {self.settle_s:g} s (the drive holding the load at zero speed "
                f"since t = {self.since_s:.6f} s)")
        elif self.final_s is not None and outcome:
            out["outcome_final_reason"] = (
                f"settled for {self.settle_s:g} s (every working brake stuck at its full "
                f"capacity since t = {self.since_s:.6f} s)")
        elif self.since_s is not None:
            out["outcome_final_reason"] = (f"provisional: settled since t = "
                                           f"{self.since_s:.6f} s, final after "
                                           f"{self.settle_s:g} s")
        else:
            out["outcome_final_reason"] = "provisional: not settled"
        if self.since_s is not None:
            out["settled_since_s"] = self.since_s
            if not self.driven:  # (a margin of the holding brakes: none hold then)
                out["stick_margin"] = 1.0 - self.peak_ratio
        if self.final_s is not None:
            out["final_at_s"] = self.final_s
        return out
