"""Process-wide settings the model runs best with, made by the programs that run it.

* BLAS limited to one thread (``OPENBLAS_NUM_THREADS``, ``OMP_NUM_THREADS``,
  ``MKL_NUM_THREADS`` = 1 unless the user set them): the model multiplies many small matrices
  (tens of rows), for which a multi-threaded BLAS only costs; on a 2-core machine one OpenBLAS
  thread runs a scenario about 4x faster than the default pool, and sweep workers must not
  compete with each other's threads. Effective when set before numpy loads (``BLAS_LIMITED``
  says whether it was); child processes inherit it through the environment.
* freed heap memory kept in the process (:mod:`crane_brake_sim.heap`).

:func:`prepare_process` makes both. The programs call it first: ``crane-brake-sim``
(cli/main.py), ``brake_sim_node`` (ros/node.py), the look-ahead process, the study workers, the
benchmarks. ``import crane_brake_sim`` changes nothing (the pytest plugin imports it in every
pytest run of the environment, issue 22); a library user who runs the model in-process calls
:func:`prepare_process` before importing numpy to get the same.
"""
from __future__ import annotations

import os
import sys

BLAS_THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
#: set by the test harness (``testing/harness.py``) to its process id in the environment of a
#: node it starts: a test or benchmark killed before its cleanup then leaves no node behind,
#: on a ROS domain that the next run may reserve (its messages and services would answer that
#: run's peers); ``brake_sim_node`` ends when that process has (ros/node.py, ``spin``)
EXIT_WITH_PARENT = "CRANE_BRAKE_SIM_EXIT_WITH_PARENT"

BLAS_LIMITED = False   # numpy loaded after the limit was set (in this process)
HEAP_KEPT = False      # glibc keeps freed memory (heap.keep_freed_memory)
_PREPARED = False


def limit_blas_threads() -> bool:
    """Set the BLAS thread variables to 1 where the user has not set them; True if numpy is
    not loaded yet (so this process's BLAS follows them; child processes do anyway)."""
    for var in BLAS_THREAD_VARIABLES:
        os.environ.setdefault(var, "1")
    return "numpy" not in sys.modules


def prepare_process() -> None:
    """Limit BLAS threads and keep freed heap memory (once per process)."""
    global BLAS_LIMITED, HEAP_KEPT, _PREPARED
    if _PREPARED:
        return
    _PREPARED = True
    BLAS_LIMITED = limit_blas_threads()
    from .heap import keep_freed_memory

    HEAP_KEPT = keep_freed_memory()


def watched_parent() -> int:
    """The parent process to end with (its id; 0: none): only the one that started this
    process itself and named itself in :data:`EXIT_WITH_PARENT` (a process started further
    down, by a script that inherited the variable, is not watched)."""
    try:
        pid = int(os.environ.get(EXIT_WITH_PARENT, "0"))
    except ValueError:
        return 0
    return pid if pid > 1 and pid == os.getppid() else 0
