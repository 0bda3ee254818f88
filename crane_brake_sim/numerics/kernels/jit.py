"""The kernels' decorator: numba's njit with its disk cache, and the registry of the kernels.

Every kernel is written once, in evaluation.py, extrema.py and segment.py, and decorated
with :func:`compiled`, which records it in :data:`KERNELS`. The same source is compiled two
ways (kernels/__init__.py chooses): ahead of time into one extension module (build.py takes
the kernels and their signatures from this registry after warmup.compile_all), or just in
time by numba in each process (its disk cache makes that a load, about 0.7 s, after the first
process). Importing this module imports numba (0.3 s): the ahead-of-time module loads
without it.

numba is on PyPI (``pip install numba``); rosdep has no key for it on Ubuntu 24.04, Jazzy's
platform. With CRANE_BRAKE_SIM_KERNELS=numpy in the environment (the numpy path, until it is
removed) ``AVAILABLE`` is False and :func:`compiled` returns the function as it is.
"""
from __future__ import annotations

import os

try:  # (numba is needed for the kernels; without it the callers' numpy code runs)
    if os.environ.get("CRANE_BRAKE_SIM_KERNELS", "").lower() == "numpy":
        raise ImportError("numpy path chosen by CRANE_BRAKE_SIM_KERNELS")
    import numba
except ImportError:  # pragma: no cover - depends on the installation
    numba = None

AVAILABLE = numba is not None

# the njit flags of every kernel: error_model="numpy" (a float division by zero gives inf or
# nan, as numpy does, rather than raising), nogil (the node's gateway and rclpy threads run
# while a kernel runs). build.py exports thin wrappers that call the kernels, so the
# kernels' bodies keep these flags in the ahead-of-time module too.
FLAGS = {"nogil": True, "error_model": "numpy"}

KERNELS: dict = {}  # name -> the compiled kernel (numba's dispatcher), in definition order


def compiled(func):
    """``func`` compiled by numba (cached on disk: next to the module or in the user's cache
    directory) and recorded in :data:`KERNELS`, or as it is without numba."""
    if numba is None:
        return func
    try:
        kernel = numba.njit(cache=True, **FLAGS)(func)
    except RuntimeError:  # no writable cache directory at all: compile in each process
        kernel = numba.njit(**FLAGS)(func)
    if func.__name__ in KERNELS:
        raise ValueError(f"two kernels named {func.__name__!r} ({func.__module__}); the "
                         "compiled module exports each by its name")
    KERNELS[func.__name__] = kernel
    return kernel
