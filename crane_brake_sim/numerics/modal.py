"""Exact solution of a linear time-invariant system with polynomial forcing.

    x'(tau) = A x + b0 + b1 tau,        x(0) = x0,        x: (N,)

is solved in the eigenbasis of A (A = V diag(lam) V^-1, z = V^-1 x):

    z_k(tau) = z0_k e^{lam_k tau} + beta0_k tau phi_1(lam_k tau) + beta1_k tau^2 phi_2(lam_k tau)

with phi_j(s) = sum_i s^i / (i + j)!. Repeated integrals of the solution (used for the
drum angle and the brakes' friction work) follow from the same formula with the phi index
raised. For eigenvalues away from zero the closed form
z = e^{lam tau} (z0 - p0) + p0 + p1 tau (particular polynomial solution p) is used; at
zero (the drivetrain's rigid-body mode, |lam| < 1e-6 1/s, zero to round-off) the limit
phi_j(0) = 1/j! makes it a polynomial, so both the stiff girder modes (lam ~ -7e4 1/s)
and the rigid mode are exact for any step.

Only one eigenvalue of each complex-conjugate pair is kept and its contribution doubled,
which halves the work: every quantity computed here is real.

The solution can be evaluated on a whole vector of times at once, which is what makes
the simulation fast: between two events nothing is stepped.
"""
from __future__ import annotations

from bisect import bisect_left

import numpy as np
import scipy.linalg
import scipy.linalg.lapack

from . import kernels
from .tolerances import EXPONENT_FLOOR

_ZERO_EIGENVALUE = 1e-6  # 1/s: modes this slow (the rigid-body mode) use the phi series


class DefectiveSystemError(RuntimeError):
    """The system matrix has no well-conditioned eigenbasis."""


def _inverse(R: np.ndarray) -> np.ndarray:
    """R^-1 by LAPACK's LU (dgetrf, dgetri) directly: numpy's inv adds as much again in
    checks and dispatch for a matrix this small."""
    lu, piv, info = scipy.linalg.lapack.dgetrf(R)
    if info == 0:
        inv, info = scipy.linalg.lapack.dgetri(lu, piv)
    if info != 0:
        raise DefectiveSystemError(f"eigenvector matrix is singular (LAPACK info = {info})")
    return inv


class ModalSystem:
    """Eigendecomposition of one system matrix A, (N, N)."""

    def __init__(self, A: np.ndarray, max_condition: float = 1e10):
        # LAPACK dgeev directly: real eigenvector matrix R whose column pairs (u, w) hold
        # the complex pair u +- i w. With V = R T (T = [[1, 1], [i, -i]] per pair) the
        # representative rows of V^-1 are (r_u - i r_w) / 2, so only R is inverted (real).
        wr, wi, _, R, info = scipy.linalg.lapack.dgeev(np.asarray(A, dtype=float),
                                                       compute_vl=0, compute_vr=1)
        if info != 0:
            raise DefectiveSystemError(f"LAPACK dgeev failed (info = {info})")
        Rinv = _inverse(R)
        # 1-norm condition number (LAPACK dlange: the largest column sum of |.|)
        lange = scipy.linalg.lapack.dlange
        cond = float(lange("1", R) * lange("1", Rinv))
        if not np.isfinite(cond) or cond > max_condition:
            raise DefectiveSystemError(f"eigenvector condition number {cond:.3g}")
        # representatives: the real eigenvalues and the first (Im > 0) of each pair,
        # which LAPACK stores next to its conjugate
        mirrored = wi[1:] == -wi[:-1]  # entry i: wi[i + 1] is the conjugate of wi[i]
        if ((wi[:-1] > 0.0) & ~mirrored).any() or wi[-1] > 0.0 \
                or ((wi[1:] < 0.0) & ~mirrored).any() or wi[0] < 0.0:
            raise DefectiveSystemError("eigenvalues are not in conjugate pairs")
        reps = np.flatnonzero(wi >= 0.0)  # columns of R kept
        pair = wi[reps] > 0.0  # which of them are the first of a pair
        lam = wr[reps] + 1j * wi[reps]
        V = R[:, reps].astype(complex)
        Vinv = Rinv[reps].astype(complex)
        j = reps[pair]
        V[:, pair] = 2.0 * (R[:, j] + 1j * R[:, j + 1])  # weight 2 for the pair
        Vinv[pair] = 0.5 * (Rinv[j] - 1j * Rinv[j + 1])
        self.A = A
        self.lam = lam            # (M,) representatives: real ones and Im > 0 of each pair
        self.zero = np.abs(lam) < _ZERO_EIGENVALUE  # (M,) the rigid-body mode(s): lam = 0
        self.zero_index = np.flatnonzero(self.zero).tolist()
        self.zero_array = np.flatnonzero(self.zero).astype(np.intp)  # (the kernels')
        self.inv = np.where(self.zero, 0.0, 1.0 / np.where(self.zero, 1.0, lam))  # 1/lam, 0 at zero
        self.V = V                # (N, M): x = Re(V z)
        self.Vinv = Vinv          # (M, N): z = Vinv x
        self.condition = cond

    def project(self, x: np.ndarray) -> np.ndarray:
        return self.Vinv @ x

    def rows(self, U: np.ndarray) -> np.ndarray:
        """Modal coefficients of real functionals u . x, U: (F, N) -> (F, M) complex."""
        return U @ self.V


