#!/usr/bin/env python3
"""Benchmark: the fieldbus gateway's work in the node's simulation thread, per tick.

With the servers in their own process (the default) the simulation thread, at each published
block, builds the controller's input image and writes it to shared memory
(``FieldbusGateway.on_samples``). At 1 kHz that block is one sample. This runs the default
crane at 1 kHz through a stop (0.1 s before it to 0.5 s after: motion, braking, the brake
contacts dropping), one ``advance_to`` per sample, and times ``on_samples`` alone on each
block (the blocks and their sensor readings are made first), CPU time.

``--against TREE`` (a checkout of another commit, e.g. from ``git archive``) times the same
in that code too, in alternating child processes, ``--rounds`` of each: a paired comparison
on a machine whose speed drifts.

    .venv/bin/python bench/gateway_tick.py [--rounds 6] [--against /tmp/old --other-commit X]

Writes bench/results/gateway_tick.json (or ``--out``).
"""
from __future__ import annotations

import argparse
import json
import logging
import multiprocessing
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent

RATE_HZ = 1000.0
STOP_S = 0.1
END_S = 0.6


def measure(passes: int) -> dict:
    """In this process (``sys.path`` decides which code): CPU us per on_samples call."""
    import numpy as np

    from crane_brake_sim.fieldbus.gateway import FieldbusGateway, GatewaySettings
    from crane_brake_sim.fieldbus.io_map import io_map
    from crane_brake_sim.fieldbus.shared_image import SharedImage, input_names
    from crane_brake_sim.model.parameters import load_config
    from crane_brake_sim.runtime.run import prepare_run

    config = load_config(overrides={"publish_rate_hz": RATE_HZ})
    brakes = tuple(b.name for b in config.brakes)
    times = []
    for _ in range(passes):
        gw = FieldbusGateway(io_map(brakes), brakes, GatewaySettings(owns="stop,brakes"),
                             submit=lambda cmd: None, now_ns=lambda: 0,
                             request_reset=lambda src: (True, ""),
                             log=logging.getLogger("bench"))
        gw.shared_image = SharedImage.allocate(multiprocessing.get_context("spawn"),
                                               input_names(gw.signals))
        run = prepare_run(config, 1, lambda c, s: None)
        blocks, k = [], 0
        while run.sim.time_s < END_S - 1e-12:
            k += 1
            tel = run.sim.advance_to(k / RATE_HZ)
            if abs(k / RATE_HZ - STOP_S) < 0.5 / RATE_HZ:
                run.sim.trigger_emergency_stop(k / RATE_HZ, source="bench")
            if len(tel):
                blocks.append((tel, run.sensors.measure(tel)))
        for tel, measured in blocks:
            t0 = time.process_time_ns()
            gw.on_samples(run, tel, 0, len(tel), measured)
            times.append(time.process_time_ns() - t0)
        assert gw.inputs.raw["brake_1_lifted"] == 0      # (the contacts did drop)
    ts = np.array(times) / 1e3
    return {"calls": int(ts.size), "cpu_us_mean": float(ts.mean()),
            "cpu_us_median": float(np.median(ts)), "cpu_us_p99": float(np.percentile(ts, 99))}


def _child(tree: str, passes: int) -> dict:
    code = ("import sys, json; sys.path.insert(0, sys.argv[1]); sys.path.insert(1, sys.argv[2]);"
            " import gateway_tick as g; print(json.dumps(g.measure(int(sys.argv[3]))))")
    out = subprocess.run([sys.executable, "-c", code, tree, str(HERE), str(passes)],
                         capture_output=True, text=True, check=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def main(argv=None) -> int:
    sys.path.insert(0, str(HERE))
    import _results

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=6)
    ap.add_argument("--passes", type=int, default=3, help="runs through the stop per round")
    ap.add_argument("--against", default=None, help="another tree, timed alternately")
    ap.add_argument("--other-commit", default="", help="the commit of --against (for the record)")
    ap.add_argument("--out", default=None)
    args = ap.parse_args(argv)
    trees = {"this": str(HERE.parent)}
    if args.against:
        trees["other"] = str(Path(args.against).resolve())
    rows = {name: [] for name in trees}
    for r in range(args.rounds):
        for name in (list(trees) if r % 2 == 0 else list(reversed(trees))):
            rows[name].append(_child(trees[name], args.passes))
            print(name, r, rows[name][-1], flush=True)
    result = {"rate_hz": RATE_HZ, "rounds": args.rounds, "passes": args.passes,
              "other_commit": args.other_commit, "rounds_by_tree": rows}
    for name, got in rows.items():
        medians = sorted(x["cpu_us_median"] for x in got)
        result[f"{name}_cpu_us_median_of_rounds"] = medians[len(medians) // 2]
        print(f"{name}: on_samples per 1-sample block, median of round medians "
              f"{medians[len(medians) // 2]:.1f} us CPU (rounds {medians[0]:.1f}-"
              f"{medians[-1]:.1f})")
    if "other" in rows:   # (each round's two runs are minutes apart at most: the pair's ratio)
        ratios = sorted(a["cpu_us_median"] / b["cpu_us_median"]
                        for a, b in zip(rows["this"], rows["other"]))
        result["this_over_other_median_ratio"] = ratios[len(ratios) // 2]
        result["this_over_other_ratios"] = ratios
        print(f"this / other, round by round: median {ratios[len(ratios) // 2]:.2f} "
              f"(rounds {ratios[0]:.2f}-{ratios[-1]:.2f})")
    _results.write("gateway_tick", result, args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
