"""The hoist drive: a PI speed loop on the motor speed with a torque limit (not in the paper).

    T_m = Kp (w_ref - w_m) + I,    I' = Ki (w_ref - w_m),    |T_m| <= T_max

on the drum axis (w_m: J2's speed; I: the integral part, state ``CraneModel.iint``). The loop
is linear, so with it the crane stays a linear system between events: the integrator is one
more state of the modal system and the reference, linear in time between its breakpoints, is
part of the polynomial forcing b0 + b1 tau. The torque limit switches the system like a
brake's stick/slip does: where the PI output reaches +-T_max the drive saturates (T_m =
+-T_max, a constant forcing; the integrator holds: anti-windup), and it leaves saturation
where the output it would have, Kp (w_ref - w_m) + I with I held, comes back within the
limit. Both instants are event functions located exactly (simulator.py).

Gains: Kp = 2 zeta w J, Ki = w^2 J put the poles of the rigid mechanism (all inertias and the
payload on the drum axis, J) at ``drive.speed_loop_bandwidth_rad_s`` with damping
``drive.speed_loop_damping``; the elastic model keeps its own vibration on top.

The speed reference is a set-point ramp: a command moves it at ``drive.accel_rpm_per_s`` while
its magnitude rises and at ``drive.decel_rpm_per_s`` while it falls (through zero: down to
zero, then up), as a drive's ramp generator does; :class:`SpeedReference`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from ..model.parameters import Config, drive_settings
from ..model.telemetry import Event
from .tolerances import time_tolerance

RPM = 2.0 * math.pi / 60.0  # rad/s per rpm

# drive modes (part of a friction/rope mode's key)
DRIVE_OFF = "off"      # no motor torque (power removed)
DRIVE_PI = "pi"        # the PI loop within its limit: the integrator is a state
DRIVE_UPPER = "limit+"  # saturated at +T_max, integrator held
DRIVE_LOWER = "limit-"  # saturated at -T_max, integrator held
DRIVE_RAMP = "ramp_down"  # category 1, brakes set: the torque ramps linearly to zero

# event functions of the drive (DriveControl.event_rows)
EV_SATURATE = "drive_saturates"      # PI output reaches +-T_max (body: the sign)
EV_UNSATURATE = "drive_unsaturates"  # saturated output returns within the limit (body: sign)
EV_BRAKE_SPEED = "brake_speed"       # category 1: |w_m| down to drive.brake_speed_rpm
EV_LIMIT_UPPER = "limit_upper"       # rope shortened to the upper limit switch
EV_LIMIT_LOWER = "limit_lower"       # rope paid out to the lower limit switch
DRIVE_EVENT_KINDS = (EV_SATURATE, EV_UNSATURATE, EV_BRAKE_SPEED, EV_LIMIT_UPPER, EV_LIMIT_LOWER)


@dataclass(frozen=True)
class DriveLoop:
    """Gains, limit and ramps on the drum axis (N m, rad/s, rad/s^2)."""

    kp: float
    ki: float
    torque_limit: float
    accel: float
    decel: float
    brake_speed: float
    motor_w: int   # state index of J2's speed
    integrator: int
    motor_inertia: float
    ramp_down_s: float
    takeover_torque_limit: float = 0.0  # brake-failure takeover (take_over), drum axis
    creep_speed_rpm: float = 0.0        # the largest |command| while taken over, motor rpm

    @classmethod
    def from_config(cls, config: Config, model) -> "DriveLoop":
        d = drive_settings(config)
        ig = model.i_g
        kp, ki = model.speed_loop_gains(d.speed_loop_bandwidth_rad_s, d.speed_loop_damping)
        return cls(kp, ki, d.torque_limit_Nm * ig, d.accel_rpm_per_s * RPM / ig,
                   d.decel_rpm_per_s * RPM / ig, d.brake_speed_rpm * RPM / ig,
                   model.w_index(model.motor), model.iint, float(model.J[model.motor]),
                   d.torque_ramp_down_s, d.takeover_torque_limit_Nm * ig, d.creep_speed_rpm)

    def add_loop_rows(self, A: np.ndarray) -> None:
        """The PI loop's state feedback into A (full state): -Kp w_m + I on J2, I' = -Ki w_m."""
        m, i = self.motor_w, self.integrator
        A[m, m] -= self.kp / self.motor_inertia
        A[m, i] += 1.0 / self.motor_inertia
        A[i, m] -= self.ki

    def add_forcing(self, mode: str, w_ref: float, slope: float, b0: np.ndarray,
                    b1: np.ndarray) -> None:
        """The reference's part (PI) or the limit torque (saturated), full state."""
        m, i, J = self.motor_w, self.integrator, self.motor_inertia
        if mode == DRIVE_PI:
            b0[m] += self.kp * w_ref / J
            b1[m] += self.kp * slope / J
            b0[i] += self.ki * w_ref
            b1[i] += self.ki * slope
        elif mode in (DRIVE_UPPER, DRIVE_LOWER):
            b0[m] += saturation_sign(mode) * self.torque_limit / J

    def add_torque(self, torque: float, slope: float, b0: np.ndarray, b1: np.ndarray) -> None:
        """A motor torque torque + slope tau (the ramp-down), full state."""
        b0[self.motor_w] += torque / self.motor_inertia
        b1[self.motor_w] += slope / self.motor_inertia

    def output(self, w_ref: float, x: np.ndarray) -> float:
        """The PI output Kp (w_ref - w_m) + I at state x (unsaturated)."""
        return self.kp * (w_ref - x[self.motor_w]) + x[self.integrator]

    def torque(self, mode: str, w_ref: float, x: np.ndarray) -> float:
        """The motor torque the drive applies in ``mode`` (drum axis)."""
        if mode == DRIVE_PI:
            return self.output(w_ref, x)
        if mode == DRIVE_OFF:
            return 0.0
        return saturation_sign(mode) * self.torque_limit


