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
from dataclasses import dataclass

import numpy as np

from ..model.parameters import Config, drive_settings

RPM = 2.0 * math.pi / 60.0  # rad/s per rpm

# drive modes (part of a friction/rope mode's key)
DRIVE_OFF = "off"      # no motor torque (power removed)
DRIVE_PI = "pi"        # the PI loop within its limit: the integrator is a state
DRIVE_UPPER = "limit+"  # saturated at +T_max, integrator held
DRIVE_LOWER = "limit-"  # saturated at -T_max, integrator held
DRIVE_RAMP = "ramp_down"  # category 1, brakes set: the torque ramps linearly to zero

# event functions of the drive (simulator._drive_event_rows)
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

    @classmethod
    def from_config(cls, config: Config, model) -> "DriveLoop":
        d = drive_settings(config)
        ig = model.i_g
        kp, ki = model.speed_loop_gains(d.speed_loop_bandwidth_rad_s, d.speed_loop_damping)
        return cls(kp, ki, d.torque_limit_Nm * ig, d.accel_rpm_per_s * RPM / ig,
                   d.decel_rpm_per_s * RPM / ig, d.brake_speed_rpm * RPM / ig,
                   model.w_index(model.motor), model.iint, float(model.J[model.motor]),
                   d.torque_ramp_down_s)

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
