"""The kernels' warm-up: each compiled (or loaded from the cache) for the types the model
passes, on small inputs."""
from __future__ import annotations

import numpy as np

from .. import boundary
from .evaluation import (bind_stacked, column_root, eval_grid, first_crossing, modal_point,
                         point_values, project_segment, scan_chunk, shared_columns)
from .extrema import (end_values, grid_extrema, pack_brackets, quantities_into,
                      refine_candidates, segment_extrema, settle_candidates)
from .jit import numba
from .summary import block_extremes, located_by_column, staircase_steps
from .telemetry import raw_block_into, resistance_into
from .segment import (brake_columns, end_state, finish_segment, friction_works,
                      program_parts, resolve_friction, run_segment,
                      scan_segment, telemetry_into, within_limits, work_terms)


def compile_all() -> None:
    """Compile (or load from the cache) every kernel on small inputs of the types the
    model passes (kernels.warm_up calls it once per process)."""
    lam = np.array([-1.0 + 0.0j, -2.0 + 3.0j])
    S = np.ones((5 + 2 + 1, 2))
    tau = np.linspace(0.0, 1e-3, 4)
    offsets = np.ones((2, 64), dtype=np.complex128)
    no_sharing = shared_columns(np.ones((2, 2), dtype=np.complex128), 1e-12)[:, :0].copy()
    sharing = shared_columns(np.ones((2, 2), dtype=np.complex128), 1e-12)
    for shared in (no_sharing, sharing):
        eval_grid(S, lam, 1, 1, 1, tau, 0, offsets, 64, shared)
    column_root(np.ascontiguousarray(S[:, 0]), lam, 1, 0.0, 1e-3, -1.0, 1.0, 1e-12)
    z = np.zeros(2, dtype=np.complex128)
    modal_point(lam, z, z, z, z, np.zeros(1, dtype=np.intp), z, z, z, 1e-3)
    project_segment(np.ones((2, 3), dtype=np.complex128), z, np.ones(3), np.ones(3), np.ones(3))
    W = np.ones((3, 2), dtype=np.complex128)
    point_values(lam, z, z, z, z, np.zeros(1, dtype=np.intp), z, z, z, 1e-3, W, W, W[:0])
    end_state(lam, z, z, z, z, np.zeros(1, dtype=np.intp), z, z, z, 1e-3, W, W, W[:0],
              np.arange(3), np.ones(4), 3, 0.0, True, np.ones(2),
              np.array([[0, 1.0, 1.0, 0.0, 0, -1]]))
    _segment_parts()
    _summary()
    first_crossing(np.zeros(2), np.ones((3, 2)))
    scan_segment(np.ones((8, 2)), lam, 1, np.ones(1), np.ones(1), offsets, 64, 0.0, 2e-4, 1, 1,
                 0.0, 1e-3, 2e-4, 128, 4, 4000, 1, 2, np.ones((1, 3)), np.ones(3), np.ones(1),
                 np.zeros((1, 3)), 1e-12, 1e-10, 0.0, 2e-4, 0, True, 0, 1, 0, np.ones(1),
                 np.ones(1), np.ones(1), no_sharing)
    for want in (False, True):
        finish_segment(lam, z, z, z, z, np.zeros(1, dtype=np.intp), z, z, z, 1e-3, W, W, W[:0],
                       np.arange(3), np.ones(4), 3, 0.0, True, np.ones(2),
                       np.array([[0, 1.0, 1.0, 0.0, 0, -1]]), want, np.ones((3, 3)),
                       np.ones((3, 3)), np.ones(3), np.ones(3), np.ones((3, 3)), 1, np.ones(1),
                       np.ones(1), np.ones(1), tau, np.ones((4, 3)),
                       np.zeros((2, 3), dtype=np.intp), np.zeros((6, 2, 3)))
    scan_chunk(S, lam, 1, np.ones(1), np.ones(1), offsets, 64, 0.0, 2e-4, 1, 0.0, 0.0, 1e-3,
               0, 1, np.zeros(1), no_sharing)
    A = np.ones((6, 2), dtype=np.complex128)
    bind_stacked(A, np.ones((5, 3, 7)), np.ones((2, 2), dtype=np.complex128),
                 np.arange(2), 1, z, z, z, z, np.zeros(2, dtype=np.bool_), z, z, z,
                 np.ones(2), np.zeros((2, 3)))
    kb, fb_ = np.zeros((3, 2, 2), dtype=np.intp), np.zeros((3, 6, 2, 2))
    segment_extrema(tau, np.ones((4, 2)), np.ones((2, 2)), 1e-3, kb[0], fb_[0])
    grid_extrema(kb, fb_, np.full(3, 4, dtype=np.intp), np.zeros(3), np.zeros(2), np.zeros(2))
    ones, cols = np.ones(2), np.zeros(2, dtype=np.intp)
    within_limits(np.ones((3, 4)), 1, 1.0, 1.0, 1.0)
    lam_rows, coef_rows = np.zeros((3, 2), dtype=np.complex128), np.zeros((3, 2, 9))
    pack_brackets(S, lam, 1, 0, lam_rows[0], coef_rows[0])
    flags = np.array([False, True])
    refine_candidates(cols, cols, ones, ones * 0.0, ones * 0.5, ones, ones, ones, ones, ones,
                      flags, flags, np.zeros(3), np.ones((3, 2, 2)), ones.copy(), ones.copy(),
                      lam_rows, coef_rows, np.ones((3, 3, 1)), 1, 17)
    # (the evaluation's outputs come as views of its (F, K) product: strided, or a
    # transpose where K fills whole column blocks; and C-contiguous)
    for Y in (np.ones((6, 16))[:, :3].T, np.ones((6, 3)).T, np.ones((3, 6))):
        quantities_into(Y, 1, tau[:3], np.ones((3, 5)), 1, ones, ones, ones)
    tel = _telemetry(tau, ones)
    end_values(np.ones((2, 2)), np.ones((3, 2)), np.ones((3, 2)), ones, ones, 1e-3,
               np.ones((3, 3)), 1, ones, ones, ones)
    settle_candidates(cols, cols, ones, ones, ones, ones, np.ones(2, dtype=np.bool_), ones,
                      ones, ones, ones.copy(), ones.copy())
    # run_segment: compiled (or loaded) for the types of its arguments, not run (its
    # inputs must fit together: a whole mode's)
    c2, c1, f2 = np.ones((2, 2), np.complex128), np.ones(2, np.complex128), np.ones((2, 2))
    idx = np.zeros(2, dtype=np.intp)
    flags = np.zeros(2, np.bool_)
    resolve_friction(np.zeros(2, np.int64), np.zeros(3), np.ones((2, 3)), np.ones(3), ones,
                     flags, idx, flags.copy(), np.zeros((8, 4)))
    mode = boundary.ModeArrays(
        Vinv=c2, inv=c1, zero=np.zeros(2, np.bool_), zero_index=idx, lam_sys=c1, A=c2, Tm=c2,
        order=idx, nr=1, lam=c1, rates_r=ones, rates_c=ones, ev_lo=1, ev_hi=2, R0=f2, n_out=1,
        W_state=c2, W_l1=c2, W_l2=c2, keep=idx, U=f2, UA=f2,
        work_rows=np.zeros((1, 3), np.int64), drum_free=True, o_l2=3, o_end=4, shared=sharing)
    crane = boundary.RunConstants(
        poly5=np.ones((5, 3, 7)), block=64, start=0.0, h=2e-4, sub=1, event_step=2e-4,
        first_points=128, growth=4, max_points=4000, xtol=1e-12, simultaneous=1e-10,
        sample_start=0.0, dt=2e-4, i_int=1, first_power=1, n_shafts=1, ig=1.0,
        tel_idx=np.zeros(8, np.int64), r=1.0, eta=1.0, shaft_q=ones, shaft_w=ones, twist=f2,
        codes=np.arange(4, dtype=np.int8), kk=ones, consts=np.ones(5), brake_bodies=idx,
        motor=0, own=ones, shaft_limit=1.0, rope_limit=1.0, speed_limit=1.0)
    seg = boundary.SegmentInputs(
        t0=0.0, t_seg=1e-3, j_seg=1, next_sample=0, want=True, judge=True, x0=ones, b0=ones,
        b1=ones, sign=ones, P=np.zeros((1, 3)), theta5_0=0.0, work0=ones, state=ones, cap=ones,
        cap_slope=ones, hook_const=0.0, phase_code=1, drum_state=1.0, offsets=c2, row0=0,
        failed=np.zeros(2, np.bool_))
    # (as the simulator passes them: plain tuples, boundary.py)
    args = (tuple(mode), tuple(crane), tuple(seg), tuple(tel), kb[0], fb_[0])
    if hasattr(run_segment, "compile"):  # (not with NUMBA_DISABLE_JIT=1: plain Python)
        run_segment.compile(tuple(numba.typeof(a) for a in args))



