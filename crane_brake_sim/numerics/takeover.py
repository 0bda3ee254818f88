"""Brake-failure takeover ("load float"): the drive holds the load after the brakes failed.

After a stop whose drive is off (category 0, or category 1 once power was removed), a
:class:`~crane_brake_sim.model.actions.DriveTakeover` enables the drive again
(:meth:`DriveControl.take_over <crane_brake_sim.numerics.drive.DriveControl.take_over>`): the
PI speed loop of docs/model.md section 7 with the torque limit
``drive.takeover_torque_limit_Nm``, its integrator from zero, its reference from the motor
speed ramped to zero at ``drive.decel_rpm_per_s``. Speed commands up to
``drive.creep_speed_rpm`` then move the load at creep speed.

What this module judges, from the model's state at the end of each segment (while taken over
a segment ends at least every :data:`JUDGE_STEP_S`; the simulator calls :func:`judge`):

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

from .drive import DRIVE_LOWER, DRIVE_PI, DRIVE_UPPER, RPM
from .events import STUCK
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


def holding(drive, x: np.ndarray, t: float, tol: float, brake_stuck: bool) -> bool:
    """Whether the drive holds the load at zero speed at t."""
    return driven_state(drive, x, t, tol, brake_stuck) == "drive_holding"


def cannot_hold(drive) -> bool:
    """Taken over and at its torque limit (the runaway check applies, as with the drive off)."""
    return drive.taken_over_s is not None and drive.mode in (DRIVE_UPPER, DRIVE_LOWER)


def motor_speed_rpm(drive, x: np.ndarray) -> float:
    return float(x[drive.loop.motor_w] * drive.model.i_g / RPM)


# ---------------------------------------------------------------- the simulator's hooks
#
# (BrakingSimulator calls these; they use its drive, state and outcome tracker, so that the
# takeover stays one module beside the simulator's)

def apply_now_or_later(sim, action, t_s: float):
    """``BrakingSimulator.apply(DriveTakeover(), t_s)``: at the model time it acts at once
    (ValueError with the reason where it cannot act); later, it waits for its instant (then
    one that cannot act is recorded as ignored)."""
    from ..model.actions import action_to_dict
    from ..model.telemetry import Event

    t = max(float(t_s), sim.time_s)
    late = sim.time_s - float(t_s)
    late_text = f"applied {late * 1e3:.3f} ms late" if late > 0 else ""
    if t <= sim.time_s and not sim._stop_due_by(t):
        reason = sim.drive.takeover_refusal(sim.stop_time_s is not None)
        if sim.ended_at_s is not None:
            reason = f"the model ended at t = {sim.ended_at_s:.6f} s (the load dropped)"
        if reason:
            raise ValueError(f"DriveTakeover: {reason}")
        return take_over(sim, t, late_text)
    sim._action_count += 1
    sim._pending_actions.append((t, sim._action_count, action, late_text))
    sim._pending_actions.sort(key=lambda p: (p[0], p[1]))
    return Event(t, "drive_takeover", "drive", "scheduled", {"action": action_to_dict(action)})


def act_due(sim, t: float, late_text: str) -> None:
    """A takeover that waited for its instant t (the model time)."""
    reason = sim.drive.takeover_refusal(sim.stop_time_s is not None)
    if reason:
        sim._record(t, "drive_takeover", "drive", f"ignored: {reason}"
                    + (f", {late_text}" if late_text else ""))
        return
    take_over(sim, t, late_text)


def take_over(sim, t: float, late_text: str = ""):
    """Enable the drive at the model time t (DriveControl.take_over), withdraw a runaway for
    want of braking, make the modes consistent."""
    sim._x = sim._x.copy()  # (the integrator is set: the segment that ended keeps its copy)
    ev = sim.drive.take_over(t, sim._x, late_text)
    sim.drive.next_judge_s = t + JUDGE_STEP_S
    mdl = sim.model
    drum = abs(sim._x[mdl.w_index(mdl.drum)])
    if drum > sim._limits.overspeed_rad_s:  # (no braking before: it got there on the way)
        if "runaway" in sim._outcomes.facts:
            sim._record(t, "outcome", sim.outcome, f"runaway kept: the drum at {drum:.3f} rad/s "
                        f"at the takeover, beyond safety.overspeed_factor x n_e = "
                        f"{sim._limits.overspeed_rad_s:.3f} rad/s")
    elif sim._outcomes.withdraw_no_braking_runaway():
        sim._record(t, "outcome", sim.outcome, "runaway withdrawn: the drive took over")
    sim._settle_modes(t)
    return ev


def judge(sim, t: float) -> None:
    """At a segment's end: note ``drive_holding`` while the drive holds the load, withdraw it
    when it no longer does."""
    drive = sim.drive
    if drive.taken_over_s is None:
        return
    drive.next_judge_s = t + JUDGE_STEP_S
    working = [ln.body for ln in sim._linings if not ln.released and ln.body in
               sim._brake_of_body]
    brake_stuck = any(sim._state.get(b) == STUCK for b in working)
    state = driven_state(drive, sim._x, t, time_tolerance(t), brake_stuck)
    rpm = motor_speed_rpm(drive, sim._x)
    if state == "drive_holding":
        sim._note_outcome(state, t, f"the drive holds the load at {rpm:+.4f} rpm (no brake "
                          "holding)")
    elif state:
        sim._note_outcome(state, t, f"the drive moves the load at creep speed, {rpm:+.3f} rpm "
                          "(no brake holding)")
    elif sim._outcomes.driven is not None and sim._outcomes.undriven():
        sim._record(t, "outcome", sim.outcome, f"the drive no longer holds the load at its "
                    f"set-point (motor at {rpm:+.3f} rpm)")
