"""The analytic steady motion before the stop: the hoist at its set speed with the brakes
open, the rope taut at the payload's weight, the drum angle linear in time; where the limit
switch is reached, and the state the exact integration starts from where the motion leaves
it (the stop, a speed command, a brake dropped while the drive runs)."""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..model.crane import CraneModel
from ..model.parameters import Config
from ..model.telemetry import PHASE_RUNNING
from . import kernels
from .rope import RopeState


class LeftSteady(NamedTuple):
    """The state where the motion leaves the steady motion."""
    x: np.ndarray       # the full state, the drive's integrator at the steady motor torque
    theta5: float       # drum angle
    hook_const: float   # hook height = N_d a + r theta5 - delta + hook_const
    rope: RopeState     # the rope, taut, in the band of its length there
    modes_key: tuple    # (elastic length, c_w): what the braking's modes depend on


class SteadyMotion:
    """The steady motion of a run from ``start_time_s`` (``mdl``: the crane model)."""

    def __init__(self, mdl: CraneModel, config: Config, start_time_s: float):
        self.x, self.motor_torque, _ = mdl.steady_state(config.rope_length_m)
        self.w0 = mdl.omega_0
        self.start_time_s = start_time_s
        self.rope_length_m = config.rope_length_m
        self.limit_time = self._limit_switch_time(mdl, config)
        #: the drum angles (from the start) at the upper and the lower limit switch
        self.limit_angles = tuple((config.rope_length_m - length) / mdl.r for length in
                                  (config.rope.upper_limit_rope_length_m,
                                   config.rope.lower_limit_rope_length_m))

    def _limit_switch_time(self, mdl: CraneModel, config: Config) -> float | None:
        """When the limit switch stops the steady motion (None: never, no motion)."""
        rope = config.rope
        v = mdl.r * self.w0  # hook speed, + up; the free length shrinks at that rate
        if v > 0:
            return self.start_time_s + max(0.0, (self.rope_length_m
                                                 - rope.upper_limit_rope_length_m) / v)
        if v < 0:
            return self.start_time_s + max(0.0, (rope.lower_limit_rope_length_m
                                                 - self.rope_length_m) / -v)
        return None

    def first_stop(self, pending_stop: tuple | None, limit_time: float | None,
                   t_end: float) -> tuple | None:
        """The stop that ends the steady motion first: the pending emergency stop (time,
        source, detail) or the limit switch (where reached by t_end, and not later than
        the stop); None for neither."""
        stop = pending_stop
        if limit_time is not None and (stop is None or limit_time <= stop[0]):
            if limit_time <= t_end:
                which = "upper" if self.w0 > 0 else "lower"
                stop = (limit_time, "limit_switch", f"{which} limit switch")
        return stop

    def stretch(self, pending_stop: tuple | None, limit_time: float | None, t_end: float,
                drive, t_act: float | None, stopped: bool) -> tuple:
        """How far the steady motion runs towards t_end and what ends it there: (t_to, what,
        stop), ``what`` "act" (the brake action due at ``t_act``), "leave" (a speed command
        leaves it: DriveControl.steady_left_at), "stop" (``stop``, first_stop's) or ""."""
        stop = self.first_stop(pending_stop, limit_time, t_end)
        t_to = t_end if stop is None or stop[0] > t_end else stop[0]
        t_leave = drive.steady_left_at(t_to, None if stop is None else stop[0], stopped)
        if t_leave is not None:
            t_to, stop = t_leave, None
        # a brake action before the stop (at the stop's instant the stop goes first) or at
        # a speed command's instant (the action first)
        if t_act is not None and t_act <= t_to and (stop is None or stop[0] > t_end
                                                    or t_act < stop[0]):
            return t_act, "act", None
        if t_leave is not None:
            return t_to, "leave", None
        if stop is not None and stop[0] <= t_end:
            return t_to, "stop", stop
        return t_to, "", None

    def theta5(self, t):
        """The drum angle at t (a float or an array of times)."""
        return self.w0 * (t - self.start_time_s)

    def position(self, mdl: CraneModel, t: float) -> dict:
        """Rope length and payload height at t (the stop event's data)."""
        theta5 = self.theta5(t)
        return {"rope_length_m": self.rope_length_m - mdl.r * theta5,
                "hook_position_m": mdl.r * theta5}

    def telemetry(self, mdl: CraneModel, assembly, times: np.ndarray, work: np.ndarray) -> tuple:
        """The raw block of the samples at ``times`` (telemetry.TelemetryAssembly)."""
        theta5 = self.theta5(times)
        T = np.full(times.size, mdl.m_Q * mdl.g)
        none, no_rows = np.zeros(0), np.zeros((0, times.size))  # (the drum turns)
        resist = np.empty(times.size)
        kernels.resistance_into(resist, 0, False, float(np.sign(self.w0)), mdl.eta, mdl.r, T,
                                no_rows, 0, no_rows, 0, none, none)
        return assembly.constant_state_block(mdl, times, self.x, theta5, mdl.r * theta5, T,
                                             resist, work, PHASE_RUNNING)

    def leave(self, mdl: CraneModel, t: float, rope_length_tolerance: float) -> LeftSteady:
        """The state at t from which the modal solution goes on, the drive's PI loop in
        equilibrium (its integrator at the steady motor torque). Sets the crane model's
        rope damping c_w for the rope length there (the paper's reading; docs/model.md,
        section 8: the same 2 m stop brakes the same whether the hook was hoisted from
        2 m or from 10 m)."""
        theta5 = self.theta5(t)
        free_length = self.rope_length_m - mdl.r * theta5
        x, motor, _ = mdl.steady_state(free_length)
        x[mdl.iint] = motor
        mdl.set_rope_damping_for(free_length)  # (no braking-phase system exists yet)
        hook_const = mdl.r * theta5 - (mdl.N_d @ x[mdl.ia] + mdl.r * theta5 - x[mdl.idelta])
        # (c_w and the band lengths are new: the rope's rows too)
        rope = RopeState(mdl.elastic_length(free_length), theta5, rope_length_tolerance, mdl.r)
        return LeftSteady(x, theta5, hook_const, rope,
                          (float(mdl.elastic_length(free_length)), float(mdl.c_w)))


def position_data(mdl: CraneModel, x: np.ndarray, theta5: float, hook_const: float,
                  rope_length_m: float) -> dict:
    """Rope length and payload height of the integrated motion's state x, drum angle theta5
    (exact; the braking distances): hook height = N_d a + r theta5 - delta + hook_const."""
    hook = mdl.N_d @ x[mdl.ia] + mdl.r * theta5 - x[mdl.idelta] + hook_const
    return {"rope_length_m": rope_length_m - mdl.r * theta5, "hook_position_m": float(hook)}
