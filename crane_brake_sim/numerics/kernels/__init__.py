"""Compiled kernels (numba) of the segment loop's hottest numerics, where numba is installed.

A braking run is tens of segments of constant mode, and each segment made a few hundred
small numpy calls, so the run's time was mostly call overhead, not arithmetic. Each kernel
here does in one compiled call what was a dozen or more numpy calls: a segment's whole chunk
loop (scan_segment: each chunk of the event grid evaluated in closed form, its first
upward zero crossing and the crossing's roots, the grid quantities and the samples), a
segment's projection onto the modes and its program coefficients, a taut segment's end
(finish_segment: end state, values and slopes at its ends, its extrema), its telemetry
written into the run's arrays (telemetry_into), the outcome limits, and the grid extrema
and the refinement and settling of the extremum candidates of an advance_to
(refine_candidates). They are the model's one implementation of these numerics (numba
is required); the Python modules of numerics/ around them orchestrate.

The kernels are grouped by concern: evaluation.py (the closed form on grids and at
instants), extrema.py (the exact extrema), segment.py (one segment's loop, end, samples,
friction states, and a whole taut segment); jit.py compiles them, warmup.py loads them.

numba is required (jit.py: without it the import fails with what to install). Compiled
code is cached on disk (numba's cache=True, next to the modules or in the user's cache directory),
so only the first process after an install compiles; :func:`warm_up` loads the kernels
before a time-critical first use (the simulator's constructor and the node's look-ahead
child call it).
"""
from __future__ import annotations

from . import warmup
from .evaluation import (bind_stacked, column_root, eval_grid, first_crossing,
                         modal_point, point_values, project_segment, scan_chunk, shared_columns)
from .extrema import (end_values, grid_extrema, pack_brackets, quantities_into,
                      refine_candidates, segment_extrema, settle_candidates)
from .jit import numba  # (kernels.numba: the version the benchmarks report)
from .segment import (REVERSE, SLIP, STICK, end_state, finish_segment,
                      resolve_friction, run_segment, scan_segment, telemetry_into,
                      within_limits)

__all__ = ["REVERSE", "numba", "SLIP", "STICK", "bind_stacked", "column_root",
           "end_state", "end_values", "eval_grid", "finish_segment", "first_crossing",
           "grid_extrema", "modal_point", "pack_brackets", "point_values", "project_segment",
           "quantities_into", "refine_candidates", "resolve_friction", "run_segment",
           "scan_chunk", "scan_segment", "segment_extrema", "settle_candidates",
           "shared_columns", "telemetry_into", "warm_up", "within_limits"]

_warm = False


def warm_up() -> None:
    """Compile (or load from the cache) every kernel now, on small inputs of the types the
    model passes, so that the first braking segment does not wait for it: about 0.3 s from
    the cache, several seconds the first time after an install. Once per process."""
    global _warm
    if _warm:
        return
    _compile_all()
    _warm = True


def _compile_all() -> None:
    warmup.compile_all()