def saturation_sign(mode: str) -> int:
    return {DRIVE_UPPER: 1, DRIVE_LOWER: -1}.get(mode, 0)


def saturated_mode(sign: float) -> str:
    return DRIVE_UPPER if sign > 0 else DRIVE_LOWER


class SpeedReference:
    """The drive's speed reference w_ref(t) (drum axis, rad/s): linear pieces that start at
    ``pieces[k] = (t_k, w_k, slope_k)``; the last one is constant."""

    def __init__(self, t: float, w: float):
        self.pieces: list[tuple[float, float, float]] = [(t, w, 0.0)]

    @property
    def target(self) -> float:
        return self.pieces[-1][1]

    def at(self, t: float, tol: float = 0.0) -> tuple[float, float]:
        """(w_ref, slope) of the piece that holds at t (a boundary within ``tol`` of t counts
        as passed: a segment starting there uses the new piece)."""
        t0, w0, slope = self.pieces[0]
        for piece in self.pieces:
            if piece[0] <= t + tol:
                t0, w0, slope = piece
        return w0 + slope * (t - t0), slope

    def ramp_to(self, t: float, target: float, accel: float, decel: float) -> None:
        """From its value at t, ramp to ``target``: at ``decel`` while |w_ref| falls, at
        ``accel`` while it rises, through zero in two pieces."""
        w, _ = self.at(t)
        self.pieces = []
        t_k = t
        if w != 0.0 and (target == 0.0 or np.sign(target) != np.sign(w)):
            self.pieces.append((t_k, w, -np.sign(w) * decel))  # down to zero
            t_k, w = t_k + abs(w) / decel, 0.0
        if target != w:
            rate = accel if abs(target) > abs(w) else decel
            self.pieces.append((t_k, w, np.sign(target - w) * rate))
            t_k += abs(target - w) / rate
        self.pieces.append((t_k, target, 0.0))

    def boundaries_after(self, t: float) -> list[float]:
        return [p[0] for p in self.pieces if p[0] > t]

    def reaches_target_at(self, t: float, tol: float) -> bool:
        """True if the last (constant) piece starts at t, after a ramp."""
        return len(self.pieces) > 1 and abs(self.pieces[-1][0] - t) <= tol