class ProgramTemplate:
    """Which functionals of a ModalSystem's solution to evaluate, at which integral level.

    For eigenvalues away from zero every integral level is a combination of the same
    exponentials plus a polynomial in tau:

        int^k z = c e^{lam tau} / lam^k + (polynomial of degree k + 1),

    so all requests share one matrix of exponentials E (M, K) and one product with
    coefficients c_m T_mf, plus a small product with the basis tau^j / j! (j = 0..4).
    T depends only on the system and the requests (built once per friction/rope mode);
    :meth:`bind` adds a segment's start state and forcing. Eigenvalues below 1e-6 1/s
    are the drivetrain's rigid-body mode, zero to round-off, and are taken as exactly
    zero: their part is a polynomial.

    The modes away from zero are kept in one complex array, the real ones first, each
    group ordered from the slowest decay to the fastest: the modes still alive on a grid
    (Program._live) are then a prefix of each group, found by bisection, and the rows
    of the evaluation matrix are [basis (5); Re e^{lam tau} of every mode; Im of the
    complex ones].
    """

    def __init__(self, system: ModalSystem, requests):
        """``requests``: a list whose items are ``(W, level)`` or a list of ``(W, level)``
        terms summed into the same outputs; W: (F_i, M) modal rows (:meth:`ModalSystem.rows`),
        level: number of time integrals from 0 to tau (0, 1 or 2)."""
        self.system = system
        items = [[r] if isinstance(r, tuple) else list(r) for r in requests]
        self.sizes = [terms[0][0].shape[0] for terms in items]
        F, M = sum(self.sizes), system.lam.size
        A = np.zeros((3, F, M), dtype=complex)  # the rows of each level
        col = 0
        for terms, n in zip(items, self.sizes):
            for W, level in terms:
                if level not in (0, 1, 2):
                    raise ValueError("level must be 0, 1 or 2")
                A[level, col:col + n] += W
            col += n
        self.F = F
        self._A = A.reshape(3 * F, M)
        lam, inv, nz = system.lam, system.inv, ~system.zero
        T = (A[0] * nz + A[1] * inv + A[2] * (inv * inv)).T  # (M, F)
        real = np.flatnonzero((lam.imag == 0.0) & nz)
        cplx = np.flatnonzero((lam.imag != 0.0) & nz)
        real = real[np.argsort(-lam.real[real], kind="stable")]  # slowest decay first
        cplx = cplx[np.argsort(-lam.real[cplx], kind="stable")]
        self.order = np.concatenate([real, cplx])  # the modes away from zero, as stored
        self.nr, self.nc = real.size, cplx.size
        self.lam = lam[self.order]
        self._T = T[self.order]
        # a mode of decay rate -Re lam is alive on a grid starting at t0 >= 0 while
        # -Re lam t0 < 80: its rank in the group by bisection of these rates
        rate = -self.lam.real
        self._rates_r = rate[:self.nr].tolist()
        self._rates_c = rate[self.nr:].tolist()
        self._rate_arrays = (np.ascontiguousarray(rate[:self.nr]),
                             np.ascontiguousarray(rate[self.nr:]))  # (the kernels')
        self.offsets = [0]
        for n in self.sizes:
            self.offsets.append(self.offsets[-1] + n)
        self._offsets: dict = {}  # h -> block offsets e^{lam j h} of every mode
        self._no_offsets = np.ones((self.lam.size, BLOCK), dtype=complex)  # (kernel, n = 0)
        self._shared = None  # (shared_columns, when first needed)

    @property
    def level_rows(self) -> np.ndarray:
        """The requests' modal rows of every integral level, (3 F, M) (read only)."""
        return self._A

    @property
    def coefficients(self) -> np.ndarray:
        """The exponentials' coefficients T (M, F), in the stored order of the modes."""
        return self._T

    @property
    def rate_arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """The decay rates -Re lam of the real modes and of the complex ones (stored order)."""
        return self._rate_arrays

    @property
    def shared_columns(self) -> np.ndarray:
        """kernels.eval_grid's ``shared``: the requests whose exponential parts are others'
        times a real factor (kernels.shared_columns)."""
        if self._shared is None:
            self._shared = kernels.shared_columns(np.ascontiguousarray(self._T),
                                                  _SHARED_TOLERANCE)
        return self._shared

    def block_offsets(self, h: float) -> np.ndarray:
        """The blocked evaluation's in-block exponentials e^{lam j h} of every mode for
        grid step h (the value of h as computed from a grid; kept, as every segment of
        this mode on the event grid has the same few values), (M, BLOCK) complex."""
        off = self._offsets.get(h)
        if off is None:
            if len(self._offsets) >= 16:
                self._offsets.clear()
            off = self._offsets[h] = _block_offsets(self.lam, h)
        return off

    def bind(self, seg: "Segment", scale: np.ndarray | None = None,
             poly: np.ndarray | None = None) -> "Program":
        """The Program of one segment. ``scale`` (F,) multiplies each output, and ``poly``
        (F, 3) coefficients of 1, tau, tau^2 are then added to them (None: neither)."""
        return Program(self, seg, scale, poly)


