"""A real-time scheduling priority for the threads that keep the node's time (opt-in).

Why: on a machine the node shares (a PLC client, a soft PLC, a CI job beside it), the normal
scheduler may leave a woken simulation thread waiting for a core behind other work: the tick is
late, a fieldbus write waits. ``SCHED_FIFO`` runs it as soon as it is woken. The node's
``realtime_priority`` parameter gives it to the simulation thread, and one step lower to the
fieldbus servers' process (its request handling is on the same path: a write is received there).

Linux only, and a privilege: root, ``CAP_SYS_NICE``, or an ``rtprio`` limit at least the
priority (``ulimit -r``; ``/etc/security/limits.conf``, as real-time ROS 2 setups grant it). The
kernel keeps 5 % of each second for the other tasks (``sched_rt_runtime_us``), so a thread stuck
in a loop cannot take a core for good. Refused, the thread stays on the normal scheduler and the
node says so (a warning and the status key ``realtime_priority``).
"""
from __future__ import annotations

import os

#: the range Linux gives SCHED_FIFO (sched_get_priority_min/max); 0 is "off" here
MAX_PRIORITY = 99
REFUSED = "refused: "      # what use_priority's answer starts with when the system said no


def check_priority(priority: int) -> int:
    """``priority`` as an int in 0..99, else ValueError naming the value and the range."""
    whole = isinstance(priority, int) and not isinstance(priority, bool)
    if not whole or not 0 <= priority <= MAX_PRIORITY:
        raise ValueError(f"realtime_priority = {priority!r}: must be an integer from 0 (off: the "
                         f"normal scheduler) to {MAX_PRIORITY} (SCHED_FIFO priority)")
    return int(priority)


def use_priority(priority: int, setter=None) -> str:
    """Put the calling thread (and the threads it starts later) on SCHED_FIFO at
    ``priority``; 0 does nothing. Returns what holds, for status and the log: ``off``,
    ``SCHED_FIFO <p>``, or ``refused: <why>`` (the thread then stays on the normal scheduler).
    ``setter``: ``os.sched_setscheduler``'s stand-in (tests)."""
    priority = check_priority(priority)
    if priority == 0:
        return "off"
    if setter is None:
        setter = getattr(os, "sched_setscheduler", None)
        if setter is None or not hasattr(os, "SCHED_FIFO"):
            return REFUSED + "no SCHED_FIFO on this system"
    try:
        # (pid 0: the calling thread on Linux, whose threads are tasks of their own)
        setter(0, os.SCHED_FIFO, os.sched_param(priority))
    except OSError as exc:
        return (f"{REFUSED}{exc.strerror or exc} (needs root, CAP_SYS_NICE or an rtprio "
                f"limit of at least {priority}: ulimit -r)")
    return f"SCHED_FIFO {priority}"