def _segment_parts() -> None:
    """A segment's per-brake parts and friction work, as segment.SegmentPlan calls them."""
    terms = np.array([[0, 1.0, 1.0, 0.0, 0, -1]])
    friction_works(np.ones((2, 3)), np.ones((1, 3)), np.ones(3), np.zeros(2), terms)
    brake_columns(np.ones(2), np.ones(2), np.ones(2), np.zeros(2, dtype=np.bool_), 1, 1.0, 5)
    work_terms(np.zeros((1, 3), np.int64), np.ones(2), np.ones(2), np.ones(2))
    program_parts(8, 1, np.ones((2, 3)), 3, 4, np.ones(1), np.ones((1, 3)))


def _raw_block(tel) -> None:
    """A raw block into the Telemetry arrays ``tel`` and the resistance torques, as
    numerics/telemetry.py and segment.py call them (C-contiguous arrays)."""
    K, ones = 4, np.ones(2)
    f1, f2, flags = np.ones(K), np.ones((K, 2)), np.zeros(2, dtype=np.bool_)
    resistance_into(f1.copy(), 0, True, 0.0, 0.9, 0.4, f1, np.ones((1, K)), 0, np.ones((2, K)), 0,
                    np.ones(1), ones)
    raw_block_into(f1, np.ones((1, K)), np.ones((2, K)), f1, f1, f1, f1, f1, f1,
                   np.ones((2, K)), 1.0, ones, ones, 0.0,
                   flags, flags.copy(), f2, 1, 0, np.arange(4, dtype=np.int8), np.ones((1, 2)),
                   np.ones(1), np.ones(5), np.zeros(2, dtype=np.intp), 0, ones, *tel)


