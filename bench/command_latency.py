#!/usr/bin/env python3
"""Command round trip of the lockstep test bench: how much wall time an acknowledged command
costs between two steps (issue 22 item 2).

A command of the ``crane_sim`` client (``speed_command``, ``release_brake``, a stop on the
topic, an attached controller's publish) is applied at the start of the next step because the
client waits until the node's reader has acknowledged it. A reliable reader acknowledges in
answer to the writer's heartbeat, so the round trip is bounded by the heartbeat period: Fast
DDS's default is 3 s; the bundled profile ``crane_brake_sim/ros/fastdds_fast_ack.xml`` sets
10 ms. Each configuration runs in a child process (Fast DDS reads its profile once per
process): a lockstep node, then ``--commands`` speed commands, each followed by a step.

Figures (printed and written to ``bench/results/command_latency.json``): per configuration,
the command round trip (publish until acknowledged), the step after it and a step without a
command, p50 / p99 / max in milliseconds.

Usage: ``python bench/command_latency.py [--commands 200] [--default-commands 8]``
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

NO_PROFILE = '<?xml version="1.0" encoding="UTF-8"?>\n<profiles/>\n'


def percentiles(values_s: list[float]) -> dict[str, float]:
    import numpy as np

    a = np.asarray(values_s) * 1e3
    return {"n": int(a.size), "p50_ms": float(np.percentile(a, 50)),
            "p99_ms": float(np.percentile(a, 99)), "max_ms": float(a.max())}


def child(n: int) -> dict:
    """In a child process whose environment already names the profile: the measurement."""
    from crane_brake_sim.testing import CraneSim

    with tempfile.TemporaryDirectory() as d, CraneSim(d, {"record": False}, step_s=0.001) as sim:
        sim.step()
        command, step = [], []
        for k in range(n):
            t0 = time.perf_counter()
            sim.speed_command(700.0 + (k % 2))     # a new set-point each time (applied)
            t1 = time.perf_counter()
            sim.step()
            t2 = time.perf_counter()
            command.append(t1 - t0)
            step.append(t2 - t1)
        applied = sim.applied_actions()
        plain = []
        for _ in range(n):
            t0 = time.perf_counter()
            sim.step()
            plain.append(time.perf_counter() - t0)
    return {"command_round_trip": percentiles(command), "step_after": percentiles(step),
            "step_without_command": percentiles(plain), "applied": applied}


def run_child(profile: str, n: int) -> dict:
    env = dict(os.environ)
    for var in ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE"):
        if profile:
            env[var] = profile
        else:
            env.pop(var, None)
    out = subprocess.run([sys.executable, __file__, "--child", str(n)], env=env,
                         capture_output=True, text=True, timeout=3600)
    if out.returncode != 0:
        raise RuntimeError(f"child failed:\n{out.stdout}\n{out.stderr}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--commands", type=int, default=200,
                    help="commands with the bundled profile (default 200)")
    ap.add_argument("--default-commands", type=int, default=8,
                    help="commands with Fast DDS's defaults (about 3 s each; default 8)")
    ap.add_argument("--child", type=int, help=argparse.SUPPRESS)
    ap.add_argument("--out", help="results file (default bench/results/command_latency.json)")
    args = ap.parse_args()
    if args.child is not None:
        print(json.dumps(child(args.child)))
        return 0
    from crane_brake_sim.ros.topics import FAST_ACK_PROFILE

    results = {}
    with tempfile.TemporaryDirectory() as d:
        empty = Path(d) / "no_profile.xml"
        empty.write_text(NO_PROFILE)
        for name, profile, n in (("fast_ack_profile", str(FAST_ACK_PROFILE), args.commands),
                                 ("fast_dds_defaults", str(empty), args.default_commands)):
            if n <= 0:
                continue
            results[name] = r = run_child(profile, n)
            c, s = r["command_round_trip"], r["step_after"]
            print(f"{name:18s} command round trip p50 {c['p50_ms']:8.2f} ms  p99 "
                  f"{c['p99_ms']:8.2f} ms  max {c['max_ms']:8.2f} ms  (n = {c['n']}); "
                  f"step after it p50 {s['p50_ms']:.2f} ms, without a command p50 "
                  f"{r['step_without_command']['p50_ms']:.2f} ms", flush=True)
    from _results import write

    write("command_latency", {
        "what": "lockstep crane_sim client: speed_command published and acknowledged by the "
                "node's reader (command_round_trip), then one step of 1 ms (step_after); "
                "wall time",
        "profile": "crane_brake_sim/ros/fastdds_fast_ack.xml (heartbeat 10 ms, response "
                   "delay 1 ms) against Fast DDS's defaults (heartbeat 3 s)",
        "results": results}, args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
