"""The crane's mechanics as matrices: girders + trolley, drivetrain, rope and payload.

Force form of the equations of motion (docs/model.md, section 4), all rotations referred to
the rope-drum axis, positive = hoisting:

    M_gt a'' + c_g N_v1 a' + N_v1 a = - m_T g N_T - T N_d                 (girders, trolley)
    J_i w_i' = k_{i-1} q_{i-1} - k_i q_i + c_s k_{i-1}(w_{i-1} - w_i)
               - c_s k_i (w_i - w_{i+1}) + M_b,i + M_motor,i - [i = J5] (r T + M_f)
    m_Q v_Q' = T - m_Q g                                                   (payload)
    T = k_w eps + c_w eps',  eps = delta / (l + 2 l_d), while taut (delta > 0, T > 0)

with shaft twists q_i = theta_i - theta_{i+1} and the rope elongation
delta = N_d a + r theta_5 - Z_Q + const (r = R_d / m_s): the rope is a spring of
effective length L_e = l + 2 l_d (drum-groove creep zone l_d = R_d / (2 mu m_s)).

State vector (full; a mode removes the speeds of stuck bodies and, while the rope is
slack, delta and v_Q):

    x = [a (n), q (m-1), delta, a' (n), w (m), v_Q, I]    length 2n + 2m + 2

I is the drive's integrator: the integral part of the PI speed loop's motor torque (drum
axis, N m). :meth:`CraneModel.system` gives it no dynamics (I' = 0); the simulator adds the
speed loop's rows where the drive controls the motor and leaves I out of the modes otherwise.

where m is the number of rotating bodies kept (J2..J5, plus J1 / J6 where a brake acts
on them: the paper's rule deletes brake-less end bodies).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

from .parameters import Config


def mode_shapes(y_m: float, n: int, span_m: float) -> np.ndarray:
    """N(y) = [sin(pi y/L), ..., sin(n pi y/L)], shape (n,)."""
    k = np.arange(1, n + 1)
    return np.sin(k * np.pi * y_m / span_m)


@dataclass(frozen=True)
class BrakeModel:
    """One brake, drum-referred."""

    name: str
    body: int            # index into CraneModel.body_names
    capacity_Nm: float   # M_blim on the drum axis after failure / weakening
    delay_s: float       # t_bs
    ramp_s: float        # t_ba
    failed: bool

    def capacity(self, t_after_stop: float) -> float:
        """Braking capacity M_bs(t) on the drum axis; t measured from the stop."""
        if self.failed or t_after_stop < self.delay_s:
            return 0.0
        if self.ramp_s <= 0.0 or t_after_stop >= self.delay_s + self.ramp_s:
            return self.capacity_Nm
        return self.capacity_Nm * (t_after_stop - self.delay_s) / self.ramp_s

    def capacity_slope(self, t_after_stop: float) -> float:
        """dM_bs/dt on the open interval containing t (breakpoints are segment ends)."""
        if self.failed or self.ramp_s <= 0.0:
            return 0.0
        if self.delay_s <= t_after_stop < self.delay_s + self.ramp_s:
            return self.capacity_Nm / self.ramp_s
        return 0.0

    def breakpoints(self) -> tuple[float, ...]:
        if self.failed:
            return ()
        return (self.delay_s, self.delay_s + self.ramp_s)


class CraneModel:
    """Matrices and derived constants of one configuration (SI units, drum-referred)."""

    def __init__(self, config: Config):
        self.config = config
        gd, tr, dt, rope = config.girder, config.trolley, config.drivetrain, config.rope
        self.g = config.gravity_m_s2
        n = self.n = config.girder_modes
        L = gd.span_m
        y3 = config.trolley_position_m
        b = tr.wheelbase_m
        N3 = mode_shapes(y3, n, L)
        N4 = mode_shapes(y3 + b, n, L)
        self.N_T = (tr.cog_offset_m * N4 + (b - tr.cog_offset_m) * N3) / b
        self.N_d = (tr.drum_offset_m * N4 + (b - tr.drum_offset_m) * N3) / b
        self.N_Phi = (N4 - N3) / b
        k = np.arange(1, n + 1)
        # two girders together: modal stiffness pi^4 E I k^4 / L^3, modal mass m_g
        self.K_g = np.pi ** 4 * gd.youngs_modulus_Pa * gd.second_moment_m4 * k ** 4 / L ** 3
        self.M_gt = (gd.mass_kg * np.eye(n) + tr.mass_kg * np.outer(self.N_T, self.N_T)
                     + tr.pitch_inertia_kgm2 * np.outer(self.N_Phi, self.N_Phi))
        self.m_T = tr.mass_kg
        # bending moment of one girder under wheel O4 (y = y_o3 + b), sagging positive
        self.moment_row = -gd.youngs_modulus_Pa * gd.second_moment_m4 * (k * np.pi / L) ** 2 * N4

        # rope and payload
        self.m_Q = config.payload_mass_kg
        self.r = rope.drum_radius_m / rope.reeving
        self.l_d = rope.drum_radius_m / (2.0 * rope.groove_friction * rope.reeving)
        self.k_w = rope.axial_stiffness_N
        self.l0 = config.rope_length_m
        self._xi_w = rope.damping_ratio
        # c_w at the run's start; the simulator sets it for the rope length at the stop
        # (set_rope_damping_for), the paper's reading: xi_w of the payload-on-rope
        # oscillator as it is when the brakes act, whatever length the run started from
        self.c_w = self.rope_damping_coefficient(self.l0)

        # girder damping: stiffness-proportional, xi_g on the first mode of
        # girders + trolley + payload (payload rigidly attached) at the start position
        M1 = self.M_gt + self.m_Q * np.outer(self.N_d, self.N_d)
        w2 = scipy.linalg.eigh(np.diag(self.K_g), M1, eigvals_only=True)
        self.omega_1 = float(np.sqrt(w2[0]))
        self.c_g = 2.0 * gd.damping_ratio / self.omega_1

        # drivetrain: keep J2..J5, and J1 / J6 only where a brake acts on them
        braked = {bk.body for bk in config.brakes}
        self.body_names = tuple(f"J{i}" for i in range(1, 7)
                                if 2 <= i <= 5 or f"J{i}" in braked)
        self.m = len(self.body_names)
        self.J = np.array([dt.inertia_kgm2[name] for name in self.body_names])
        numbers = [int(name[1]) for name in self.body_names]
        self.shaft_names = tuple(f"ts{i}" for i in numbers[:-1])
        self.k = np.array([dt.stiffness_Nm_per_rad[f"k{i}"] for i in numbers[:-1]])
        self.c_s = dt.damping_coefficient_s
        self.i_g = dt.gear_ratio
        self.eta = dt.efficiency
        self.motor = self.body_names.index("J2")
        self.drum = self.body_names.index("J5")
        self.brakes = tuple(
            BrakeModel(bk.name, self.body_names.index(bk.body),
                       bk.effective_capacity_Nm * self.i_g, bk.delay_s, bk.ramp_s,
                       bk.failed or bk.effective_capacity_Nm == 0.0)
            for bk in config.brakes)
        self.omega_0 = self.drum_speed(config.motor_speed_rpm)  # drum axis

        # state layout
        m = self.m
        self.ia = slice(0, n)
        self.iq = slice(n, n + m - 1)
        self.idelta = n + m - 1
        self.iad = slice(n + m, 2 * n + m)
        self.iw = slice(2 * n + m, 2 * n + 2 * m)
        self.ivq = 2 * n + 2 * m
        self.iint = 2 * n + 2 * m + 1  # the drive's integrator (see the module docstring)
        self.size = 2 * n + 2 * m + 2
        self._Minv = np.linalg.inv(self.M_gt)
        self._shaft_rows = self._shaft_torque_rows()

    # ------------------------------------------------------------------ helpers

    def drum_speed(self, motor_rpm: float) -> float:
        """Drum-axis speed (rad/s) of a motor speed in rpm."""
        return motor_rpm * 2 * np.pi / 60.0 / self.i_g

    def w_index(self, body: int) -> int:
        return self.iw.start + body

    def elastic_length(self, free_length_m: float) -> float:
        """L_e = l + 2 l_d, the rope's effective spring length."""
        return free_length_m + 2.0 * self.l_d

    def rope_damping_coefficient(self, free_length_m: float) -> float:
        """c_w = 2 xi_w sqrt(k_w m_Q (l + 2 l_d)): damping ratio xi_w of the payload on a
        rope of free length l (the tension is T = k_w eps + c_w eps')."""
        return 2.0 * self._xi_w * float(np.sqrt(self.k_w * self.m_Q * self.elastic_length(free_length_m)))

    def set_rope_damping_for(self, free_length_m: float) -> None:
        """Use c_w of a rope of free length ``free_length_m`` (the length at the stop).
        Only before any system matrix of the braking phase is built: they contain c_w."""
        self.c_w = self.rope_damping_coefficient(free_length_m)

    def tension_row(self, L_e: float) -> np.ndarray:
        """T = row . x for a taut rope with elastic length L_e (shape (size,))."""
        row = np.zeros(self.size)
        row[self.idelta] = self.k_w / L_e
        cw = self.c_w / L_e
        row[self.iad] = cw * self.N_d
        row[self.w_index(self.drum)] = cw * self.r
        row[self.ivq] = -cw
        return row

    def body_torque_rows(self, T_row: np.ndarray) -> np.ndarray:
        """Torque on each body from shafts and rope (no brake, resistance or motor), (m, size)."""
        rows = self._shaft_rows.copy()
        rows[self.drum] -= self.r * T_row
        return rows

    def _shaft_torque_rows(self) -> np.ndarray:
        """Torque on each body from the elastic, damped shafts alone, (m, size)."""
        m = self.m
        rows = np.zeros((m, self.size))
        for s in range(m - 1):  # shaft s joins body s and s+1, q_s = theta_s - theta_s+1
            ks, cs = self.k[s], self.c_s * self.k[s]
            qi = self.iq.start + s
            wi, wj = self.w_index(s), self.w_index(s + 1)
            rows[s, qi] -= ks
            rows[s + 1, qi] += ks
            rows[s, wi] -= cs
            rows[s, wj] += cs
            rows[s + 1, wi] += cs
            rows[s + 1, wj] -= cs
        return rows

    def resistance_capacity_row(self, T_row: np.ndarray) -> np.ndarray:
        """(1 - eta) r T: the most torque the mechanism's resistance can supply on J5."""
        return (1.0 - self.eta) * self.r * T_row

    def system(self, taut: bool, stuck: frozenset[int], drum_sign: int, L_e: float):
        """Linear system x' = A x + c + (brake forcing) of one mode, on the full state.

        ``stuck`` holds body indices whose speed is held at zero (the reduction to the
        kept states is done by the caller). ``drum_sign`` is the sign of J5's speed for
        the resistance torque (0 while the resistance holds J5). Returns (A, c) with
        c the constant part (gravity); brake and motor torques are added by the caller.
        """
        n, m, N = self.n, self.m, self.size
        # the kinematics, girders and payload depend only on the rope (taut, L_e, c_w):
        # built once per rope state of this crane, the drivetrain rows per mode
        key = (bool(taut), float(L_e), float(self.c_w))
        cache = self.__dict__.setdefault("_system_cache", {})
        base = cache.get(key)
        if base is None:
            if len(cache) >= 64:
                cache.clear()
            base = cache[key] = self._rope_system(taut, L_e)
        A0, c0, T_row = base
        A, c = A0.copy(), c0.copy()
        # drivetrain
        rows = self.body_torque_rows(T_row)
        if drum_sign:
            rows[self.drum] -= drum_sign * self.resistance_capacity_row(T_row)
        A[self.iw] = rows / self.J[:, None]
        for j in stuck:
            A[self.w_index(j)] = 0.0
        return A, c

    def _rope_system(self, taut: bool, L_e: float):
        """The parts of :meth:`system` that do not depend on the friction states."""
        n, m, N = self.n, self.m, self.size
        A = np.zeros((N, N))
        c = np.zeros(N)
        T_row = self.tension_row(L_e) if taut else np.zeros(N)
        # kinematics
        A[self.ia, self.iad] = np.eye(n)
        for s in range(m - 1):
            A[self.iq.start + s, self.w_index(s)] = 1.0
            A[self.iq.start + s, self.w_index(s + 1)] = -1.0
        A[self.idelta, self.iad] = self.N_d
        A[self.idelta, self.w_index(self.drum)] = self.r
        A[self.idelta, self.ivq] = -1.0
        # girders + trolley
        Minv = self._Minv
        F = np.zeros((n, N))
        F[:, self.ia] = -np.diag(self.K_g)
        F[:, self.iad] = -self.c_g * np.diag(self.K_g)
        F -= np.outer(self.N_d, T_row)
        A[self.iad] = Minv @ F
        c[self.iad] = Minv @ (-self.m_T * self.g * self.N_T)
        # payload
        A[self.ivq] = T_row / self.m_Q
        c[self.ivq] = -self.g
        return A, c, T_row

    # ------------------------------------------------------------------ steady state

    def steady_state(self, free_length_m: float, omega_drum: float | None = None):
        """Quasi-steady motion at drum speed ``omega_drum`` (default: the configured n0).

        Returns (x, motor_torque, T): full state, motor torque on J2 (drum axis) and rope
        tension. All bodies turn at the same speed, the rope carries the payload weight,
        the girders deflect statically, the motor balances load and resistance.
        """
        w0 = self.omega_0 if omega_drum is None else omega_drum
        T = self.m_Q * self.g
        x = np.zeros(self.size)
        x[self.ia] = -(self.m_T * self.g * self.N_T + T * self.N_d) / self.K_g
        x[self.idelta] = T * self.elastic_length(free_length_m) / self.k_w
        x[self.iw] = w0
        x[self.ivq] = self.r * w0
        sign = float(np.sign(w0))
        motor = (1.0 + sign * (1.0 - self.eta)) * self.r * T  # w0 = 0: no resistance needed
        # shafts between the motor and the drum carry the motor torque, the rest none
        for s in range(self.m - 1):
            if self.motor <= s < self.drum:
                x[self.iq.start + s] = motor / self.k[s]
            elif self.drum <= s < self.motor:
                x[self.iq.start + s] = -motor / self.k[s]
        return x, motor, T

    def rigid_inertia(self) -> float:
        """All rotating inertias and the payload as one rigid body on the drum axis, kg m^2."""
        return float(self.J.sum() + self.m_Q * self.r ** 2)

    def speed_loop_gains(self, bandwidth_rad_s: float, damping: float) -> tuple[float, float]:
        """(Kp, Ki) of a PI speed loop on the drum axis (N m per rad/s, N m per rad) that puts
        the rigid mechanism's closed-loop poles at natural frequency ``bandwidth_rad_s`` and
        damping ``damping``: J s^2 + Kp s + Ki = J (s^2 + 2 zeta w s + w^2)."""
        J = self.rigid_inertia()
        return 2.0 * damping * bandwidth_rad_s * J, bandwidth_rad_s ** 2 * J

    def static_girder_deflection(self) -> np.ndarray:
        """Girder modal amplitudes under trolley and payload weight, (n,)."""
        return -(self.m_T * self.g * self.N_T + self.m_Q * self.g * self.N_d) / self.K_g
