"""Telemetry assembly: from the model's outputs on a block of samples to the Telemetry's
arrays, and the arrays of one advance_to filled block after block.

A block (steady motion, a segment's samples, the repeated state after the model ended) is
first a *raw block* (:meth:`TelemetryAssembly.raw_block`: the twists, speeds, drum angle
and the drum-referred forces), then the Telemetry's fields, each computed sample by sample
from it (:meth:`TelemetryAssembly.final_fields`; kernels.telemetry_into writes a taut-rope
segment's samples straight into the arrays instead), into a
:class:`TelemetryBuffer`.
"""
from __future__ import annotations

import numpy as np

from ..model.crane import CraneModel
from ..model.telemetry import BRAKE_FAILED, BRAKE_OPEN, Telemetry


def output_rows(mdl: CraneModel) -> tuple[np.ndarray, dict]:
    """Rows y = O x of what the telemetry needs, and where each part sits in y."""
    N = mdl.size
    rows, index = [], {}

    def add(name, block):
        block = np.atleast_2d(block)
        index[name] = slice(len(rows), len(rows) + block.shape[0]) if block.shape[0] > 1 or \
            name in ("q", "w") else len(rows)
        rows.extend(block)

    eye = np.eye(N)
    add("q", eye[mdl.iq])
    add("w", eye[mdl.iw])
    add("vq", eye[mdl.ivq])
    add("delta", eye[mdl.idelta])
    for name, vec, part in (("Nd_a", mdl.N_d, mdl.ia), ("Nd_ad", mdl.N_d, mdl.iad),
                            ("moment", mdl.moment_row, mdl.ia)):
        r = np.zeros(N)
        r[part] = vec
        add(name, r)
    return np.array(rows), index


def twists_to_angles(mdl: CraneModel) -> np.ndarray:
    """theta_b - theta_5 as a sum of the twists q_s = theta_s - theta_s+1: (m-1, m)."""
    twist_to_angle = np.zeros((mdl.m - 1, mdl.m))
    for b in range(mdl.m):
        for s in range(min(b, mdl.drum), max(b, mdl.drum)):
            twist_to_angle[s, b] = 1.0 if b < mdl.drum else -1.0
    return twist_to_angle


def own_shaft_factors(mdl: CraneModel) -> np.ndarray:
    """Each body's angle and speed on its own shaft's axis (the drum's on the drum axis)."""
    return np.array([1.0 if name == "J5" else mdl.i_g for name in mdl.body_names])


