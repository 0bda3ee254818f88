"""Brake-failure takeover ("load float"): the drive holds the load after the brakes failed.

After a stop whose drive is off (category 0, or category 1 once power was removed), a
:class:`~crane_brake_sim.model.actions.DriveTakeover` enables the drive again
(:meth:`DriveControl.take_over <crane_brake_sim.numerics.drive.DriveControl.take_over>`): the
PI speed loop of docs/model.md section 7 with the torque limit
``drive.takeover_torque_limit_Nm``, its integrator from zero, its reference from the motor
speed ramped to zero at ``drive.decel_rpm_per_s``. Speed commands up to
``drive.creep_speed_rpm`` then move the load at creep speed.

What this module judges, from the model's state at the end of each segment (while taken over
a segment ends at least every :data:`JUDGE_STEP_S`; the simulator calls :meth:`Takeover.judge`):

* the drive *holds* the load (outcome ``drive_holding``): it has taken over, its loop is within
  its torque limit, the reference is at zero and reached, the motor turns slower than
  :data:`HOLD_SPEED_TOLERANCE_RPM`, and no working brake is stuck (a stuck brake makes the
  mechanism ``held``);
* it *creeps* the load (``drive_creeping``): the same with a creep set-point (not zero)
  reached and the motor within :data:`HOLD_SPEED_TOLERANCE_RPM` of it;
* a takeover withdraws a ``runaway`` noted for want of braking (outcomes.py) unless the drum
  is beyond the overspeed limit then (it passed it on the way: the runaway stays);
* it *cannot hold*: taken over and saturated at its torque limit (the load torque at the motor
  is beyond it); with the drum accelerating downwards the simulator notes ``runaway``.
"""
from __future__ import annotations

import numpy as np

from ..model.actions import action_to_dict
from ..model.telemetry import Event
from .drive import DRIVE_LOWER, DRIVE_PI, DRIVE_UPPER, RPM
from .events import STUCK
from .outcomes import NO_BRAKING_RUNAWAY
from .tolerances import time_tolerance

#: |motor speed| below which the drive counts as at zero speed, motor rpm (the PI loop's
#: residual after its ramp settles is far below this; a creeping load is far above it)
HOLD_SPEED_TOLERANCE_RPM = 1.0
#: while taken over, a segment ends at least this often (s) so that drive_holding is judged
#: within this of its instant (a segment boundary keeps the exact solution)
JUDGE_STEP_S = 0.01


def driven_state(drive, x: np.ndarray, t: float, tol: float, brake_stuck: bool) -> str:
    """``drive_holding``, ``drive_creeping`` or "" at t (see the module docstring)."""
    if drive.taken_over_s is None or drive.mode != DRIVE_PI or brake_stuck:
        return ""
    ref = drive.reference
    if ref.pieces[-1][0] > t + tol:
        return ""   # (still ramping)
    error_rpm = abs(x[drive.loop.motor_w] - ref.target) * drive.model.i_g / RPM
    if error_rpm > HOLD_SPEED_TOLERANCE_RPM:
        return ""
    return "drive_holding" if ref.target == 0.0 else "drive_creeping"


def cannot_hold(drive) -> bool:
    """Taken over and at its torque limit (the runaway check applies, as with the drive off)."""
    return drive.taken_over_s is not None and drive.mode in (DRIVE_UPPER, DRIVE_LOWER)


def motor_speed_rpm(drive, x: np.ndarray) -> float:
    return float(x[drive.loop.motor_w] * drive.model.i_g / RPM)


# ---------------------------------------------------------------- the simulator's part

