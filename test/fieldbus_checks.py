"""Checks shared by the fieldbus node tests."""
from __future__ import annotations

import os
import signal
import time


def kill_servers_and_see_the_watchdog_stop(sim, pid: int, wait_s: float) -> dict:
    """Kill the servers' process ``pid`` and step ``sim`` until the stop: it must be the
    controller lost (source ``fieldbus_watchdog``, status ``fieldbus.server_process``
    ended), within a second of model time of the kill (the process's end, not a heartbeat's
    watchdog time). Returns the status's real-time part."""
    t_kill = sim.time_s
    os.kill(pid, signal.SIGKILL)
    deadline = time.monotonic() + wait_s
    while sim.status()["real-time"].get("stop.source") in (None, ""):
        assert time.monotonic() < deadline, "no stop"
        sim.step()
    rt = sim.status()["real-time"]
    assert rt["stop.source"] == "fieldbus_watchdog"
    assert rt["fieldbus.server_process"] == "ended"
    assert float(rt["stop.model_time_s"]) < t_kill + 1.0
    return rt