class DriveControl:
    """The drive's state machine over a run: the PI loop's mode (within its limit,
    saturated, ramping down, off), the speed reference and the commands waiting for their
    instant, and what the stop category does (IEC 60204-1): 0 removes power at once and
    drops the brakes, 1 decelerates, drops the brakes at the brake speed and removes power
    once they are set (after a torque ramp-down), 2 decelerates and keeps the power.

    The model's state x (and drum angle theta5) comes with each call that needs it; events
    are recorded with ``record(t, kind, subject, detail)`` (the simulator's, which returns
    the Event). ``model``: the crane (its i_g, drum speed conversion, motor and drum,
    which brake faults do not change); ``limit_angles``: the drum angles (from the run's
    start) of the upper and lower limit switch."""

    def __init__(self, loop: DriveLoop, stop_category: int, start_time_s: float, w0: float,
                 model, limit_angles: tuple[float, float], record):
        self.loop = loop
        self.stop_category = stop_category
        self.mode = DRIVE_PI  # the steady motion is the PI loop in equilibrium
        self.reference = SpeedReference(start_time_s, w0)
        self.start_time_s = start_time_s
        self.pending_commands: list = []  # [(t, rpm, how late)], in time order
        self.brake_drop_s: float | None = None  # the brakes' capacity profile starts here
        self.power_off_s: float | None = None   # category 1: power removal, scheduled
        self.brake_speed_sign = 0  # category 1: direction of the motor speed watched (0: none)
        self.reference_reached_s: float | None = None
        self.ramp = (0.0, 0.0, 0.0)  # category 1 torque ramp-down: (start, torque, slope)
        self.model = model
        self.limit_angles = limit_angles
        self.record = record
        self.taken_over_s: float | None = None  # brake-failure takeover (take_over)
        self.next_judge_s: float | None = None  # taken over: a segment ends here (takeover.py)

    # ---------------------------------------------------------------- torque and forcing

    def motor_torque(self, t: float, x: np.ndarray) -> float:
        """The motor torque at t (drum axis) on the integrated motion."""
        if self.mode == DRIVE_RAMP:
            return self.ramp_torque(t)
        return self.loop.torque(self.mode, self.reference.at(t)[0], x)

    def ramp_torque(self, t: float) -> float:
        t_start, torque, slope = self.ramp
        return torque + slope * (t - t_start)

    def add_forcing(self, t0: float, b0: np.ndarray, b1: np.ndarray,
                    tol: float | None = None) -> None:
        """The drive's part of the forcing b0 + b1 tau of a segment from t0 (full state;
        ``tol``: time_tolerance(t0), where the caller has it)."""
        w_ref, ref_slope = self.reference.at(t0, time_tolerance(t0) if tol is None else tol)
        if self.mode == DRIVE_RAMP:
            self.loop.add_torque(self.ramp_torque(t0), self.ramp[2], b0, b1)
        else:
            self.loop.add_forcing(self.mode, w_ref, ref_slope, b0, b1)

    # ---------------------------------------------------------------- speed commands

    def changes_reference(self, rpm: float) -> bool:
        return self.model.drum_speed(rpm) != self.reference.target

    def schedule(self, t: float, rpm: float, late: float) -> Event:
        """A command for a later instant."""
        self.pending_commands.append((t, rpm, late))
        self.pending_commands.sort(key=lambda c: c[0])  # stable: equal times keep their order
        return Event(t, "speed_command", "drive", f"{rpm:g} rpm: scheduled")

    def command_now(self, t: float, rpm: float, late: float, stopped: bool) -> Event:
        """A speed command at the model time t: the reference ramps to it, or it is ignored
        after a stop (a stop ends the run's motion until a reset)."""
        late_text = f", applied {late * 1e3:.3f} ms late" if late > 0 else ""
        creep = self.creep_refusal(rpm)
        if creep:
            return self.record(t, "speed_command", "drive", f"ignored: {creep}{late_text}")
        if stopped and self.taken_over_s is None:
            return self.record(t, "speed_command", "drive", f"ignored: {rpm:g} rpm after the "
                               f"category {self.stop_category} stop{late_text}")
        if not self.changes_reference(rpm):
            return self.record(t, "speed_command", "drive", f"{rpm:g} rpm: unchanged{late_text}")
        loop = self.loop
        self.reference.ramp_to(t, self.model.drum_speed(rpm), loop.accel, loop.decel)
        return self.record(t, "speed_command", "drive", f"{rpm:g} rpm, reached at "
                           f"{self.reference.pieces[-1][0]:.6f} s{late_text}")

    def steady_left_at(self, t_to: float, stop_s: float | None, stopped: bool) -> float | None:
        """The first command in (model time, t_to] that changes the reference and comes
        before the stop at ``stop_s`` (the analytic steady path ends there); the commands
        before it that change nothing are recorded."""
        while self.pending_commands:
            t, rpm, late = self.pending_commands[0]
            if t > t_to or (stop_s is not None and t >= stop_s):
                return None
            if self.changes_reference(rpm):
                return t
            self.pending_commands.pop(0)
            self.command_now(t, rpm, late, stopped)
        return None

    # ---------------------------------------------------------------- brake-failure takeover

    def takeover_refusal(self, stopped: bool) -> str:
        """Why the drive cannot take over now ("" if it can): it must be off after a stop."""
        if self.taken_over_s is not None:
            return f"repeat: the drive took over at t = {self.taken_over_s:.6f} s already"
        if not stopped:
            return "the drive is on (running): a takeover acts after a stop"
        if self.mode != DRIVE_OFF:
            return (f"the drive is on (category {self.stop_category} stop, power not removed): "
                    "it holds the load already")
        return ""

    def creep_refusal(self, rpm: float) -> str:
        """Why a speed command cannot act while taken over ("" if it can, or not taken over)."""
        limit = self.loop.creep_speed_rpm
        if self.taken_over_s is not None and abs(rpm) > limit:
            return (f"{rpm:g} rpm is beyond the takeover's creep speed "
                    f"(drive.creep_speed_rpm = {limit:g})")
        return ""

    def take_over(self, t: float, x: np.ndarray, late_text: str = "") -> Event:
        """Enable the drive again at t (power off after a stop, brakes failed or lifted): the
        PI loop with the takeover torque limit, its integrator from zero (the drive does not
        know the load), the reference from the motor speed (as a drive's flying restart does)
        ramped to zero at ``drive.decel_rpm_per_s``. Changes x's integrator in place."""
        loop = self.loop = replace(self.loop, torque_limit=self.loop.takeover_torque_limit)
        x[loop.integrator] = 0.0
        self.reference = SpeedReference(t, float(x[loop.motor_w]))
        self.reference.ramp_to(t, 0.0, loop.accel, loop.decel)
        self.reference_reached_s = None
        self.power_off_s = None
        self.mode = DRIVE_PI
        self.taken_over_s = t
        ig = self.model.i_g
        return self.record(t, "drive_takeover", "drive",
                           f"drive enabled at {x[loop.motor_w] * ig / RPM:.3f} rpm: holding 0 rpm "
                           f"by {self.reference.pieces[-1][0]:.6f} s, torque limit "
                           f"{loop.torque_limit / ig:g} N m" + (f", {late_text}" if late_text
                                                                else ""))

    # ---------------------------------------------------------------- the stop

    def stop(self, t: float, x: np.ndarray) -> bool:
        """The stop at t (its category's); True where the brakes drop now."""
        if self.stop_category == 0:  # the paper: power off, brakes drop at once
            self.mode = DRIVE_OFF
            return True
        loop = self.loop
        self.pending_commands = [c for c in self.pending_commands if c[0] <= t]
        self.reference.ramp_to(t, 0.0, loop.accel, loop.decel)
        self.record(t, "controlled_stop", "drive", f"category {self.stop_category}: "
                    f"decelerating to 0 rpm by {self.reference.pieces[-1][0]:.6f} s")
        if self.stop_category == 1:
            motor = x[self.model.w_index(self.model.motor)]
            if abs(motor) <= loop.brake_speed:
                return True
            self.brake_speed_sign = 1 if motor > 0 else -1
        return False

    def brakes_dropped(self, t: float, x: np.ndarray, brakes) -> None:
        """The brake actuators were switched off at t (``brakes``: the crane's). In a
        category 1 stop the drive keeps its torque until the brakes are set, t_bs + t_ba of
        the slowest configured brake later (the drive does not know whether a brake works:
        it removes power after its brake-closing time)."""
        self.brake_drop_s = t
        self.brake_speed_sign = 0
        if self.stop_category == 1:
            mdl = self.model
            speed = x[mdl.w_index(mdl.motor)] * mdl.i_g / RPM
            self.power_off_s = t + max(bk.delay_s + bk.ramp_s for bk in brakes)
            self.record(t, "brakes_dropped", "drive", f"motor speed {speed:.3f} rpm; power "
                        f"removed at {self.power_off_s:.6f} s")

    def cut_power(self, t: float, x: np.ndarray) -> None:
        """Category 1, the brakes set: ramp the torque down (drive.torque_ramp_down_s), then
        remove power."""
        loop = self.loop
        if self.mode != DRIVE_RAMP and loop.ramp_down_s > 0.0:
            torque = loop.torque(self.mode, self.reference.at(t)[0], x)
            self.ramp = (t, torque, -torque / loop.ramp_down_s)
            self.mode = DRIVE_RAMP
            self.power_off_s = t + loop.ramp_down_s
            self.record(t, "torque_ramp_down", "drive", f"from {torque / self.model.i_g:.1f} "
                        f"N m to 0 by {self.power_off_s:.6f} s")
            return
        self.power_off_s = None
        self.mode = DRIVE_OFF
        self.record(t, "power_off", "drive", "brakes set: motor torque removed")

    # ---------------------------------------------------------------- the torque limit

    def settle(self, t: float, x: np.ndarray) -> None:
        """Make the mode consistent with the state at t: the PI output beyond the limit
        saturates, a saturated loop whose output is back within it leaves."""
        loop, mode = self.loop, self.mode
        if mode in (DRIVE_OFF, DRIVE_RAMP):
            return
        u = loop.output(self.reference.at(t, time_tolerance(t))[0], x)
        if mode == DRIVE_PI and abs(u) > loop.torque_limit:
            self.saturate(t, 1 if u > 0 else -1)
        elif mode != DRIVE_PI and saturation_sign(mode) * u < loop.torque_limit:
            self.unsaturate(t)

    def saturate(self, t: float, sign: int) -> None:
        self.mode = saturated_mode(sign)
        limit = sign * self.loop.torque_limit / self.model.i_g
        self.record(t, "torque_limit", "drive", f"motor torque at {limit:+.1f} N m; integrator held")

    def unsaturate(self, t: float) -> None:
        self.mode = DRIVE_PI
        self.record(t, "torque_limit_end", "drive", "speed loop within its torque limit")

    # ---------------------------------------------------------------- event functions

    def key(self, stopped: bool, drum_free: bool, theta5: float) -> tuple:
        """The drive's part of a mode key: its mode and the event functions it watches."""
        watch_upper = watch_lower = False
        if not stopped and drum_free:
            # (at a limit: watched, it fires if the motion goes on beyond it)
            watch_upper, watch_lower = (theta5 <= self.limit_angles[0],
                                        theta5 >= self.limit_angles[1])
        return (self.mode, self.brake_speed_sign, watch_upper, watch_lower)

    def event_rows(self, drive_key: tuple) -> list:
        """The drive's event functions of a mode whose drive key is ``drive_key``: (kind,
        body, level-0 row, level-1 row), full state; their constant and time parts:
        :meth:`event_polynomial`."""
        mdl, loop = self.model, self.loop
        mode, brake_sign, watch_upper, watch_lower = drive_key
        rows = []
        unit = np.eye(mdl.size)
        motor = unit[loop.motor_w]
        if mode == DRIVE_PI:  # +-(Kp (w_ref - w_m) + I) - T_max
            for sign in (1, -1):
                rows.append((EV_SATURATE, sign, sign * (unit[loop.integrator] - loop.kp * motor),
                             None))
        elif mode not in (DRIVE_OFF, DRIVE_RAMP):  # T_max - s (Kp (w_ref - w_m) + I_held)
            sign = saturation_sign(mode)
            rows.append((EV_UNSATURATE, sign, sign * loop.kp * motor, None))
        if brake_sign:  # w_brake - s w_m: the speed falls to the brake-drop speed
            rows.append((EV_BRAKE_SPEED, brake_sign, -brake_sign * motor, None))
        drum = unit[mdl.w_index(mdl.drum)]  # integrated: the drum angle since the segment start
        zero = np.zeros(mdl.size)
        if watch_upper:
            rows.append((EV_LIMIT_UPPER, -1, zero, drum))
        if watch_lower:
            rows.append((EV_LIMIT_LOWER, -1, zero, -drum))
        return rows

    def event_polynomial(self, f, t0: float, x: np.ndarray, theta5: float) -> tuple:
        """(p0, p1, p2) of drive event function ``f`` on the segment from t0 (state x,
        drum angle theta5 there)."""
        loop = self.loop
        w_ref, slope = self.reference.at(t0, time_tolerance(t0))
        if f.kind == EV_SATURATE:
            return (f.body * loop.kp * w_ref - loop.torque_limit, f.body * loop.kp * slope, 0.0)
        if f.kind == EV_UNSATURATE:
            held = x[loop.integrator]
            return (loop.torque_limit - f.body * (loop.kp * w_ref + held),
                    -f.body * loop.kp * slope, 0.0)
        if f.kind == EV_BRAKE_SPEED:
            return (loop.brake_speed, 0.0, 0.0)
        if f.kind == EV_LIMIT_UPPER:
            return (-(self.limit_angles[0] - theta5), 0.0, 0.0)
        return (self.limit_angles[1] - theta5, 0.0, 0.0)

    # ---------------------------------------------------------------- its instants

    def times(self, pending_stop_s: float | None) -> list:
        """The instants the drive acts at (a stop, a command, power removal, a ramp end)."""
        times = [c[0] for c in self.pending_commands]
        if self.next_judge_s is not None:
            times.append(self.next_judge_s)
        if pending_stop_s is not None:
            times.append(pending_stop_s)
        if self.power_off_s is not None:
            times.append(self.power_off_s)
        return times + self.reference.boundaries_after(self.start_time_s)

    def act_due(self, t: float, tol: float, x: np.ndarray, stopped: bool) -> bool:
        """Power removal and the speed commands due at the model time t (within tol), the
        reference reaching its target; True if anything acted or a reference breakpoint is
        at t (the modes are to be made consistent then)."""
        acted = False
        if self.power_off_s is not None and self.power_off_s <= t + tol:
            self.cut_power(t, x)
            acted = True
        while self.pending_commands and self.pending_commands[0][0] <= t + tol:
            _, rpm, late = self.pending_commands.pop(0)
            self.command_now(t, rpm, late, stopped)
            acted = True
        if self.reference.reaches_target_at(t, tol) and t != self.reference_reached_s:
            self.reference_reached_s = t  # (recorded once: the next segment starts here too)
            rpm = self.reference.target * self.model.i_g / RPM
            self.record(t, "speed_reference", "drive", f"at {rpm:g} rpm")
            acted = True
        return acted or any(abs(b - t) <= tol for b in self.reference.boundaries_after(t - 2 * tol))