# The polynomial part of the solution on the basis tau^j / j! (j = 0..4) from the seven
# per-mode coefficient columns of Program (p0, p1, c / lam, c / lam^2, and z0, beta0, beta1
# of the modes at zero) at each integral level: POLY[j, level, column]. p is the
# particular solution, -c / lam^k the exponential's constant of integration; a mode at
# zero (to round-off) is z0 + beta0 tau + beta1 tau^2 / 2, integrated.
POLY = np.zeros((5, 3, 7))
POLY[0, 0, 0], POLY[0, 1, 2], POLY[0, 2, 3] = 1.0, -1.0, -1.0
POLY[1, 0, 1], POLY[1, 1, 0], POLY[1, 2, 2] = 1.0, 1.0, -1.0
POLY[2, 1, 1], POLY[2, 2, 0] = 1.0, 1.0
POLY[3, 2, 1] = 1.0
for _level in range(3):
    for _k in range(3):
        POLY[_level + _k, _level, 4 + _k] += 1.0


class Program:
    """The requests of a :class:`ProgramTemplate` on one Segment, evaluated on time grids."""

    def __init__(self, template: ProgramTemplate, seg: "Segment", scale=None, extra=None):
        tp, sys_ = template, seg.system
        self.template = tp
        F = tp.F
        self._stacked = kernels.bind_stacked(
            tp._A, POLY, tp._T, tp.order, tp.nr, seg.c, seg.p0, seg.p1, sys_.inv, sys_.zero,
            seg.z0, seg.beta0, seg.beta1, np.ones(F) if scale is None else scale,
            np.zeros((F, 3)) if extra is None else extra)

    @property
    def stacked(self) -> np.ndarray:
        """The program's coefficients of every request's rows (basis, Re, Im parts)."""
        return self._stacked

    @classmethod
    def from_stacked(cls, template: ProgramTemplate, stacked: np.ndarray) -> "Program":
        """The Program whose stacked coefficients (as __init__'s) were computed elsewhere
        (kernels.run_segment)."""
        program = cls.__new__(cls)
        program.template, program._stacked = template, stacked
        return program

    def __call__(self, tau: np.ndarray, step: float | None = None) -> list[np.ndarray]:
        """The requested functionals at times ``tau`` (K,): a list of (K, F_i) arrays.

        ``step``: the caller's grid step where it knows tau[:-1] to be evenly spaced by it
        (an event grid, whose last point is the chunk's end): only the last step is then
        checked, and the blocked evaluation uses the in-block offsets of that exact step,
        one set per mode and step, instead of a step estimated from tau (which differs by
        a rounding from grid to grid)."""
        tau = np.ascontiguousarray(tau, dtype=float)
        K = tau.size
        tp = self.template
        lam, S = tp.lam, self._stacked
        # (an event grid, step given, is increasing: its first time is the earliest)
        t_min = (tau[0] if step is not None else tau.min()) if K else 0.0
        lr, lc = self._live(float(t_min)) if K else (tp.nr, tp.nc)
        n = _uniform_prefix(tau) if step is None else _uniform_grid_prefix(tau, step)
        off = tp._no_offsets if not n else tp.block_offsets(
            (tau[BLOCK] - tau[0]) / BLOCK if step is None else step)
        out = kernels.eval_grid(S, lam, tp.nr, lr, lc, tau, n, off, BLOCK, tp.shared_columns)
        o = tp.offsets
        return [out[o[i]:o[i + 1]].T for i in range(len(o) - 1)]
    def _live(self, t0: float) -> tuple[int, int]:
        """How many real and complex modes (the first of each group) are above e^-80
        (1.8e-35 of their value at tau = 0) somewhere on a grid whose earliest time is t0:
        the stiff girder modes, after a few milliseconds, cost nothing in later chunks.
        A decaying mode is largest at t0, a growing one is never left out, and a grid
        that starts at or before zero keeps every mode."""
        tp = self.template
        if t0 <= 0.0:
            return tp.nr, tp.nc
        limit = -_DECAYED / t0  # alive: decay rate below this
        return bisect_left(tp._rates_r, limit), bisect_left(tp._rates_c, limit)

    def scan(self, start: float, h: float, j_seg: int, t0: float, t_from: float, t_to: float,
             events: int, prev: np.ndarray):
        """kernels.scan_chunk of this program: the event grid of step h in (t_from, t_to]
        (clock times and tau, simulator._grid), the requests there (as :meth:`__call__`)
        and the first upward zero crossing of request ``events`` after ``prev``; the grid
        index of the first point."""
        tp = self.template
        o = tp.offsets
        grid, tau, out, first, cols, j0 = kernels.scan_chunk(
            self._stacked, tp.lam, tp.nr, *tp._rate_arrays, tp.block_offsets(h), BLOCK,
            start, h, j_seg, t0, t_from, t_to, o[events], o[events + 1], prev,
            tp.shared_columns)
        return grid, tau, [out[o[i]:o[i + 1]].T for i in range(len(o) - 1)], first, cols, j0

    def scan_segment(self, start: float, h: float, j_seg: int, sub: int, t0: float,
                     t_seg: float, chunks: tuple, events: int, at_start: tuple, roots: tuple,
                     samples: tuple, quantities: tuple):
        """kernels.scan_segment of this program: a segment's chunk loop in one call. The
        event grid start + h j (j_seg: the segment's first point; a sample every ``sub``
        points) from t0 to t_seg; ``chunks``: (grid step, first points, growth, most
        points); the event functions: request ``events``, at t0 from ``at_start`` (R0,
        kept start state, sign, polynomial parts: SegmentPlan.events_at); ``roots``:
        (xtol, simultaneous); ``samples``: (first sample's time, interval, next sample);
        ``quantities``: (wanted, first quantity row, how many, first power column, and
        the brakes' slip directions, capacities and slopes)."""
        tp = self.template
        o = tp.offsets
        (status, tau_e, hit, t_new, times, s_tau, s_out, next_sample, g_tau,
         g_Q) = kernels.scan_segment(
            self._stacked, tp.lam, tp.nr, *tp._rate_arrays, tp.block_offsets(h), BLOCK, start,
            h, j_seg, sub, t0, t_seg, *chunks, o[events], o[events + 1], *at_start, *roots,
            *samples, *quantities, tp.shared_columns)
        # (the kernel's sample outputs are the first columns of its buffer: those alone,
        # contiguous, as the kernels they go on to take them)
        s_out = np.ascontiguousarray(s_out[:, :times.size])
        return status, tau_e, hit, t_new, times, s_tau, s_out, next_sample, g_tau, g_Q

    def column_root(self, request: int, col: int, a: float, b: float, fa: float,
                    fb: float, xtol: float) -> float:
        """The kernel's events.locate_root of output ``col`` of request ``request``, with
        f(a) = fa <= 0 < f(b) = fb (kernels.column_root)."""
        tp = self.template
        S = np.ascontiguousarray(self._stacked[:, tp.offsets[request] + col])
        return kernels.column_root(S, tp.lam, tp.nr, float(a), float(b), float(fa),
                                   float(fb), xtol)

    def point_function(self, request: int, cols=None):
        """f(tau) -> (values, time derivatives) of request ``request``'s outputs ``cols``
        (default all) at one time: the fast path for root finding."""
        tp = self.template
        o = tp.offsets
        idx = np.arange(o[request], o[request + 1])
        S = np.ascontiguousarray(self._stacked[:, idx if cols is None else idx[cols]])
        lam, nr, m = tp.lam, tp.nr, tp.nr + tp.nc
        row = np.zeros((2, S.shape[0]))

        def f(tau: float):
            t2 = tau * tau / 2.0
            row[0, :5] = (1.0, tau, t2, t2 * tau / 3.0, t2 * t2 / 6.0)
            row[1, 1:5] = (1.0, tau, t2, t2 * tau / 3.0)
            e = np.exp(lam * tau)
            le = lam * e
            row[0, 5:5 + m] = e.real
            row[0, 5 + m:] = e.imag[nr:]
            row[1, 5:5 + m] = le.real
            row[1, 5 + m:] = le.imag[nr:]
            v = row @ S
            return v[0], v[1]

        return f


