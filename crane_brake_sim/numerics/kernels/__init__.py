"""Compiled kernels of the segment loop's hottest numerics, written once, compiled two ways.

A braking run is tens of segments of constant mode, and each segment made a few hundred
small numpy calls, so the run's time was mostly call overhead, not arithmetic. Each kernel
does in one compiled call what was a dozen or more numpy calls: a segment's whole chunk
loop (scan_segment), a segment's projection onto the modes and its program coefficients, a
taut segment's end (finish_segment), its telemetry written into the run's arrays
(telemetry_into), the outcome limits, and the grid extrema and the refinement and settling
of the extremum candidates (refine_candidates); run_segment does a whole taut segment.
They are the model's one implementation of these numerics (numba is required to build
them); the Python modules of numerics/ around them orchestrate.

The kernels are grouped by concern: evaluation.py (the closed form on grids and at
instants), extrema.py (the exact extrema), segment.py (one segment's loop, end, samples,
friction states, and a whole taut segment); jit.py's ``compiled`` decorates and records
them, warmup.py calls each on small inputs of the model's types, constants.py holds the
constants the callers use.

How they are compiled (CRANE_BRAKE_SIM_KERNELS chooses; docs/numerics.md):

- ``aot`` (the default): one extension module compiled ahead of time by numba.pycc
  (build.py) from the same source, kept in the user's cache (cache.py) and loaded without
  importing numba (about 0.05 s, where importing numba and loading its cached JIT kernels
  takes about 1 s of a single CLI run). Built at first use when missing (a subprocess,
  under a file lock), or ahead of time by ``python -m crane_brake_sim.numerics.kernels.build``
  (tools/install.sh runs it). Where the build fails (no C compiler, a numba without pycc)
  a warning names why, once, and the JIT kernels are used.
- ``jit``: numba's JIT with its disk cache (cache=True), in each process.

The kernels are this package's attributes (``kernels.eval_grid``), bound at first use to the
chosen implementation; :func:`use` switches it (the tests compare both).
"""
from __future__ import annotations

import os
import subprocess
import sys
import warnings
from pathlib import Path

from . import cache
from .constants import REVERSE, SLIP, STICK  # noqa: F401 - (the callers use kernels.SLIP ...)

CHOICES = ("aot", "jit")
_choice = os.environ.get("CRANE_BRAKE_SIM_KERNELS", "").strip().lower() or "aot"
if _choice not in CHOICES:
    warnings.warn(f"crane_brake_sim: CRANE_BRAKE_SIM_KERNELS={_choice!r} is not one of "
                  f"{', '.join(CHOICES)}; using aot", RuntimeWarning, stacklevel=2)
    _choice = "aot"
if _choice == "aot" and os.environ.get("NUMBA_DISABLE_JIT", "0") not in ("", "0"):
    _choice = "jit"  # (numba's pure-Python debugging: the kernels run as Python)
_SUBMODULES = {path.stem for path in Path(__file__).parent.glob("*.py")}

_implementation = None  # the loaded kernels: the compiled module, or jit.KERNELS's namespace
_kind = None            # "aot" or "jit": how they were compiled
_bound: set[str] = set()  # the kernel names bound as this package's attributes
_warm = False


def warm_up() -> None:
    """Load every kernel now (the compiled module, or numba's JIT kernels compiled or loaded
    from its cache on small inputs), so that the first braking segment does not wait for it.
    Once per process; a kernel that cannot be loaded raises."""
    global _warm
    if _warm:
        return
    _compile_all()
    _warm = True


def _compile_all() -> None:
    if _implementation is None:
        _load()


def kind() -> str | None:
    """How the loaded kernels were compiled: "aot", "jit", or None (not loaded yet)."""
    return _kind


def use(how: str) -> str | None:
    """Load the kernels compiled ``how`` ("aot" or "jit"; "aot" falls back to "jit" with a
    warning where it cannot be built) and bind them; returns the previous kind."""
    global _choice, _warm
    if how not in ("aot", "jit"):
        raise ValueError(f"kernels.use: {how!r} is not 'aot' or 'jit'")
    previous = _kind
    _choice = how
    _load()
    _warm = True
    return previous


def _load() -> None:
    if _choice == "aot":
        module, why = _load_compiled()
        if module is not None:
            _bind(module, "aot")
            return
        warnings.warn(f"crane_brake_sim: the ahead-of-time kernels are not available ({why}); "
                      "using numba's JIT kernels (CRANE_BRAKE_SIM_KERNELS=jit chooses them "
                      "without trying)", RuntimeWarning, stacklevel=3)
    from types import SimpleNamespace

    from . import jit, warmup
    warmup.compile_all()
    _bind(SimpleNamespace(**jit.KERNELS), "jit")


def _bind(implementation, how: str) -> None:
    global _implementation, _kind
    for name in _bound:
        globals().pop(name, None)
    _bound.clear()
    _implementation, _kind = implementation, how


def _load_compiled():
    """(the compiled module, None), or (None, why not): built first where missing or stale."""
    root = cache.cache_root()
    key = cache.cache_key()
    directory = root / key
    why = cache.problem(directory, key)
    failed = root / f"{key}.failed"  # (a build that failed is not retried by every process)
    if why is not None and failed.is_file():
        return None, (f"its build failed before: {failed.read_text(errors='replace').strip()}; "
                      f"`python -m {__name__}.build` tries again")
    if why is not None:
        # (this very package first on the child's path: the one whose key is wanted)
        here = str(Path(__file__).resolve().parents[3])
        env = dict(os.environ, PYTHONPATH=os.pathsep.join(
            [here] + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p]))
        build = subprocess.run([sys.executable, "-m", f"{__name__}.build", "--cache", str(root)],
                               capture_output=True, text=True, check=False, env=env)
        if build.returncode != 0:
            last = (build.stderr.strip().splitlines() or ["no message"])[-1]
            try:
                failed.write_text(last + "\n", encoding="utf-8")
            except OSError:
                pass
            return None, f"its build failed: {last}"
        why = cache.problem(directory, key)
        if why is not None:
            return None, f"the built module is not loadable: {why}"
    try:
        return cache.load(directory), None
    except ImportError as exc:
        return None, f"the built module does not import: {exc}"


def __getattr__(name: str):
    """A kernel, bound at first use from the loaded implementation (PEP 562)."""
    if name.startswith("__") or name in _SUBMODULES:  # (a submodule not imported yet)
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    if name == "numba":  # (the version the benchmarks report: imports numba)
        import numba
        return numba
    if _implementation is None:
        _load()
    try:
        kernel = getattr(_implementation, name)
    except AttributeError:
        hint = (" (not in the module compiled ahead of time: a kernel must be called by "
                "warmup.compile_all to be exported)" if _kind == "aot" else "")
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}{hint}") from None
    globals()[name] = kernel
    _bound.add(name)
    return kernel