class Takeover:
    """The takeover's part of one run, beside the simulator (which calls it at an action,
    at its instant and at each segment's end): the run's ``drive`` (DriveControl),
    ``brakes`` (Brakes), ``outcomes`` (OutcomeTracker), ``limits`` (SafetyLimits) and
    ``record`` (the simulator's event recorder) and ``note`` (its outcome noting: recorded
    where the outcome changes). The model's state crosses as arguments:
    ``x`` (full state), ``state`` (friction states by body)."""

    def __init__(self, drive, brakes, outcomes, limits, record, note):
        self.drive, self.brakes, self.outcomes = drive, brakes, outcomes
        self.limits, self.record, self.note = limits, record, note

    def check_now(self, stopped: bool, ended_at_s: float | None) -> None:
        """ValueError with the reason where a takeover cannot act at the model time."""
        reason = self.drive.takeover_refusal(stopped)
        if ended_at_s is not None:
            reason = f"the model ended at t = {ended_at_s:.6f} s (the load dropped)"
        if reason:
            raise ValueError(f"DriveTakeover: {reason}")

    def schedule(self, action, t: float, late_text: str) -> Event:
        """A takeover later than the model time waits for its instant t among the brake
        actions (ties in the order applied); then one that cannot act is recorded ignored."""
        self.brakes.schedule(t, action, late_text)
        return Event(t, "drive_takeover", "drive", "scheduled", {"action": action_to_dict(action)})

    def acts_when_due(self, t: float, late_text: str, stopped: bool) -> bool:
        """Whether a takeover that waited for its instant t acts (else recorded ignored)."""
        reason = self.drive.takeover_refusal(stopped)
        if reason:
            self.record(t, "drive_takeover", "drive", f"ignored: {reason}"
                        + (f", {late_text}" if late_text else ""))
        return not reason

    def ignored_after_end(self, t: float) -> None:
        """A takeover due after the model ended (the load dropped): recorded, nothing acts."""
        self.record(t, "drive_takeover", "drive", "ignored: the model had ended")

    def take_over(self, t: float, x: np.ndarray, late_text: str = "") -> tuple:
        """Enable the drive at the model time t (DriveControl.take_over) and withdraw a
        runaway for want of braking: (the state from t, a copy of x with the integrator set:
        the segment that ended keeps its own; the event). The simulator then makes its
        modes consistent."""
        drive = self.drive
        x = x.copy()
        ev = drive.take_over(t, x, late_text)
        drive.next_judge_s = t + JUDGE_STEP_S
        mdl = drive.model
        drum = abs(x[mdl.w_index(mdl.drum)])
        overspeed = self.limits.overspeed_rad_s
        if drum > overspeed:  # (no braking before: it got there on the way)
            if "runaway" in self.outcomes.facts:
                self.record(t, "outcome", self.outcomes.outcome, f"runaway kept: the drum at "
                            f"{drum:.3f} rad/s at the takeover, beyond safety.overspeed_factor "
                            f"x n_e = {overspeed:.3f} rad/s")
        elif self.outcomes.withdraw_no_braking_runaway():
            self.record(t, "outcome", self.outcomes.outcome,
                        "runaway withdrawn: the drive took over")
        return x, ev

    def cannot_hold(self) -> bool:
        """Taken over and at its torque limit: the runaway check applies (module doc)."""
        return cannot_hold(self.drive)

    def runaway_detail(self) -> str:
        """The detail of a runaway for want of braking (with the drive off or at its limit)."""
        return NO_BRAKING_RUNAWAY + (", the drive at its takeover torque limit"
                                     if self.drive.taken_over_s is not None else "")

    def judge(self, t: float, x: np.ndarray, state: dict) -> None:
        """At a segment's end: note ``drive_holding`` (``drive_creeping``) while the drive
        holds (creeps) the load, withdraw it when it no longer does."""
        drive, outcomes = self.drive, self.outcomes
        if drive.taken_over_s is None:
            return
        drive.next_judge_s = t + JUDGE_STEP_S
        brakes = self.brakes
        working = [ln.body for ln in brakes.linings if not ln.released and ln.body in
                   brakes.brake_of_body]
        brake_stuck = any(state.get(b) == STUCK for b in working)
        driven = driven_state(drive, x, t, time_tolerance(t), brake_stuck)
        rpm = motor_speed_rpm(drive, x)
        if driven == "drive_holding":
            self.note(driven, t, f"the drive holds the load at {rpm:+.4f} rpm (no brake "
                       "holding)")
        elif driven:
            self.note(driven, t, f"the drive moves the load at creep speed, {rpm:+.3f} rpm "
                       "(no brake holding)")
        elif outcomes.driven is not None and outcomes.undriven():
            self.record(t, "outcome", outcomes.outcome, f"the drive no longer holds the load "
                        f"at its set-point (motor at {rpm:+.3f} rpm)")
