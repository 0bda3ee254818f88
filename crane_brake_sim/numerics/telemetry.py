"""Telemetry assembly: from the model's outputs on a block of samples to the Telemetry's
arrays, and the arrays of one advance_to filled block after block.

A block (steady motion, a slack rope's or a logged state's segment, the repeated state after
the model ended) is first a :class:`RawBlock` (the model's values at its samples: twists,
speeds, drum angle, forces), then the Telemetry's fields, written sample by sample into a
:class:`TelemetryBuffer` by kernels.raw_block_into with the same kernel (samples_into) that
kernels.telemetry_into uses to write a taut-rope segment's samples straight from its outputs.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..model.crane import CraneModel
from ..model.telemetry import BRAKE_FAILED, BRAKE_OPEN, BRAKE_SLIPPING, BRAKE_STUCK, Telemetry
from . import kernels

# the brake state codes in samples_into's order: open, slipping, stuck, failed
BRAKE_CODES = np.array([BRAKE_OPEN, BRAKE_SLIPPING, BRAKE_STUCK, BRAKE_FAILED], np.int8)


class RawBlock(NamedTuple):
    """A block's values at its K samples (kernels.raw_block_into's, C-contiguous)."""
    times: np.ndarray        # (K,)
    Q: np.ndarray            # (S, K) shaft twists (a column per sample, as the kernel reads)
    W: np.ndarray            # (R, K) body speeds
    vq: np.ndarray           # (K,) hook speed
    moment: np.ndarray       # (K,) girder moment
    theta5: np.ndarray       # (K,) drum angle
    hook: np.ndarray         # (K,) hook position
    T: np.ndarray            # (K,) rope force
    resist: np.ndarray       # (K,) resistance torque at J5
    TB: np.ndarray           # (B, K) brake torques, times torque_scale on the drum axis
    torque_scale: float
    cap0: np.ndarray         # (B,) capacities at t0 (drum axis) ...
    slope: np.ndarray        # (B,) ... and their slopes
    t0: float
    failed: np.ndarray       # (B,) bool
    stuck: np.ndarray        # (B,) bool
    work: np.ndarray         # (K, B) cumulative friction work
    phase_code: int


def _kernel_array(a, dtype) -> np.ndarray:
    """``a`` as a C-contiguous, writable array (a read-only view, such as a column of a
    broadcast state, would be another type to the kernels)."""
    a = np.ascontiguousarray(a, dtype=dtype)
    return a if a.flags.writeable else a.copy()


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
        self.twist_to_angle = np.ascontiguousarray(twist_to_angle, dtype=float)
        self.own_shaft = own_shaft
        self.brake_names = tuple(b.name for b in mdl.brakes)
        self.brake_bodies = [b.body for b in mdl.brakes]
        ig = mdl.i_g
        # the telemetry kernels' constants (samples_into's)
        self.kernel_constants = (
            np.ascontiguousarray(mdl.k / ig, dtype=float),
            np.array([ig, mdl.m_Q * mdl.g, ig * 60.0 / (2 * np.pi), rope_length_m, mdl.r]),
            np.array([bk.body for bk in mdl.brakes], dtype=np.intp), int(mdl.motor),
            np.array(own_shaft, dtype=float))
        S, B, R = mdl.m - 1, len(mdl.brakes), mdl.m
        shapes = {"shaft_torque_Nm": (S,), "brake_torque_Nm": (B,), "brake_capacity_Nm": (B,),
                  "brake_angle_rad": (B,), "brake_speed_rad_s": (B,), "brake_state": (B,),
                  "friction_power_W": (B,), "friction_work_J": (B,), "body_angle_rad": (R,),
                  "body_speed_rad_s": (R,)}
        int8 = ("phase", "brake_state")
        self._layout = tuple((shapes.get(name, ()), np.int8 if name in int8 else float)
                             for name in Telemetry.array_fields())

    def array_layout(self) -> tuple:
        """(shape of one sample, dtype) of each Telemetry array field, in field order."""
        return self._layout

    def raw_block(self, times, q, w, vq, moment, theta5, hook, T, resist, torque,
                  torque_scale: float, brakes: tuple, work, phase_code: int) -> RawBlock:
        """A :class:`RawBlock` of K samples (twists q (K, S), speeds w (K, R), brake torques
        (K, B); ``brakes``: the block's per-brake capacities at t0, their slopes, t0, which
        brakes are failed and which stuck), its arrays made C-contiguous (as the kernel
        takes them)."""
        c = _kernel_array
        cap0, slope, t0, failed, stuck = brakes
        return RawBlock(c(times, dtype=float), c(q.T, dtype=float), c(w.T, dtype=float),
                        c(vq, dtype=float), c(moment, dtype=float), c(theta5, dtype=float),
                        c(hook, dtype=float), c(T, dtype=float), c(resist, dtype=float),
                        c(torque.T, dtype=float), float(torque_scale), c(cap0, dtype=float),
                        c(slope, dtype=float), float(t0), c(failed, dtype=bool),
                        c(stuck, dtype=bool), c(work, dtype=float), int(phase_code))

    def constant_state_block(self, mdl: CraneModel, times, x, theta5, hook, T, resist, work,
                             phase: int) -> RawBlock:
        """A raw block of samples at ``times`` of one full state ``x`` (the steady
        motion's, or the state where the model ended), the brakes open (or failed) with no
        torque, their friction work ``work``: ``mdl`` the crane model now (its brakes)."""
        K = times.size
        X = np.broadcast_to(x, (K, mdl.size))  # read-only view; raw_block copies its columns
        B = len(mdl.brakes)
        failed = np.array([bk.failed for bk in mdl.brakes], dtype=bool)
        no_capacity = (np.zeros(B), np.zeros(B), 0.0, failed, np.zeros(B, dtype=bool))
        return self.raw_block(times, X[:, mdl.iq], X[:, mdl.iw], X[:, mdl.ivq],
                              X[:, mdl.ia] @ mdl.moment_row, theta5, hook, T, resist,
                              torque=np.zeros((K, B)), torque_scale=1.0, brakes=no_capacity,
                              work=np.tile(work, (K, 1)), phase_code=phase)

    def ended_block(self, mdl: CraneModel, times, x, theta5: float, hook: float, work,
                    phase: int) -> RawBlock:
        """:meth:`constant_state_block` where the model ended (the load dropped): the state
        there, at rest (no rope tension, no resistance) at every sample time."""
        K = times.size
        return self.constant_state_block(mdl, times, x, np.full(K, theta5), np.full(K, hook),
                                         np.zeros(K), np.zeros(K), work, phase)

    def write_raw(self, raw: RawBlock, row: int, arrays) -> None:
        """The Telemetry's fields of a raw block into ``arrays`` (in Telemetry.array_fields'
        order) from ``row`` on (kernels.raw_block_into)."""
        kk, consts, brake_bodies, motor, own = self.kernel_constants
        kernels.raw_block_into(*raw, row, BRAKE_CODES, self.twist_to_angle, kk, consts,
                               brake_bodies, motor, own, *arrays)

    def empty(self, stop_time_s: float | None) -> Telemetry:
        """A Telemetry without samples."""
        mdl = self.model
        return Telemetry(shaft_names=mdl.shaft_names, brake_names=self.brake_names,
                         body_names=mdl.body_names, stop_time_s=stop_time_s,
                         **{name: np.zeros((0,) + shape, dtype) for name, (shape, dtype)
                            in zip(Telemetry.array_fields(), self._layout)})


class TelemetryBuffer:
    """The Telemetry arrays of one advance_to, filled block after block in time order: rows
    for the samples still to come (grown should a block bring more)."""

    __slots__ = ("assembly", "arrays", "arrays_tuple", "n")

    def __init__(self, assembly: TelemetryAssembly, rows: int):
        self.assembly = assembly
        self.arrays = [np.empty((rows,) + shape, dtype)
                       for shape, dtype in assembly.array_layout()]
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

    def add_raw(self, raw: RawBlock) -> None:
        K = raw.times.size
        row = self.room(K)
        self.assembly.write_raw(raw, row, self.arrays)
        self.n += K

    def telemetry(self, stop_time_s: float | None) -> Telemetry:
        mdl = self.assembly.model
        return Telemetry(shaft_names=mdl.shaft_names, brake_names=self.assembly.brake_names,
                         body_names=mdl.body_names, stop_time_s=stop_time_s,
                         **{name: a[:self.n] for name, a in
                            zip(Telemetry.array_fields(), self.arrays)})
