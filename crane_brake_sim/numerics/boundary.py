"""The named structures that cross the compiled boundary of a fused segment
(kernels.run_segment), each packed here and only here.

A segment's kernel call takes four groups of values: the mode's arrays (kept per
friction/rope mode), the run's constants (kept per simulator), the segment's own inputs and
the advance_to's Telemetry arrays. Each group is a NamedTuple: numba types it field by
field, the kernel reads the fields by name, and the packers below build it by keyword, so a
field can neither go missing nor land in another's place (kernels._compile_all builds its
warm-up values with the same classes).
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..model.telemetry import Telemetry


class ModeArrays(NamedTuple):
    """One mode's (segment.ModeData): its modal system, the program template's rows, the
    event functions' rows and positions, the state and integral rows, the quantity rows."""
    Vinv: np.ndarray       # modal projection of the kept states
    inv: np.ndarray        # 1 / lam (0 for the zero modes)
    zero: np.ndarray       # which modes are zero (bool)
    zero_index: np.ndarray  # their indices
    lam_sys: np.ndarray    # the system's eigenvalues, in its order
    A: np.ndarray          # the template's rows of every level, (3 F, M)
    Tm: np.ndarray         # the template's exponential coefficients, in stored order
    order: np.ndarray      # the stored order of the modes away from zero
    nr: int                # how many of them are real
    lam: np.ndarray        # their eigenvalues, stored order
    rates_r: np.ndarray    # decay rates of the real ones
    rates_c: np.ndarray    # and of the complex ones
    ev_lo: int             # the event functions' rows [ev_lo, ev_hi) of the template
    ev_hi: int
    R0: np.ndarray         # the event functions' level-0 rows on the kept states
    n_out: int             # the telemetry's outputs (the quantity rows follow)
    W_state: np.ndarray    # modal rows of the kept states
    W_l1: np.ndarray       # the level-1 rows (drum angle, slipping brakes' angles)
    W_l2: np.ndarray       # the level-2 rows (angle integrals in a capacity ramp)
    keep: np.ndarray       # the kept states
    U: np.ndarray          # the reported quantities' rows
    UA: np.ndarray         # U A (their time derivatives)
    work_rows: np.ndarray  # (brake, level-1 row, level-2 row or -1) per working brake
    drum_free: bool
    o_l2: int              # the template's offsets of the level-2 rows and of the end
    o_end: int
    shared: np.ndarray     # kernels.shared_columns of the template


class RunConstants(NamedTuple):
    """One simulator's: the event grid and chunking, the clock, the crane's rows and
    indices the telemetry needs, the outcome limits."""
    poly5: np.ndarray      # modal.POLY
    block: int             # modal.BLOCK
    start: float           # the event grid: start + h j
    h: float
    sub: int               # grid points per sample interval
    event_step: float
    first_points: int      # the chunk loop's first chunk, growth and largest chunk
    growth: int
    max_points: int
    xtol: float            # tolerances.ROOT_XTOL
    simultaneous: float    # tolerances.SIMULTANEOUS
    sample_start: float    # the samples: sample_start + dt k
    dt: float
    i_int: int             # the drive's integrator state
    first_power: int       # the first friction-power quantity column
    n_shafts: int
    ig: float              # gear ratio
    tel_idx: np.ndarray    # the outputs' positions: q, w (start, stop), vq, delta, Nd_a, moment
    r: float               # drum radius
    eta: float             # mechanism efficiency
    shaft_q: np.ndarray    # the drum's shaft torque rows on the twists and speeds
    shaft_w: np.ndarray
    twist: np.ndarray      # twists -> body angles relative to the drum
    codes: np.ndarray      # segment.BRAKE_CODES
    kk: np.ndarray         # shaft stiffness / i_g (the telemetry's constants ...)
    consts: np.ndarray     # i_g, m_Q g, rpm factor, rope length, r
    brake_bodies: np.ndarray
    motor: int
    own: np.ndarray        # ... each body on its own shaft's axis
    shaft_limit: float     # the outcome limits
    rope_limit: float
    speed_limit: float


