"""The compiler of the kernels: numba's njit with its disk cache, where numba is installed.

numba is optional (``pip install numba``; rosdep has no key for it on Ubuntu 24.04, Jazzy's
platform): without it, or with CRANE_BRAKE_SIM_KERNELS=numpy in the environment,
``AVAILABLE`` is False and :func:`compiled` returns the function as it is (the callers
then use their numpy code).
"""
from __future__ import annotations

import os

try:  # optional dependency
    if os.environ.get("CRANE_BRAKE_SIM_KERNELS", "").lower() == "numpy":
        raise ImportError("numpy path chosen by CRANE_BRAKE_SIM_KERNELS")
    import numba
except ImportError:  # pragma: no cover - depends on the installation
    numba = None

AVAILABLE = numba is not None


def compiled(func):
    """``func`` compiled by numba (cached on disk: next to the module or in the user's cache
    directory), or as it is without numba."""
    if numba is None:
        return func
    try:
        return numba.njit(cache=True, nogil=True, error_model="numpy")(func)
    except RuntimeError:  # no writable cache directory at all: compile in each process
        return numba.njit(nogil=True, error_model="numpy")(func)
