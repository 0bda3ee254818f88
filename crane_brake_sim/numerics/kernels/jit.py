"""The kernels' decorator: numba's njit with its disk cache, and the registry of the kernels.

Every kernel is written once, in evaluation.py, extrema.py and segment.py, and decorated
with :func:`compiled`, which records it in :data:`KERNELS`. The same source is compiled two
ways (kernels/__init__.py chooses): ahead of time into one extension module (build.py takes
the kernels and their signatures from this registry after warmup.compile_all), or just in
time by numba in each process (its disk cache makes that a load, about 0.7 s, after the first
process). Importing this module imports numba (0.3 s): the ahead-of-time module loads
without it.

numba is required: the kernels are the model's one implementation of the segment loop.
rosdep has no key for it on Ubuntu 24.04 (Jazzy's platform), so it comes from PyPI
(``pip install numba``; setup.py's install_requires, tools/install.sh).
"""
from __future__ import annotations

try:
    import numba
except ImportError as exc:  # pragma: no cover - depends on the installation
    raise ImportError(
        "crane_brake_sim needs numba (its compiled kernels are the model's numerics): "
        "install it with `python3 -m pip install numba` (in a colcon workspace: into the "
        "Python that runs ROS 2; rosdep has no key for it), see docs/installation.md"
    ) from exc

# the njit flags of every kernel: error_model="numpy" (a float division by zero gives inf or
# nan, as numpy does, rather than raising), nogil (the node's gateway and rclpy threads run
# while a kernel runs). build.py exports thin wrappers that call the kernels, so the
# kernels' bodies keep these flags in the ahead-of-time module too.
FLAGS = {"nogil": True, "error_model": "numpy"}

KERNELS: dict = {}  # name -> the compiled kernel (numba's dispatcher), in definition order


def compiled(func):
    """``func`` compiled by numba (cached on disk: next to the module or in the user's cache
    directory) and recorded in :data:`KERNELS`."""
    try:
        kernel = numba.njit(cache=True, **FLAGS)(func)
    except RuntimeError:  # no writable cache directory at all: compile in each process
        kernel = numba.njit(**FLAGS)(func)
    if func.__name__ in KERNELS:
        raise ValueError(f"two kernels named {func.__name__!r} ({func.__module__}); the "
                         "compiled module exports each by its name")
    KERNELS[func.__name__] = kernel
    return kernel