class SegmentInputs(NamedTuple):
    """One segment's: its interval and grid start, the sample counter, what to compute,
    the start state and forcing, the event polynomials, the brakes' states and capacities."""
    t0: float
    t_seg: float
    j_seg: int
    next_sample: int
    want: bool             # the extrema (a braking)
    judge: bool            # the outcome limits
    x0: np.ndarray
    b0: np.ndarray         # forcing b0 + b1 tau on the kept states
    b1: np.ndarray
    sign: np.ndarray       # the event functions' signs and polynomial parts
    P: np.ndarray
    theta5_0: float
    work0: np.ndarray
    state: np.ndarray      # per brake: slip direction, 0 stuck (float)
    cap: np.ndarray        # capacity at t0 and its slope, per brake
    cap_slope: np.ndarray
    hook_const: float
    phase_code: int
    drum_state: float
    offsets: np.ndarray    # the blocked exponentials' in-block factors for step h
    row0: int              # the first free row of the Telemetry arrays
    failed: np.ndarray


class TelemetryArrays(NamedTuple):
    """The advance_to's Telemetry arrays, in Telemetry.array_fields' order."""
    time_s: np.ndarray
    phase: np.ndarray
    shaft_torque_Nm: np.ndarray
    brake_torque_Nm: np.ndarray
    brake_capacity_Nm: np.ndarray
    brake_angle_rad: np.ndarray
    brake_speed_rad_s: np.ndarray
    brake_state: np.ndarray
    friction_power_W: np.ndarray
    friction_work_J: np.ndarray
    rope_force_N: np.ndarray
    relative_rope_force: np.ndarray
    girder_moment_Nm: np.ndarray
    motor_speed_rpm: np.ndarray
    hook_position_m: np.ndarray
    hook_velocity_m_s: np.ndarray
    rope_length_m: np.ndarray
    resistance_torque_Nm: np.ndarray
    body_angle_rad: np.ndarray
    body_speed_rad_s: np.ndarray


if list(TelemetryArrays._fields) != Telemetry.array_fields():  # pragma: no cover
    raise ImportError("boundary.TelemetryArrays does not match Telemetry.array_fields()")


def telemetry_arrays(arrays: list) -> TelemetryArrays:
    """The Telemetry arrays (in Telemetry.array_fields' order) as the kernel's structure."""
    return TelemetryArrays(**dict(zip(Telemetry.array_fields(), arrays)))


def pack_mode(data, U: np.ndarray, UA: np.ndarray) -> ModeArrays:
    """A mode's structure (``data``: segment.ModeData; U, UA: its quantity rows)."""
    tp, sys_ = data.template(False), data.modal
    c = np.ascontiguousarray
    o = tp.offsets
    rates_r, rates_c = tp.rate_arrays
    return ModeArrays(
        Vinv=c(sys_.Vinv), inv=c(sys_.inv), zero=c(sys_.zero), zero_index=c(sys_.zero_array),
        lam_sys=c(sys_.lam), A=c(tp.level_rows), Tm=c(tp.coefficients), order=c(tp.order),
        nr=int(tp.nr), lam=c(tp.lam), rates_r=rates_r, rates_c=rates_c,
        ev_lo=int(o[data.EVENTS]), ev_hi=int(o[data.EVENTS + 1]), R0=data.R0,
        n_out=int(data.n_out), W_state=data.W_state, W_l1=data.W_l1_kept, W_l2=c(data.W_l2),
        keep=c(data.keep), U=U, UA=UA,
        work_rows=data.work_row_array,
        drum_free=bool(data.drum_free), o_l2=int(o[3]), o_end=int(o[4]),
        shared=tp.shared_columns)


