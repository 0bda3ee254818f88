"""The numerical tolerances and limits of the numerics core, each defined once.

Clock times are absolute (a node's clock reads hours), so whether two instants are the same
is decided relative to the clock value (:func:`time_tolerance`), never by an absolute
epsilon below the float spacing there (1e-15 s is below it from t = 16 s on). Times since a
segment's start (tau) are computed from small numbers and compared as they are.
"""
from __future__ import annotations

import numpy as np

EIGHT_EPS = 8.0 * float(np.finfo(float).eps)  # a few roundings of a clock value, relative

# Exponents are floored at -287 (e^-287 ~ 1e-125): every exponential, and every product of
# two of them, stays a normal float (modal.py, kernels.py)
EXPONENT_FLOOR = -287.0

ROOT_XTOL = 1e-12    # s: event roots are located to this (events.py, kernels.column_root)
SIMULTANEOUS = 1e-10  # s: events closer than this are handled together

# the scan of a segment's event grid (scan.py, kernels.scan_segment)
CHUNK_POINTS = 4000       # grid points evaluated at once, at most
FIRST_CHUNK_POINTS = 32   # a segment starts with this many grid points (most are short) ...
CHUNK_GROWTH = 4          # ... and grows by this factor while no event shows up


def time_tolerance(t: float) -> float:
    """How far apart two clock times near t may be and still be the same instant: 1e-12 s,
    or a few roundings of t where the clock reads more than about 500 s (a long node run)."""
    return 1e-12 + EIGHT_EPS * abs(t)