# Exponents are floored at EXPONENT_FLOOR (e^-287 ~ 1e-125): every exponential, and every
# product of two in the blocked evaluation, stays above 1e-250, so no denormal (slow on x86)
# is formed here or in the product with the coefficients. The error is below 1e-125 of a
# coefficient: nothing a double carries next to the other terms.
_DECAYED = -80.0  # exponent below which a mode is left out of a whole grid
# Points per block of the blocked exponentials: fixed (not sqrt(n), which would cost about
# as much) so that a grid's values do not depend on its length: a chunk cut shorter gives
# the same numbers where it overlaps.
BLOCK = 64
_BLOCKED_MIN_POINTS = 2 * BLOCK
def _uniform_prefix(tau: np.ndarray) -> int:
    """Length of the evenly spaced prefix of tau (the event grids end with one odd point),
    0 if too short to gain from the blocked evaluation."""
    K = tau.size
    if K < _BLOCKED_MIN_POINTS:
        return 0
    d = tau[1:] - tau[:-1]
    h = d[0]
    d -= h
    off = np.abs(d, out=d) > 1e-9 * abs(h)
    first = int(off.argmax())  # the first uneven step, or 0 if none
    n = first + 1 if off[first] else K
    return n if n >= _BLOCKED_MIN_POINTS else 0