def pack_run(*, model, output_index: dict, limits, grid_origin: tuple, event_step: float,
             chunking: tuple, sample_start: float, dt: float, shaft_q: np.ndarray,
             shaft_w: np.ndarray, twist_to_angle: np.ndarray, brake_codes: np.ndarray,
             telemetry_constants: tuple, poly5: np.ndarray, block: int, xtol: float,
             simultaneous: float) -> RunConstants:
    """A simulator's structure: its crane ``model``, telemetry outputs' positions
    ``output_index``, outcome ``limits``, event grid (start, h, _, sub), chunking (first,
    growth, largest), clock, the drum's shaft rows, the telemetry's constants."""
    mdl, o = model, output_index
    start, h, _, sub = grid_origin
    first_points, growth, max_points = chunking
    S, B = mdl.m - 1, len(mdl.brakes)
    kk, consts, brake_bodies, motor, own = telemetry_constants
    return RunConstants(
        poly5=poly5, block=block, start=float(start), h=float(h), sub=int(sub),
        event_step=float(event_step), first_points=first_points, growth=growth,
        max_points=max_points, xtol=xtol, simultaneous=simultaneous,
        sample_start=sample_start, dt=dt, i_int=int(mdl.iint), first_power=S + 2 + B,
        n_shafts=S, ig=float(mdl.i_g),
        tel_idx=np.array([o["q"].start, o["q"].stop, o["w"].start, o["w"].stop, o["vq"],
                          o["delta"], o["Nd_a"], o["moment"]], dtype=np.int64),
        r=float(mdl.r), eta=float(mdl.eta), shaft_q=shaft_q, shaft_w=shaft_w,
        twist=twist_to_angle, codes=brake_codes, kk=kk, consts=consts,
        brake_bodies=brake_bodies, motor=motor, own=own,
        shaft_limit=float(limits.shaft_torque_Nm), rope_limit=float(limits.rope_force_N),
        speed_limit=float(limits.overspeed_rad_s))


# pack_segment builds its tuple by position (a keyword NamedTuple costs ~5 us a segment):
# in this order, checked against SegmentInputs' fields here, at import
_SEGMENT_ORDER = ("t0", "t_seg", "j_seg", "next_sample", "want", "judge", "x0", "b0", "b1",
                  "sign", "P", "theta5_0", "work0", "state", "cap", "cap_slope", "hook_const",
                  "phase_code", "drum_state", "offsets", "row0", "failed")
if SegmentInputs._fields != _SEGMENT_ORDER:  # pragma: no cover
    raise ImportError("boundary.pack_segment does not build SegmentInputs' fields in order")


def brake_arrays(brake_bodies, state: dict, caps: dict) -> tuple:
    """Per brake (of ``brake_bodies``): its slip state, capacity and slope as float arrays
    (B,) each, from the friction bodies' slip states and (capacity, slope) by body (0 where
    a body has none: a failed brake), as the kernels take them (SegmentInputs' state, cap,
    cap_slope; kernels.brake_columns)."""
    n = len(brake_bodies)
    cap, slope = np.zeros(n), np.zeros(n)
    for ib, body in enumerate(brake_bodies):
        cs = caps.get(body)
        if cs is not None:
            cap[ib], slope[ib] = cs
    states = np.array([state.get(body, 0) for body in brake_bodies], dtype=float)
    return states, cap, slope


def pack_segment(*, t0: float, t_seg: float, j_seg: int, next_sample: int, want: bool,
                 judge: bool, x0: np.ndarray, forcing: tuple, sign: np.ndarray,
                 P: np.ndarray, theta5_0: float, work0: np.ndarray, per_brake: tuple,
                 hook_const: float, phase_code: int, drum_state: float, offsets: np.ndarray,
                 row0: int, failed: np.ndarray) -> tuple:
    """A segment's SegmentInputs, as the plain tuple kernels.run_segment takes
    (``per_brake``: brake_arrays)."""
    b0, b1 = forcing
    states, cap, slope = per_brake
    return (t0, t_seg, j_seg, next_sample, want, judge, x0, b0, b1, sign, P, float(theta5_0),
            work0, states, cap, slope, float(hook_const), int(phase_code), float(drum_state),
            offsets, row0, failed)  # (_SEGMENT_ORDER)
