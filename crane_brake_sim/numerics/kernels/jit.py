"""The compiler of the kernels: numba's njit with its disk cache.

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


def compiled(func):
    """``func`` compiled by numba (cached on disk: next to the module or in the user's cache
    directory)."""
    try:
        return numba.njit(cache=True, nogil=True, error_model="numpy")(func)
    except RuntimeError:  # no writable cache directory at all: compile in each process
        return numba.njit(nogil=True, error_model="numpy")(func)