def _uniform_grid_prefix(tau: np.ndarray, step: float) -> int:
    """:func:`_uniform_prefix` of an event grid of step ``step``, whose points but the
    last are evenly spaced (to round-off): only the last step is checked. The last point,
    where it falls on the grid (a chunk that ends at a sample instant), is in the prefix,
    so that the values there do not depend on where a chunk ends (kernels.scan_chunk)."""
    K = tau.size
    if K < _BLOCKED_MIN_POINTS:
        return 0
    n = K if abs((tau[-1] - tau[-2]) - step) <= 1e-9 * step else K - 1
    return n if n >= _BLOCKED_MIN_POINTS else 0


def _floored_exp(s: np.ndarray) -> np.ndarray:
    if s.dtype.kind == "c":
        np.maximum(s.real, EXPONENT_FLOOR, out=s.real)
    else:
        np.maximum(s, EXPONENT_FLOOR, out=s)
    return np.exp(s, out=s)


def _block_offsets(lam: np.ndarray, h: float) -> np.ndarray:
    """e^{lam j h}, j = 0 .. BLOCK - 1 (floored): (M, BLOCK)."""
    return _floored_exp(lam[:, None] * (h * np.arange(BLOCK)))


# Columns of T whose exponential parts are one another's times a real factor to this
# (relative to each column's largest entry) share one row of kernels.eval_grid's product.
# A shared row is then off by at most twice this times the column's largest entry times
# the largest modal amplitude; the multiples of the shipped cranes (a torque and its
# twist, a drum's speed and the motor's) agree to 4e-15; columns that are not (but for
# a complex ratio: one mode's quantity and its rate) differ by 6e-3 or more.
_SHARED_TOLERANCE = 1e-13