class TelemetryAssembly:
    """How one crane's samples become Telemetry (the crane's outputs, its constants).

    ``outputs``: :func:`output_rows`; ``twist_to_angle``: :func:`twists_to_angles`;
    ``own_shaft``: :func:`own_shaft_factors` (kept per crane by the simulator's caller)."""

    def __init__(self, mdl: CraneModel, rope_length_m: float, outputs: tuple,
                 twist_to_angle: np.ndarray, own_shaft: np.ndarray):
        self.model = mdl  # (the fields used here do not change with a brake fault)
        self.rope_length_m = rope_length_m
        self.output_rows, self.output_index = outputs
        self.twist_to_angle = twist_to_angle
        self.own_shaft = own_shaft
        self.brake_names = tuple(b.name for b in mdl.brakes)
        self.brake_bodies = [b.body for b in mdl.brakes]
        ig = mdl.i_g
        # kernels.telemetry_into's constants (final_fields')
        self.kernel_constants = (
            np.ascontiguousarray(mdl.k / ig, dtype=float),
            np.array([ig, mdl.m_Q * mdl.g, ig * 60.0 / (2 * np.pi), rope_length_m, mdl.r]),
            np.array([bk.body for bk in mdl.brakes], dtype=np.intp), int(mdl.motor),
            np.array(own_shaft, dtype=float))

    def raw_block(self, times, q, w, vq, moment, theta5, hook, T, resist, brake_torque,
                  capacity, states, work, phase) -> tuple:
        """One block of samples as the arrays the Telemetry's fields are computed from,
        sample by sample (:meth:`final_fields`), with the body angles from the drum angle
        and the twists (q_s = theta_s - theta_s+1): the twists q (K, m-1), speeds w (K, m),
        hook speed, girder moment, drum angle and the force/torque arrays (drum-referred)."""
        theta = theta5[:, None] + q @ self.twist_to_angle
        return (times, q, w, vq, moment, theta5, hook, T, resist, brake_torque, capacity,
                states, work, phase, theta)

    def constant_state_block(self, mdl: CraneModel, times, x, theta5, hook, T, resist, work,
                             phase: int) -> tuple:
        """:meth:`raw_block` of samples at ``times`` of one full state ``x`` (the steady
        motion's, or the state where the model ended), the brakes open (or failed) with no
        torque, their friction work ``work``: ``mdl`` the crane model now (its brakes)."""
        K = times.size
        X = np.broadcast_to(x, (K, mdl.size))  # read-only view; the fields are copies
        B = len(mdl.brakes)
        states = np.array([BRAKE_FAILED if bk.failed else BRAKE_OPEN for bk in mdl.brakes],
                          np.int8)
        return self.raw_block(times, X[:, mdl.iq], X[:, mdl.iw], X[:, mdl.ivq],
                              X[:, mdl.ia] @ mdl.moment_row, theta5, hook, T, resist,
                              brake_torque=np.zeros((K, B)), capacity=np.zeros((K, B)),
                              states=np.tile(states, (K, 1)), work=np.tile(work, (K, 1)),
                              phase=np.full(K, phase, np.int8))

    def ended_block(self, mdl: CraneModel, times, x, theta5: float, hook: float, work,
                    phase: int) -> tuple:
        """:meth:`constant_state_block` where the model ended (the load dropped): the state
        there, at rest (no rope tension, no resistance) at every sample time."""
        K = times.size
        return self.constant_state_block(mdl, times, x, np.full(K, theta5), np.full(K, hook),
                                         np.zeros(K), np.zeros(K), work, phase)

    def final_fields(self, raw: tuple) -> tuple:
        """The Telemetry's arrays (in Telemetry.array_fields' order) of a raw block, each
        computed sample by sample from it (the blocks that are not a taut rope's segment:
        kernels.telemetry_into writes those)."""
        (times, q, w, vq, moment, theta5, hook, T, resist, brake_torque, capacity, states, work,
         phase, theta) = raw
        mdl = self.model
        ig = mdl.i_g
        bi = [bk.body for bk in mdl.brakes]
        brake_speed = w[:, bi]
        return (times, phase, q * (mdl.k / ig), brake_torque / ig, capacity / ig,
                theta[:, bi] * ig, brake_speed * ig, states, np.abs(brake_torque * brake_speed),
                work, T, np.asarray(T, float) / (mdl.m_Q * mdl.g), moment,
                w[:, mdl.motor] * (ig * 60.0 / (2 * np.pi)), hook, vq,
                self.rope_length_m - mdl.r * theta5, resist, theta * self.own_shaft,
                w * self.own_shaft)

    def empty(self, stop_time_s: float | None) -> Telemetry:
        """A Telemetry without samples."""
        mdl = self.model
        B, S, R = len(mdl.brakes), mdl.m - 1, mdl.m
        z = lambda *shape: np.zeros((0,) + shape)  # noqa: E731
        return Telemetry(
            shaft_names=mdl.shaft_names, brake_names=self.brake_names,
            body_names=mdl.body_names, time_s=z(), phase=np.zeros(0, np.int8),
            shaft_torque_Nm=z(S), brake_torque_Nm=z(B), brake_capacity_Nm=z(B),
            brake_angle_rad=z(B), brake_speed_rad_s=z(B), brake_state=np.zeros((0, B), np.int8),
            friction_power_W=z(B), friction_work_J=z(B), rope_force_N=z(),
            relative_rope_force=z(), girder_moment_Nm=z(), motor_speed_rpm=z(),
            hook_position_m=z(), hook_velocity_m_s=z(), rope_length_m=z(),
            resistance_torque_Nm=z(), body_angle_rad=z(R), body_speed_rad_s=z(R),
            stop_time_s=stop_time_s)


class TelemetryBuffer:
    """The Telemetry arrays of one advance_to, filled block after block in time order: rows
    for the samples still to come (grown should a block bring more)."""

    __slots__ = ("assembly", "arrays", "arrays_tuple", "n")

    def __init__(self, assembly: TelemetryAssembly, rows: int):
        mdl = assembly.model
        S, B, R = mdl.m - 1, len(mdl.brakes), mdl.m
        shapes = {"shaft_torque_Nm": (S,), "brake_torque_Nm": (B,), "brake_capacity_Nm": (B,),
                  "brake_angle_rad": (B,), "brake_speed_rad_s": (B,), "brake_state": (B,),
                  "friction_power_W": (B,), "friction_work_J": (B,), "body_angle_rad": (R,),
                  "body_speed_rad_s": (R,)}
        int8 = ("phase", "brake_state")
        self.assembly = assembly
        self.arrays = [np.empty((rows,) + shapes.get(name, ()), np.int8 if name in int8 else float)
                       for name in Telemetry.array_fields()]
        self.arrays_tuple = tuple(self.arrays)  # (kernels.run_segment's TelemetryArrays)
        self.n = 0

    def room(self, K: int) -> int:
        """Make room for K more rows; the first of them."""
        if self.n + K > self.arrays[0].shape[0]:
            size = max(self.n + K, 2 * self.arrays[0].shape[0])
            grown = [np.empty((size,) + a.shape[1:], a.dtype) for a in self.arrays]
            for new, old in zip(grown, self.arrays):
                new[:self.n] = old[:self.n]
            self.arrays = grown
            self.arrays_tuple = tuple(grown)
        return self.n

    def add_raw(self, raw: tuple) -> None:
        K = len(raw[0])
        row = self.room(K)
        for out, values in zip(self.arrays, self.assembly.final_fields(raw)):
            out[row:row + K] = values
        self.n += K

    def telemetry(self, stop_time_s: float | None) -> Telemetry:
        mdl = self.assembly.model
        return Telemetry(shaft_names=mdl.shaft_names, brake_names=self.assembly.brake_names,
                         body_names=mdl.body_names, stop_time_s=stop_time_s,
                         **{name: a[:self.n] for name, a in
                            zip(Telemetry.array_fields(), self.arrays)})