def _telemetry(tau, ones) -> "boundary.TelemetryArrays":
    """The Telemetry arrays' kernels (telemetry_into, raw_block_into) on small arrays of
    the advance_to's types; returns those arrays."""
    K, f1, f2, i1, i2 = 4, np.zeros(4), np.zeros((4, 2)), np.zeros(4, np.int8), np.zeros((4, 2),
                                                                                  np.int8)
    tel = boundary.TelemetryArrays(
        time_s=f1, phase=i1, shaft_torque_Nm=np.zeros((K, 1)), brake_torque_Nm=f2,
        brake_capacity_Nm=f2, brake_angle_rad=f2, brake_speed_rad_s=f2, brake_state=i2,
        friction_power_W=f2, friction_work_J=f2, rope_force_N=f1, relative_rope_force=f1,
        girder_moment_Nm=f1, motor_speed_rpm=f1, hook_position_m=f1, hook_velocity_m_s=f1,
        rope_length_m=f1, resistance_torque_Nm=f1, body_angle_rad=f2, body_speed_rad_s=f2)
    telemetry_into(tau, tau, np.ones((12, 4)), np.ones((1, 4)), np.ones((1, 4)),
                   np.array([0, 1, 1, 3, 3, 4, 5, 6, 7, 1, 2, 1, 0, 1]), np.ones(7), ones,
                   np.array([[0, 1.0, 1.0, 0.0, 0, -1]]), ones, ones,
                   np.zeros(2, dtype=np.bool_), np.zeros(2, dtype=np.bool_), np.ones(1),
                   ones, np.ones((1, 2)), np.arange(4, dtype=np.int8), 0, np.ones(1),
                   np.ones(5), np.zeros(2, dtype=np.intp), 0, ones, *tel)
    _raw_block(tel)
    return tel


def _summary() -> None:
    """The run summary's kernels (model/summary.py), for its types: the located extrema's
    columns, values and instants; a block's columns (K, C), times and after-the-stop mask,
    per column extremes and their instants."""
    K, mask = 4, np.ones(4, dtype=np.bool_)
    located_by_column(np.zeros(2, dtype=np.int64), np.ones(2), np.ones(2), 3)
    staircase_steps(np.ones((K, 2)), 1, 1.0, np.ones(K), mask, np.ones(2), np.ones(2), 0.0)
    two = np.ones(2)
    block_extremes(np.ones((K, 2)), np.ones(K), mask, two, two, two, two, two, two, two, two,
                   True)
