"""Keep freed heap memory in the process (glibc), so that repeated runs do not page-fault.

A run allocates a few MB of sample arrays and temporaries; glibc returns large freed
blocks to the OS (mmap threshold, heap trimming) and the next run faults the pages in
again, about 1,200 minor faults and 2-3 ms of system time per 2 s scenario on the
development VM, and a source of jitter in the node. Real-time Linux practice is the
same: the heap is never trimmed, and blocks up to 32 MiB (glibc's limit for this
setting) come from the heap, not from fresh mmap'd pages; larger ones still use mmap.
The memory kept is at most the run's peak. Applied by the programs that run the model
(:func:`crane_brake_sim.process.prepare_process`: the CLI, the node, study workers) unless
``CRANE_BRAKE_SIM_KEEP_HEAP=0``; a no-op off glibc.
"""
from __future__ import annotations

import ctypes
import os

_M_TRIM_THRESHOLD = -1
_M_MMAP_THRESHOLD = -3
_MMAP_THRESHOLD_MAX = 32 * 1024 * 1024  # glibc's upper limit on 64-bit systems
_TRIM_THRESHOLD = 1 << 30

ENV_VARIABLE = "CRANE_BRAKE_SIM_KEEP_HEAP"


def keep_freed_memory() -> bool:
    """Set glibc's trim and mmap thresholds high; True if both were accepted."""
    if os.environ.get(ENV_VARIABLE, "1") == "0":
        return False
    try:  # the C library is loaded already: its symbols, without ctypes.util's ldconfig run
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):  # not glibc (no mallopt)
        return False
    mallopt.argtypes = (ctypes.c_int, ctypes.c_int)
    mallopt.restype = ctypes.c_int
    return bool(mallopt(_M_MMAP_THRESHOLD, _MMAP_THRESHOLD_MAX)
                and mallopt(_M_TRIM_THRESHOLD, _TRIM_THRESHOLD))