class Segment:
    """x(tau) of one ModalSystem from x0 under forcing b0 + b1 tau."""

    def __init__(self, system: ModalSystem, x0: np.ndarray, b0: np.ndarray, b1: np.ndarray):
        self.system = system
        # z0, beta0, beta1: x0, b0, b1 projected; p0 + p1 tau the particular solution (0 at
        # the zero modes), c = z0 - p0 (kernels.project_segment)
        (self.z0, self.beta0, self.beta1, self.p0, self.p1,
         self.c) = kernels.project_segment(system.Vinv, system.inv, x0, b0, b1)

    @classmethod
    def from_coefficients(cls, system: ModalSystem, coef: np.ndarray) -> "Segment":
        """The Segment whose rows z0, beta0, beta1, p0, p1, c (coef, (6, M)) were computed
        elsewhere (kernels.run_segment)."""
        seg = cls.__new__(cls)
        seg.system = system
        seg.z0, seg.beta0, seg.beta1, seg.p0, seg.p1, seg.c = coef
        return seg

    def evaluate(self, tau: np.ndarray, W: np.ndarray, level: int = 0) -> np.ndarray:
        """Real values of modal functionals W (F, M) at times tau (K,) -> (K, F).

        ``level`` = number of time integrals from 0 to tau (0: the functional itself).
        """
        return self.evaluate_many(tau, [(W, level)])[0]

    def evaluate_many(self, tau: np.ndarray, requests) -> list[np.ndarray]:
        """Several ``(W, level)`` requests at the same times; see :class:`ProgramTemplate`."""
        return self.program(requests)(tau)

    def program(self, requests) -> "Program":
        return ProgramTemplate(self.system, requests).bind(self)

    def state(self, tau: np.ndarray) -> np.ndarray:
        """x(tau), (K, N)."""
        return self.evaluate(tau, self.system.V)
